"""Double DQN (van Hasselt, Guez and Silver 2016): the learner of each option, and the baseline.

The online network picks the next action, the target network values it; the loss is Huber on
the taken action's Q-value. One ``DoubleDQN`` owns both networks and their Adam optimizer and
does one gradient step per ``update``. Training speed is bound by these updates
(docs/benchmarks.md), so the update is written to do as few and as cheap tensor operations as
it can while reading top to bottom like the algorithm: one online forward pass over
``[s; s']``, the network's hand-written backward (``QNetwork.gradients``) instead of autograd,
one flat gradient buffer, and Adam's fused kernel called directly.
``benchmarks/bench_updates.py`` measures it; tests check it against the straightforward
autograd update.
"""

from __future__ import annotations

import contextlib
import copy
import dataclasses
from collections.abc import Iterator, Mapping, Sequence
from typing import Any

import numpy as np
import numpy.typing as npt
import torch
import torch.nn.functional as F
from torch import Tensor

from hdreprel.config import DQNConfig
from hdreprel.learning.nets import ImageShape, QNetwork
from hdreprel.learning.replay import Batch, allowed_actions


def configure_torch(threads: int) -> None:
    """Set up torch's CPU execution for training: ``threads`` threads, and subnormal floats
    flushed to zero.

    The flush matters: Adam's moment updates on tiny gradients produce subnormal
    intermediates, which the CPU handles in microcode, many times slower
    (docs/notes/update-speed.md#subnormal-floats-flushed-to-zero). Values below 1.2e-38
    becoming 0 changes nothing a network can learn.
    """
    torch.set_num_threads(threads)
    torch.set_flush_denormal(True)


Mask = npt.NDArray[np.integer[Any]]
"""An environment's ``info["action_mask"]``: nonzero where the action can change the state."""


def masked_argmax(q: Tensor, masks: Sequence[Mask | None] | None = None) -> npt.NDArray[np.int64]:
    """Row-wise argmax of ``q`` ``(B, n_actions)`` over the actions each row's mask allows;
    a row without a mask (None) or with an all-zero one takes the plain argmax."""
    values = q.numpy()
    if masks is None or all(m is None for m in masks):
        plain: npt.NDArray[np.int64] = values.argmax(axis=1)
        return plain
    allowed = np.stack([allowed_actions(m, values.shape[1]) for m in masks])
    best: npt.NDArray[np.int64] = np.where(allowed, values, -np.inf).argmax(axis=1)
    return best


def double_dqn_targets(
    rewards: Tensor,
    dones: Tensor,
    gamma: float | Tensor,
    next_q_online: Tensor,
    next_q_target: Tensor,
    next_masks: Tensor | None = None,
) -> Tensor:
    """The double-DQN regression targets ``(B,)``.

    ``a* = argmax_a Q_online(s', a)`` (the first maximum on ties; with ``next_masks``,
    ``(B, n_actions)`` bool, among the actions each row allows) and
    ``y = r + gamma * (1 - done) * Q_target(s', a*)``: selecting with one network and
    evaluating with the other is what removes DQN's max-operator overestimation. ``rewards``
    and ``dones`` are ``(B,)`` float (``done`` 1.0 where ``s'`` is terminal for the learner:
    an option's subgoal or the episode's end, not a time limit); the Q-values are
    ``(B, n_actions)``. ``gamma`` may be a ``(B,)`` tensor: ``gamma ** k`` for transitions
    that span k steps (n-step returns).

    The masks make the target the value of the policy that acts: a greedy policy that never
    takes a masked action gains nothing from its Q-value, and a masked action's Q-value that
    generalisation lifts above the others would otherwise lift the value of every state that
    leads to it (docs/design.md#greedy-actions-that-change-the-state).
    """
    if next_masks is not None:
        next_q_online = next_q_online.masked_fill(~next_masks, -torch.inf)
    best = next_q_online.argmax(dim=1, keepdim=True)
    next_value = next_q_target.gather(1, best).squeeze(1)
    return rewards + gamma * (1.0 - dones) * next_value


def size_mismatch(error: RuntimeError) -> str:
    """The line of torch's ``load_state_dict`` error that names the first tensor of another
    shape ("size mismatch for ..."), or its first line."""
    lines = str(error).strip().splitlines()
    return next((ln.strip() for ln in lines if "size mismatch" in ln), lines[0] if lines else "")


class DoubleDQN:
    """An online and a target ``QNetwork``, Adam, and the double-DQN update.

    ``n_actions`` is the width of the Q-value head: the environment's ``action_space.n``.
    ``seed`` None initialises the networks from torch's global generator (which the run
    seeds); an int initialises them from that seed and leaves the global generator alone.
    """

    score_name = "Q-values"
    """what ``action_scores`` gives (``hdreprel explain`` shows it by this name)"""

    def __init__(
        self,
        config: DQNConfig,
        image_shape: ImageShape | None,
        vector_dim: int,
        n_actions: int,
        *,
        seed: int | None = None,
    ) -> None:
        self.config = config
        self.image_shape = image_shape
        self.vector_dim = vector_dim
        self.n_actions = n_actions
        with _seeded(seed):
            self.online = QNetwork(
                image_shape,
                vector_dim,
                n_actions,
                config.hidden,
                config.channels,
                config.kernel,
            )
        self.target = copy.deepcopy(self.online)
        self.target.requires_grad_(False)
        self._online_params: list[Tensor] = list(self.online.parameters())
        # Each network's parameters are views of one flat tensor, so that one operation steps
        # them all, faster: Adam and the target's step
        # (docs/notes/update-speed.md#one-fused-adam-call-on-flat-parameters).
        self._online_flat = _flatten_parameters(self._online_params)
        self._target_flat = _flatten_parameters(list(self.target.parameters()))
        # The gradients live in one buffer, which update overwrites (one norm and one scale
        # clip them all); each parameter's .grad is its view of it, for Optimizer.step.
        self._grad_buffer, self._grads = _flat_views(
            [torch.zeros_like(p) for p in self._online_params]
        )
        for p, g in zip(self._online_params, self._grads, strict=True):
            p.grad = g
        self._adam_state: tuple[Tensor, Tensor, Tensor] | None = None  # see _fused_adam_step
        self.optimizer = self._new_optimizer()
        # A bfloat16 update runs on bfloat16 copies of both networks but for their Q-value
        # heads, which they share with the float32 networks. Each network's other parameters
        # are views of one flat tensor, so one copy refreshes a copy before each update; their
        # gradients go to one bfloat16 buffer, then one copy puts them into the float32 one.
        self._low: tuple[QNetwork, QNetwork, Tensor, Tensor, Tensor, Tensor] | None = None
        self._low_grads: list[Tensor] = self._grads
        self._low_buffer: Tensor | None = None
        if config.update_dtype == "bfloat16":
            online_low, online_low_flat = _low_precision(self.online)
            target_low, target_low_flat = _low_precision(self.target)
            body = online_low_flat.numel()
            self._low_buffer = torch.zeros(body, dtype=torch.bfloat16)
            self._low_grads, offset = [], 0
            for p, g in zip(online_low.parameters(), self._grads, strict=True):
                if p.dtype == torch.bfloat16:
                    self._low_grads.append(self._low_buffer[offset : offset + p.numel()].view_as(p))
                    offset += p.numel()
                else:
                    self._low_grads.append(g)
            self._low = (
                online_low,
                target_low,
                online_low_flat,
                target_low_flat,
                self._online_flat[:body],
                self._target_flat[:body],
            )
        self.updates = 0
        """Gradient steps taken so far (it times the target network's steps)."""

    # --- acting ------------------------------------------------------------------------------

    def q_values(
        self, image: npt.NDArray[np.float32] | None, vector: npt.NDArray[np.float32]
    ) -> npt.NDArray[np.float32]:
        """The online network's Q-values ``(n_actions,)`` of one observation."""
        with torch.inference_mode():
            return self._q_one(image, vector).numpy()

    def act(
        self,
        image: npt.NDArray[np.float32] | None,
        vector: npt.NDArray[np.float32],
        epsilon: float,
        rng: np.random.Generator,
        mask: Mask | None = None,
    ) -> int:
        """Epsilon-greedy: a uniform action with probability ``epsilon``, else the greedy one
        among the actions that ``mask`` allows (nonzero entries; None or all zero: any).

        ``rng`` draws only when ``epsilon`` > 0, so greedy acting consumes nothing.
        """
        if epsilon > 0.0 and rng.random() < epsilon:
            return int(rng.integers(self.n_actions))
        with torch.inference_mode():
            return int(masked_argmax(self._q_one(image, vector)[None], [mask])[0])

    def action_scores(
        self,
        images: list[npt.NDArray[np.float32] | None],
        vectors: list[npt.NDArray[np.float32]],
    ) -> Tensor:
        """The online network's action values ``(B, actions)`` for a batch of inputs (one
        forward pass; all images or none)."""
        with torch.inference_mode():
            image_batch = None if images[0] is None else torch.from_numpy(np.stack(images))  # type: ignore[arg-type]
            q: Tensor = self.online(image_batch, torch.from_numpy(np.stack(vectors)))
        return q

    def _q_one(
        self, image: npt.NDArray[np.float32] | None, vector: npt.NDArray[np.float32]
    ) -> Tensor:
        images = None if image is None else torch.as_tensor(image, dtype=torch.float32)[None]
        vectors = torch.as_tensor(vector, dtype=torch.float32)[None]
        q: Tensor = self.online(images, vectors)[0]
        return q

    # --- learning ----------------------------------------------------------------------------

    def update(self, batch: Batch, target_max: float | None = None) -> float:
        """One gradient step on ``batch``; returns its Huber loss. ``target_max`` clips the
        regression targets from above (a bound no return can exceed).

        One online forward pass over ``[s; s']`` serves both the loss (its first half) and
        the target's action choice (its second half: half as many, twice as large matrix
        products as two passes); the gradient is ``QNetwork.gradients``, the hand-written
        backward of that pass's first half; then gradient-norm clipping, Adam and the target
        network's step. It computes what the straightforward autograd update computes, up to
        float rounding (tests compare the two), and faster than the autograd update it replaced
        (docs/notes/update-speed.md#the-hand-written-update-against-autograd).
        """
        config = self.config
        n = len(batch)
        with torch.inference_mode():  # nothing here is differentiated
            online, target = self.online, self.target
            images = next_images = None
            if batch.images is not None and batch.next_images is not None:
                images = torch.cat((batch.images, batch.next_images))
            vectors = torch.cat((batch.vectors, batch.next_vectors))
            if self._low is not None:
                online, target, online_low, target_low, online_body, target_body = self._low
                online_low.copy_(online_body)
                target_low.copy_(target_body)
                vectors = vectors.to(torch.bfloat16)
                images = None if images is None else images.to(torch.bfloat16)
            q_both, tape = online.forward_taped(images, vectors)
            q = q_both[:n]
            if images is not None:
                next_images = images[n:]
            targets = double_dqn_targets(
                batch.rewards,
                batch.dones,
                torch.pow(config.gamma, batch.steps),
                q_both[n:],
                target.forward_taped(next_images, vectors[n:], tape.first_patches(n))[0],
                batch.next_masks,
            )
            if target_max is not None:
                targets = targets.clamp(max=target_max)
            taken = batch.actions.unsqueeze(1)
            q_taken = q.gather(1, taken).squeeze(1)
            loss = float(F.huber_loss(q_taken, targets, delta=config.huber_delta))
            # The mean Huber loss's derivative: each error clipped to +-delta, over n.
            error = (q_taken - targets).clamp_(-config.huber_delta, config.huber_delta)
            grad_q = torch.zeros_like(q).scatter_(1, taken, error.div_(n).unsqueeze(1))
            online.gradients(tape, grad_q, self._low_grads)
            if self._low_buffer is not None:
                self._grad_buffer[: self._low_buffer.numel()].copy_(self._low_buffer)
            if config.grad_clip is not None:
                _clip_grad_norm_(self._grad_buffer, config.grad_clip)
        with torch.no_grad():  # not in inference mode: Adam's state outlives the update
            if not self._fused_adam_step():
                self.optimizer.step()
        self.updates += 1
        if self.updates % config.target_update_every == 0:
            self._step_target()
        return loss

    def _fused_adam_step(self) -> bool:
        """``self.optimizer.step()`` by one direct call of its fused kernel on the flat
        parameters, where the optimizer is fused and has its state, one step count for all
        parameters (else False: the caller steps it, which creates the state). It is the same
        computation without ``Optimizer.step``'s bookkeeping and per-tensor work, in less than
        half the time (docs/notes/update-speed.md#one-fused-adam-call-on-flat-parameters).

        The state stays the optimizer's, a plain ``torch.optim.Adam`` state, except that the
        parameters' moments are views of two flat tensors, and their step counts views of one
        tensor, so that one ``add_`` counts them all (a state loaded from elsewhere is re-viewed
        so on its first step here). They stay distinct tensors: a plain Adam that loads the
        state steps each count once.
        """
        optimizer = self.optimizer
        group = optimizer.param_groups[0]
        plain = not group["amsgrad"] and not group.get("decoupled_weight_decay")
        if not (optimizer.state and group.get("fused") and plain):
            return False
        states = [optimizer.state[p] for p in self._online_params]
        flat = self._adam_state
        if flat is None or any(
            states[0][key]._base is not t for key, t in zip(_ADAM_STATE, flat, strict=True)
        ):
            if len({float(s["step"]) for s in states}) != 1:
                return False
            exp_avg, exp_avg_sq, steps = (_flatten_state(states, key) for key in _ADAM_STATE)
            flat = self._adam_state = (exp_avg, exp_avg_sq, steps)
        exp_avg, exp_avg_sq, steps = flat
        steps.add_(1)
        beta1, beta2 = group["betas"]
        torch._fused_adam_(
            [self._online_flat],
            [self._grad_buffer],
            [exp_avg],
            [exp_avg_sq],
            [],
            [steps[0]],
            amsgrad=False,
            lr=group["lr"],
            beta1=beta1,
            beta2=beta2,
            weight_decay=group["weight_decay"],
            eps=group["eps"],
            maximize=group["maximize"],
        )
        return True

    def _step_target(self) -> None:
        with torch.no_grad():
            if self.config.target_tau == 1.0:
                self._target_flat.copy_(self._online_flat)
            else:
                self._target_flat.lerp_(self._online_flat, self.config.target_tau)

    def _new_optimizer(self) -> torch.optim.Adam:
        config = self.config
        try:
            # One fused kernel for all parameters: fewer ops than foreach, far fewer than a loop.
            return torch.optim.Adam(
                self._online_params, lr=config.lr, eps=config.adam_eps, fused=True
            )
        except RuntimeError:  # fused Adam is not built for this device or torch version
            return torch.optim.Adam(
                self._online_params, lr=config.lr, eps=config.adam_eps, foreach=True
            )

    # --- checkpoints and transfer ------------------------------------------------------------

    def state_dict(self) -> dict[str, Any]:
        """Everything a resumed run needs to continue bit-exactly: both networks, the optimizer
        state, the update counter (and the config and the number of actions, for the
        record)."""
        return {
            "online": self.online.state_dict(),
            "target": self.target.state_dict(),
            "optimizer": self.optimizer.state_dict(),
            "updates": self.updates,
            "config": {**dataclasses.asdict(self.config), "n_actions": self.n_actions},
        }

    def load_state_dict(self, state: Mapping[str, Any]) -> None:
        """Restore what ``state_dict`` saved into a learner of the same shape."""
        self.online.load_state_dict(state["online"])
        self.target.load_state_dict(state["target"])
        self.optimizer.load_state_dict(state["optimizer"])
        self.updates = int(state["updates"])

    def network_state(self) -> dict[str, Any]:
        """A copy of both networks' parameters alone: what a transfer takes along."""
        return {
            "online": {k: v.detach().clone() for k, v in self.online.state_dict().items()},
            "target": {k: v.detach().clone() for k, v in self.target.state_dict().items()},
        }

    def load_networks_from(self, other_state: Mapping[str, Any]) -> None:
        """Start from another learner's networks (``network_state`` or ``state_dict``) of the
        same shape, with a fresh optimizer: transfer keeps what was learned, not Adam's
        moments. The update counter is left as it is."""
        self.online.load_state_dict(other_state["online"])
        self.target.load_state_dict(other_state["target"])
        self.optimizer = self._new_optimizer()


def _flat_views(tensors: Sequence[Tensor]) -> tuple[Tensor, list[Tensor]]:
    """One new flat tensor holding ``tensors``' values in order, and each one's view of it."""
    flat = torch.cat([t.detach().reshape(-1) for t in tensors])
    views, offset = [], 0
    for t in tensors:
        views.append(flat[offset : offset + t.numel()].view_as(t))
        offset += t.numel()
    return flat, views


def _flatten_parameters(params: Sequence[Tensor]) -> Tensor:
    """Make ``params`` views of one new flat tensor (same values, same order); return it."""
    flat, views = _flat_views(params)
    for p, view in zip(params, views, strict=True):
        p.data = view
    return flat


_ADAM_STATE = ("exp_avg", "exp_avg_sq", "step")
"""The per-parameter tensors of a plain Adam state, in the order ``_fused_adam_step`` keeps
them flat."""


def _flatten_state(states: Sequence[dict[str, Tensor]], key: str) -> Tensor:
    """Make each state's ``key`` tensor a view of one new flat tensor (as
    ``_flatten_parameters``); return it."""
    flat, views = _flat_views([s[key] for s in states])
    for s, view in zip(states, views, strict=True):
        s[key] = view
    return flat


def _low_precision(net: QNetwork) -> tuple[QNetwork, Tensor]:
    """A bfloat16 copy of ``net`` for updates, sharing its float32 Q-value head, and the flat
    tensor whose views the copy's other parameters are (in ``parameters()`` order; the head is
    last)."""
    head = net.linears[-1]
    low = copy.deepcopy(net).to(torch.bfloat16)
    low.requires_grad_(False)
    low.linears[-1].weight, low.linears[-1].bias = head.weight, head.bias
    body = [p for p in low.parameters() if p.dtype == torch.bfloat16]
    return low, _flatten_parameters(body)


def _clip_grad_norm_(grads: Tensor, max_norm: float) -> None:
    """``nn.utils.clip_grad_norm_`` of gradients kept in one flat tensor: scale them so that
    their 2-norm is at most ``max_norm``."""
    scale = max_norm / (float(torch.linalg.vector_norm(grads)) + 1e-6)
    if scale < 1.0:
        grads.mul_(scale)


@contextlib.contextmanager
def _seeded(seed: int | None) -> Iterator[None]:
    """Run the block on torch's CPU generator seeded with ``seed``, then restore it."""
    if seed is None:
        yield
        return
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(seed)
        yield
