"""The grounding network: reads a domain's latent facts off the image (ours, not the paper's).

The paper lets the CNN embedding stand for an option's ``img:`` literals and learns it from
the TD error alone. On Craftworld that is not enough: go_to(X) must compare the agent's cell,
which only the image shows, with X's cell in the vector, and TD learning never found the
agent in the embedding precisely enough (docs/history.md). The facts that the executor
reads anyway during training say where the agent is, so a small network can learn it by
supervision: the domain file declares what (``latent_field/1``: a cell, a flag or a one-hot
codec per latent fact), ``LatentGrounder`` learns to classify each latent fact from the
image (the cell it holds at, whether it holds, or the value it holds with), and every option
whose closure names the ``img:`` literal gets that reading as more input entries (a cell's
one-hot row and column; a flag's one entry; a one-hot field's entry per value).

Training and acting read them differently: a stored transition holds the true values (from
the facts), so the Q-networks learn on exact inputs from the first step; acting and
evaluation use the network's reading of the image, never the facts. ``error_rate`` measures
how often the two differ while the agent acts.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt
import torch
import torch.nn.functional as F
from torch import Tensor, nn

from hdreprel.envs.base import IMAGE_SCALE, image_codes
from hdreprel.knowledge import Field, ObservationLayout
from hdreprel.learning.nets import ImageShape, index_grids
from hdreprel.learning.replay import image_values

GROUNDING = "grounding"
"""The name of the grounding network's losses among an agent's training losses."""


@dataclass(frozen=True)
class LatentHead:
    """How the grounding network reads one latent field (``field``, of the domain's latent
    layout), and how its reading enters an option's input.

    A cell field is classified over the pixels: one class per pixel (``cell(R, C)`` is pixel
    ``(R, C)``, one pixel per cell), then one for "absent"; it enters an input as a one-hot
    row and a one-hot column (``2 * scale`` entries, all 0 where absent). A flag or a one-hot
    field is classified over its values: one class per value (a flag has one: its fact
    holds), its score the maximum over the pixels of a map of its own (the value shows
    somewhere in the image: a full can drawn beside the gardener), then one for "none"; it
    enters as one entry per value, 1 for the value read (a flag: 1 while its fact holds).
    """

    field: Field

    @property
    def cells(self) -> bool:
        """Whether it classifies a cell (else a value)."""
        return self.field.codec == "cell"

    @property
    def values(self) -> int:
        """The classes that say the fact holds: a cell field's pixels, else its values; the
        class after them is "absent"."""
        return self.field.scale**2 if self.cells else len(self.field.entries)

    @property
    def channels(self) -> int:
        """Its per-pixel maps in the network: one for a cell field, else one per value."""
        return 1 if self.cells else self.values

    @property
    def width(self) -> int:
        """Its entries in the latent vector."""
        return 2 * self.field.scale if self.cells else self.values

    def truth_class(self, block: npt.NDArray[np.float32]) -> int:
        """The class of the field's entries of ``ObservationLayout.encode`` (the facts')."""
        b = block.astype(np.float64)
        if self.cells:
            if not b[0] > 0:
                return self.values
            row, col = np.rint(b * self.field.scale).astype(np.int64) - 1
            return int(row * self.field.scale + col)
        return int(b.argmax()) if b.max() > 0.5 else self.values

    def encode(self, classes: npt.NDArray[np.int64], out: npt.NDArray[np.float32]) -> None:
        """Write the latent entries of ``classes`` (``(B,)``) into ``out`` (``(B, width)``,
        zeros)."""
        batch = np.flatnonzero(classes < self.values)
        k = classes[batch]
        if self.cells:
            scale = self.field.scale
            out[batch, k // scale] = 1.0
            out[batch, scale + k % scale] = 1.0
        else:
            out[batch, k] = 1.0

    def read_class(self, entries: npt.NDArray[np.float32]) -> int:
        """The class that the field's latent entries (``width`` values) stand for."""
        if self.cells:
            scale = self.field.scale
            rows, cols = entries[:scale], entries[scale:]
            return int(rows.argmax() * scale + cols.argmax()) if rows.max() > 0.5 else self.values
        return int(entries.argmax()) if entries.max() > 0.5 else self.values

    def fact(self, k: int) -> str:
        """The latent fact of class ``k`` (``taxi_at(cell(7,0))``, ``can_full``,
        ``level(high)``), or what the "absent" class says: ``nowhere`` for a cell field,
        ``can_full=0`` (the fact, or the template, ``=0``) for the others."""
        if k >= self.values:
            return "nowhere" if self.cells else f"{self.field.template}=0"
        if self.cells:
            return self.field.cell_fact(k // self.field.scale, k % self.field.scale)
        return self.field.entries[k]


class GroundingNetwork(nn.Module):
    """Image -> a map of logits, one per pixel and channel -> per latent field, the logits of
    its classes (``LatentHead``): a cell field's pixels, or a flag's or one-hot field's
    values (each its channel's maximum over the pixels), then one more class: absent.

    It is fully convolutional: a 3x3 layer (the image padded by one pixel), then two 1x1 layers,
    the same weights at every pixel, so it finds the taxi or the agent wherever it stands on
    whatever map. The Q-networks' CNN (Table I) flattens positions into features; trained to
    classify the cell it learned the maps it had seen rather than the pixel (measured:
    docs/design.md#grounding-the-latent-facts). A cell field's scale must be the image's height
    and width: one pixel per cell. A field's cell is classified over all pixels at once (a
    misfiring pixel then competes with the true one instead of adding to a row's or a
    column's score); "absent" has a learned logit of its own. A flag or a one-hot value is
    told by a pixel's 3x3 neighbourhood that shows it, wherever that is: the maximum gives
    that pixel the whole gradient, where a log-sum-exp over the 49 pixels of a 7x7 image
    gives it 1/49 at first (measured on tests/test_grounding.py's full can, seeds 0-2: 98%
    of the reads right after 150, 50 and 50 updates with the maximum; with the log-sum-exp
    after 200 and 150 updates, and 93% after 300 for seed 0).
    """

    _neighbourhoods: Tensor

    def __init__(
        self, image_shape: ImageShape, heads: Sequence[LatentHead], width: int = 16
    ) -> None:
        super().__init__()
        c, h, w = image_shape
        for head in heads:
            s = head.field.scale
            if head.cells and (s, s) != (h, w):
                raise ValueError(
                    f"a latent cell field of scale {s} needs an image of {s}x{s} pixels "
                    f"(one per cell); the image is {h}x{w}"
                )
        self.fields = len(heads)
        # each field's first channel of the per-pixel maps, and how many it has
        firsts = np.cumsum([0] + [head.channels for head in heads])
        self._channels = [
            (int(firsts[f]), head.channels, head.cells) for f, head in enumerate(heads)
        ]
        # Each pixel's 3x3 neighbourhood in the image padded by one pixel, flattened: for
        # each pixel (row-major), its entries in F.unfold's order (channel, kernel row,
        # kernel column). One index_select of these is F.unfold's result, made contiguous,
        # and several times faster on these images
        # (docs/notes/update-speed.md#the-grounding-networks-neighbourhoods).
        row, col, channel, dy, dx = index_grids(h, w, c, 3, 3)
        neighbourhoods = ((channel * (h + 2) + row + dy) * (w + 2) + col + dx).reshape(-1)
        self.register_buffer("_neighbourhoods", neighbourhoods, persistent=False)
        self.pixels = nn.Sequential(
            nn.Linear(c * 9, width),  # the 3x3 layer, on each pixel's neighbourhood
            nn.ReLU(),
            nn.Linear(width, width),
            nn.ReLU(),
            nn.Linear(width, int(firsts[-1])),  # a cell field's one map, a value field's each
        )
        self.absent = nn.Parameter(torch.zeros(self.fields))

    def forward(self, images: Tensor) -> list[Tensor]:
        """Per latent field, the logits of its classes for a batch of images: ``(B, H * W +
        1)`` for a cell field (its cell, row-major, then "absent"), ``(B, values + 1)`` for a
        flag or a one-hot field."""
        n, c, h, w = images.shape
        padded = F.pad(images, (1, 1, 1, 1)).view(n, -1)
        patches = padded.index_select(1, self._neighbourhoods).view(n, h * w, c * 9)
        maps = self.pixels(patches)  # (n, h * w, channels)
        logits = []
        for f, (first, channels, cells) in enumerate(self._channels):
            scores = maps[..., first] if cells else maps[..., first : first + channels].amax(1)
            logits.append(torch.cat((scores, self.absent[f].expand(n, 1)), dim=1))
        return logits


class LatentGrounder:
    """A grounding network, its training examples (image, true classes) and its optimizer.

    ``layout`` is the domain's latent layout (``Domain.latent_layout``): cell, flag and
    one-hot fields, each read by a ``LatentHead``. The *latent vector* that options read has,
    per field, its head's entries: for a cell, a one-hot row and a one-hot column (``2 *
    scale`` entries, all zero where the fact holds nowhere), a cell as an index, not as two
    scalars, which is what the Q-networks learn from fastest (measured:
    docs/design.md#grounding-the-latent-facts); for a flag one entry, for a one-hot field one
    per value. ``capacity`` examples are kept in a ring, images as the replay buffers keep
    them (uint8 codes ``value * image_scale``, exact or refused); ``update`` draws
    ``batch_size`` of them uniformly with the caller's generator.
    """

    def __init__(
        self,
        layout: ObservationLayout,
        image_shape: ImageShape,
        *,
        lr: float = 1e-3,
        batch_size: int = 128,
        capacity: int = 100_000,
        image_scale: int = IMAGE_SCALE,
    ) -> None:
        if not layout.fields:
            raise ValueError("the domain declares no latent_field/1: there is nothing to ground")
        for f in layout.fields:
            if f.codec not in ("cell", "flag", "one_hot"):
                raise ValueError(f"latent field {f.template}: no grounding reads a {f.codec}")
        self.layout = layout
        self.heads = tuple(LatentHead(f) for f in layout.fields)
        self.batch_size = batch_size
        self.capacity = capacity
        self.image_scale = image_scale
        self.network = GroundingNetwork(image_shape, self.heads)
        self.optimizer = torch.optim.Adam(self.network.parameters(), lr=lr)
        widths = [head.width for head in self.heads]
        # field f's latent entries start here
        self._offsets = np.concatenate(([0], np.cumsum(widths)[:-1])).astype(np.int64)
        self._images = np.zeros((capacity, *image_shape), dtype=np.uint8)
        self._classes = np.zeros((capacity, len(self.heads)), dtype=np.int64)
        self._size = 0
        self._position = 0
        self._reads = 0
        self._misreads = 0
        self._cache: dict[bytes, npt.NDArray[np.float32]] = {}  # reads since the last update

    @property
    def dim(self) -> int:
        """Entries of the latent vector."""
        return sum(head.width for head in self.heads)

    def entries(self, fields: Iterable[int]) -> npt.NDArray[np.int64]:
        """The latent-vector entries of the given latent fields, in the given order."""
        idx = [
            i
            for f in fields
            for i in range(self._offsets[f], self._offsets[f] + self.heads[f].width)
        ]
        return np.asarray(idx, dtype=np.int64)

    def __len__(self) -> int:
        return self._size

    # --- the values ---------------------------------------------------------------------------

    def classes(self, facts: Iterable[str]) -> npt.NDArray[np.int64]:
        """Per latent field, the class the facts give (``LatentHead``): a cell field's cell
        ``row * scale + column``, a flag's or one-hot field's value ``k``, or the last class
        (``LatentHead.values``) when the fact holds nowhere."""
        values = self.layout.encode(facts)
        return np.asarray(
            [
                head.truth_class(values[f.offset : f.offset + f.width])
                for head, f in zip(self.heads, self.layout.fields, strict=True)
            ],
            dtype=np.int64,
        )

    def encode(self, classes: npt.NDArray[np.int64]) -> npt.NDArray[np.float32]:
        """The latent vectors ``(B, dim)`` of per-field classes ``(B, fields)``."""
        out = np.zeros((len(classes), self.dim), dtype=np.float32)
        for f, (head, offset) in enumerate(zip(self.heads, self._offsets, strict=True)):
            head.encode(classes[:, f], out[:, offset : offset + head.width])
        return out

    def truth(self, facts: Iterable[str]) -> npt.NDArray[np.float32]:
        """The latent vector the facts give (what a stored transition holds)."""
        truth: npt.NDArray[np.float32] = self.encode(self.classes(facts)[None])[0]
        return truth

    def read_classes(self, images: npt.NDArray[np.float32]) -> npt.NDArray[np.int64]:
        """Per image of a batch ``(B, C, H, W)`` and latent field, the class the network
        reads (the classes of ``classes``): ``(B, fields)``."""
        with torch.inference_mode():
            logits = self.network(torch.from_numpy(images))
            classes: npt.NDArray[np.int64] = torch.stack(
                [x.argmax(dim=1) for x in logits], dim=1
            ).numpy()
        return classes

    def read(self, images: npt.NDArray[np.float32]) -> npt.NDArray[np.float32]:
        """The latent vectors the network reads off a batch of images ``(B, C, H, W)``."""
        return self.encode(self.read_classes(images))

    def read_one(
        self, image: npt.NDArray[np.float32], truth: npt.NDArray[np.float32] | None = None
    ) -> npt.NDArray[np.float32]:
        """The latent vector of one image; with ``truth`` (training), count a misread. An
        image read since the network last changed is not read again (taxi has 64 images)."""
        key = image.tobytes()
        value = self._cache.get(key)
        if value is None:
            value = self._cache[key] = self.read(image[None])[0]
        if truth is not None:
            self._reads += 1
            self._misreads += int(not np.array_equal(value, truth))
        return value

    def error_rate(self) -> float | None:
        """The fraction of reads since the last call that differed from the facts (None when
        there were none), and start counting anew."""
        rate = self._misreads / self._reads if self._reads else None
        self._reads = self._misreads = 0
        return rate

    # --- learning -----------------------------------------------------------------------------

    def add(self, image: npt.NDArray[np.float32], classes: npt.NDArray[np.int64]) -> None:
        """Keep one training example: an image and its true classes (``classes``)."""
        self._images[self._position] = image_codes(image, self.image_scale)
        self._classes[self._position] = classes
        self._position = (self._position + 1) % self.capacity
        self._size = min(self._size + 1, self.capacity)

    def update(self, rng: np.random.Generator) -> float | None:
        """One Adam step on the summed cross-entropy of a sampled batch; None until the
        examples fill a batch."""
        if self._size < self.batch_size:
            return None
        idx = rng.integers(self._size, size=self.batch_size)
        images = image_values(self._images[idx], self.image_scale)
        classes = torch.from_numpy(self._classes[idx])
        logits = self.network(images)
        loss = sum(
            (F.cross_entropy(x, classes[:, i]) for i, x in enumerate(logits)),
            torch.zeros(()),
        )
        self._cache.clear()
        self.optimizer.zero_grad(set_to_none=True)
        loss.backward()  # type: ignore[no-untyped-call]
        self.optimizer.step()
        return float(loss.detach())

    # --- checkpoints and transfer -------------------------------------------------------------

    def state_dict(self) -> dict[str, Any]:
        return {
            "network": self.network.state_dict(),
            "optimizer": self.optimizer.state_dict(),
            "images": self._images[: self._size].copy(),
            "classes": self._classes[: self._size].copy(),
            "position": self._position,
            "reads": (self._reads, self._misreads),
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self._cache.clear()
        self.network.load_state_dict(state["network"])
        self.optimizer.load_state_dict(state["optimizer"])
        size = len(state["images"])
        self._images[:size] = state["images"]
        self._classes[:size] = state["classes"]
        self._size = size
        self._position = int(state["position"])
        self._reads, self._misreads = state["reads"]

    def network_state(self) -> dict[str, Any]:
        """A copy of the network's parameters: what a transfer takes along."""
        return {k: v.detach().clone() for k, v in self.network.state_dict().items()}

    def load_network(self, state: dict[str, Any]) -> None:
        self._cache.clear()
        self.network.load_state_dict(state)
