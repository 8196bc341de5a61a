"""Experience replay: a preallocated ring buffer of hybrid transitions, one per learner.

A transition is ``(image, vector, action, reward, next_image, next_vector, done)``. The image is
absent for an option whose abstraction has no ``img:`` literal (``image_shape`` None) and the
vector may be empty (``vector_dim`` 0). Images are stored as ``uint8`` codes ``value * scale``:
the taxi and Craftworld images only hold 0, 0.5 and 1.0, so scale 2 stores them exactly in a
quarter of the memory, and ``add`` refuses an image the codes would not give back bit for bit.
A buffer made with ``n_actions`` also keeps each transition's next-state action mask, for
targets that take their maximum where the greedy policy chooses (``AgentConfig.mask_targets``).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt
import torch
from torch import Tensor

from hdreprel.envs.base import IMAGE_SCALE, image_codes
from hdreprel.learning.nets import ImageShape

_ARRAYS = (
    "images",
    "next_images",
    "vectors",
    "next_vectors",
    "actions",
    "rewards",
    "dones",
    "steps",
    "next_masks",
)


@dataclass(frozen=True)
class Batch:
    """A sampled minibatch as torch tensors, ready for ``DoubleDQN.update``."""

    images: Tensor | None
    """``(B, C, H, W)`` float32, or None when the buffer holds no images."""
    vectors: Tensor
    """``(B, vector_dim)`` float32 (``(B, 0)`` for an empty vector)."""
    actions: Tensor
    """``(B,)`` int64."""
    rewards: Tensor
    """``(B,)`` float32."""
    next_images: Tensor | None
    """``(B, C, H, W)`` float32, or None."""
    next_vectors: Tensor
    """``(B, vector_dim)`` float32."""
    dones: Tensor
    """``(B,)`` float32: 1.0 where the next state is terminal for this learner (no bootstrap)."""
    steps: Tensor
    """``(B,)`` float32: environment steps from the state to ``next``: the target discounts
    by ``gamma ** steps`` (1 for one-step transitions, up to n for n-step returns)."""
    next_masks: Tensor | None = None
    """``(B, n_actions)`` bool: the actions the next state's mask allows (all of them where
    the mask allowed none or was not given), or None when the buffer keeps no masks."""

    def __len__(self) -> int:
        return int(self.actions.shape[0])


class ReplayBuffer:
    """A fixed-capacity ring buffer: once full, each ``add`` overwrites the oldest transition.

    ``image_scale`` is the code multiplier of stored images (``uint8`` code = value * scale,
    exact for multiples of ``1 / scale`` in ``[0, 255 / scale]``: ``envs.base.image_codes``);
    None stores float32 images as given. ``sample`` draws uniformly, with replacement, from
    what the buffer holds, so everything that decides a future sample is the filled part in
    storage order and the caller's generator: ``state_dict`` saves exactly that.
    ``n_actions`` (None: no masks) is the width of the next-state action masks it keeps.
    """

    def __init__(
        self,
        capacity: int = 100_000,
        image_shape: ImageShape | None = None,
        vector_dim: int = 0,
        *,
        image_scale: int | None = IMAGE_SCALE,
        n_actions: int | None = None,
    ) -> None:
        if capacity < 1:
            raise ValueError(f"capacity must be at least 1, got {capacity!r}")
        if vector_dim < 0:
            raise ValueError(f"vector_dim must be at least 0, got {vector_dim!r}")
        if image_shape is not None and (len(image_shape) != 3 or min(image_shape) < 1):
            raise ValueError(f"image_shape must be (C, H, W) positive, got {image_shape!r}")
        if image_scale is not None and not 1 <= image_scale <= 255:
            raise ValueError(f"image_scale must be in [1, 255] or None, got {image_scale!r}")
        if n_actions is not None and n_actions < 1:
            raise ValueError(f"n_actions must be at least 1 or None, got {n_actions!r}")
        self.capacity = capacity
        self.image_shape = None if image_shape is None else tuple(int(n) for n in image_shape)
        self.vector_dim = vector_dim
        self.image_scale = image_scale
        self._position = 0  # the slot the next transition goes to
        self._size = 0
        # np.zeros maps untouched pages lazily, so a large capacity costs memory only as it fills.
        self._images: npt.NDArray[Any] | None = None
        self._next_images: npt.NDArray[Any] | None = None
        if self.image_shape is not None:
            dtype = np.float32 if image_scale is None else np.uint8
            self._images = np.zeros((capacity, *self.image_shape), dtype=dtype)
            self._next_images = np.zeros_like(self._images)
        self._vectors = np.zeros((capacity, vector_dim), dtype=np.float32)
        self._next_vectors = np.zeros_like(self._vectors)
        # int64 and float32 are the dtypes the update consumes: sampling needs no conversion.
        self._actions = np.zeros(capacity, dtype=np.int64)
        self._rewards = np.zeros(capacity, dtype=np.float32)
        self._dones = np.zeros(capacity, dtype=np.float32)
        self._steps = np.ones(capacity, dtype=np.float32)
        self._next_masks: npt.NDArray[np.bool_] | None = None
        if n_actions is not None:
            self._next_masks = np.ones((capacity, n_actions), dtype=bool)
        # the largest reward of a terminal and of a non-terminal transition ever added
        self._reward_max = [-np.inf, -np.inf]

    def __len__(self) -> int:
        return self._size

    def add(
        self,
        image: npt.NDArray[np.float32] | None,
        vector: npt.NDArray[np.float32],
        action: int,
        reward: float,
        next_image: npt.NDArray[np.float32] | None,
        next_vector: npt.NDArray[np.float32],
        done: bool,
        steps: int = 1,
        next_mask: npt.NDArray[np.integer[Any]] | None = None,
    ) -> None:
        """Store one transition, overwriting the oldest once the buffer is full; ``steps`` is
        how many environment steps it spans (an n-step transition's reward is the discounted
        sum over them); ``next_mask`` is the next state's action mask, kept where the buffer
        keeps masks (None, or one that allows nothing: every action)."""
        i = self._position
        if self._images is not None and self._next_images is not None:
            if image is None or next_image is None:
                raise ValueError("this buffer stores images: image and next_image are required")
            # Both checked before either is written: a refused add changes nothing.
            stored, next_stored = self._encode(image), self._encode(next_image)
            self._images[i], self._next_images[i] = stored, next_stored
        self._vectors[i] = vector
        self._next_vectors[i] = next_vector
        self._actions[i] = action
        self._rewards[i] = reward
        self._dones[i] = done
        self._steps[i] = steps
        if self._next_masks is not None:
            self._next_masks[i] = allowed_actions(next_mask, self._next_masks.shape[1])
        k = 0 if done else 1
        self._reward_max[k] = max(self._reward_max[k], float(reward))
        self._position = (i + 1) % self.capacity
        self._size = min(self._size + 1, self.capacity)

    def add_batch(
        self,
        images: npt.NDArray[np.float32] | None,
        vectors: npt.NDArray[np.float32],
        actions: npt.NDArray[np.integer[Any]],
        rewards: npt.NDArray[np.floating[Any]],
        next_images: npt.NDArray[np.float32] | None,
        next_vectors: npt.NDArray[np.float32],
        dones: npt.NDArray[np.bool_],
        steps: npt.NDArray[np.integer[Any]] | None = None,
        next_masks: npt.NDArray[np.integer[Any]] | None = None,
    ) -> None:
        """Store ``n`` transitions (leading axis ``n``), in order, as ``n`` calls of ``add``."""
        n = len(actions)
        skip = max(0, n - self.capacity)  # only the last ``capacity`` would survive anyway
        slots = (self._position + skip + np.arange(n - skip)) % self.capacity  # all distinct
        if self._images is not None and self._next_images is not None:
            if images is None or next_images is None:
                raise ValueError("this buffer stores images: images and next_images are required")
            stored, next_stored = self._encode(images[skip:]), self._encode(next_images[skip:])
            self._images[slots], self._next_images[slots] = stored, next_stored
        self._vectors[slots] = vectors[skip:]
        self._next_vectors[slots] = next_vectors[skip:]
        self._actions[slots] = actions[skip:]
        self._rewards[slots] = rewards[skip:]
        self._dones[slots] = dones[skip:]
        self._steps[slots] = 1 if steps is None else steps[skip:]
        if self._next_masks is not None:
            width = self._next_masks.shape[1]
            self._next_masks[slots] = (
                True
                if next_masks is None
                else [allowed_actions(m, width) for m in next_masks[skip:]]
            )
        for k, chosen in enumerate((dones, ~np.asarray(dones, dtype=bool))):
            if np.any(chosen):
                self._reward_max[k] = max(self._reward_max[k], float(np.max(rewards[chosen])))
        self._position = (self._position + n) % self.capacity
        self._size = min(self._size + n, self.capacity)

    def sample(self, batch_size: int, rng: np.random.Generator) -> Batch:
        """``batch_size`` transitions drawn uniformly with replacement, with ``rng``."""
        if self._size == 0:
            raise ValueError("cannot sample from an empty replay buffer")
        if batch_size < 1:
            raise ValueError(f"batch_size must be at least 1, got {batch_size!r}")
        index = rng.integers(0, self._size, size=batch_size)
        # np.take makes one fresh contiguous array per field and torch.from_numpy shares it:
        # one copy per field, none for the conversion.
        images = next_images = None
        if self._images is not None and self._next_images is not None:
            images = self._decode(np.take(self._images, index, axis=0))
            next_images = self._decode(np.take(self._next_images, index, axis=0))
        return Batch(
            images=images,
            vectors=torch.from_numpy(np.take(self._vectors, index, axis=0)),
            actions=torch.from_numpy(np.take(self._actions, index)),
            rewards=torch.from_numpy(np.take(self._rewards, index)),
            next_images=next_images,
            next_vectors=torch.from_numpy(np.take(self._next_vectors, index, axis=0)),
            dones=torch.from_numpy(np.take(self._dones, index)),
            steps=torch.from_numpy(np.take(self._steps, index)),
            next_masks=(
                None
                if self._next_masks is None
                else torch.from_numpy(np.take(self._next_masks, index, axis=0))
            ),
        )

    def state_dict(self) -> dict[str, Any]:
        """The filled part of the buffer (copies, in storage order) and its ring position.

        Plain numpy arrays, ints and a tuple: a checkpoint can save it with ``torch.save`` or
        ``np.savez``. Loading it into an empty buffer of the same shape makes later samples,
        with the same generator state, identical to the ones this buffer would give.
        """
        size = self._size
        arrays = self._arrays()
        state: dict[str, Any] = {
            name: None if array is None else array[:size].copy() for name, array in arrays.items()
        }
        if self._next_masks is None:
            del state["next_masks"]  # a buffer without masks saves no mask key
        state.update(
            capacity=self.capacity,
            image_shape=self.image_shape,
            vector_dim=self.vector_dim,
            image_scale=self.image_scale,
            position=self._position,
            size=size,
            reward_max=list(self._reward_max),
        )
        return state

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Restore what ``state_dict`` saved; the buffer's shape and codes must match. (A
        checkpoint's buffer of an older format is brought to this one before it gets here:
        ``hdreprel.runs.checkpoints``.)"""
        saved_shape = state["image_shape"]
        for name, mine, theirs in (
            ("capacity", self.capacity, state["capacity"]),
            ("image_shape", self.image_shape, None if saved_shape is None else tuple(saved_shape)),
            ("vector_dim", self.vector_dim, state["vector_dim"]),
            ("image_scale", self.image_scale, state["image_scale"]),
        ):
            if mine != theirs:
                raise ValueError(f"replay state has {name} {theirs!r}, this buffer {mine!r}")
        size, position = int(state["size"]), int(state["position"])
        if not 0 <= size <= self.capacity or not 0 <= position < self.capacity:
            raise ValueError(f"replay state has size {size} and position {position}")
        targets = self._arrays()
        for name in _ARRAYS:
            target = targets[name]
            if target is None:  # a field this buffer does not keep (masks, images)
                continue
            saved = state.get(name)  # None or absent: the buffer that saved it kept none
            if saved is None:
                raise ValueError(f"replay state lacks field {name}")
            if np.shape(saved) != (size, *target.shape[1:]):
                raise ValueError(
                    f"replay state field {name} has shape {np.shape(saved)}, "
                    f"expected {(size, *target.shape[1:])}"
                )
            target[:size] = saved
        self._size, self._position = size, position
        self._reward_max = list(state["reward_max"])

    def return_bound(self) -> float | None:
        """An upper bound on every return the stored transitions can bootstrap towards: the
        largest terminal reward added, while no non-terminal reward added exceeded 0 (each
        trajectory then collects costs and one terminal reward at most); None otherwise."""
        terminal, other = self._reward_max
        return terminal if terminal > -np.inf and other <= 0.0 else None

    def stored(self) -> dict[str, npt.NDArray[Any]]:
        """What the buffer holds, for reading: each field's array (``images``, ``vectors``,
        ``actions``, ``rewards``, ``dones``, ``steps``, their ``next_`` ones, ``next_masks``)
        over the filled slots in slot order, read-only; images as stored (their codes,
        ``envs.base.image_codes``, where the buffer has an image scale). A field the buffer
        keeps no array for is left out."""
        arrays = {}
        for name, array in self._arrays().items():
            if array is not None:
                view = array[: self._size].view()
                view.flags.writeable = False
                arrays[name] = view
        return arrays

    def _arrays(self) -> dict[str, npt.NDArray[Any] | None]:
        """The storage arrays by field name (see ``_ARRAYS``)."""
        return {
            "images": self._images,
            "next_images": self._next_images,
            "vectors": self._vectors,
            "next_vectors": self._next_vectors,
            "actions": self._actions,
            "rewards": self._rewards,
            "dones": self._dones,
            "steps": self._steps,
            "next_masks": self._next_masks,
        }

    def _encode(self, image: npt.NDArray[np.float32]) -> npt.NDArray[Any]:
        """The stored form of one or more images; a ValueError if it would not be exact."""
        if self.image_scale is None:
            return image
        return image_codes(image, self.image_scale)

    def _decode(self, stored: npt.NDArray[Any]) -> Tensor:
        """Float32 images from stored ones; the same float32 division ``_encode`` checked."""
        if self.image_scale is None:
            return torch.from_numpy(stored)
        return image_values(stored, self.image_scale)


def allowed_actions(mask: npt.NDArray[np.integer[Any]] | None, width: int) -> npt.NDArray[np.bool_]:
    """The actions ``mask`` allows, as greedy choices and stored targets read it: its nonzero
    entries, or every action where there is no mask or it allows none."""
    if mask is None or not np.any(mask):
        return np.ones(width, dtype=bool)
    allowed: npt.NDArray[np.bool_] = np.asarray(mask) != 0
    if allowed.shape != (width,):
        raise ValueError(f"an action mask of shape {allowed.shape}, this buffer's is ({width},)")
    return allowed


def image_values(codes: npt.NDArray[np.uint8], image_scale: int) -> Tensor:
    """The float32 images of ``image_codes``' codes (the division it checked)."""
    return torch.from_numpy(codes).to(torch.float32).div_(image_scale)
