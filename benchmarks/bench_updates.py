"""Double-DQN updates per second and action-selection latency, on one CPU thread.

Usage: ``python benchmarks/bench_updates.py [--seconds 0.25] [--repeats 12]``. For a taxi-sized
network (image 1x8x8, vector 27: the baseline's input; an option's vector is smaller) and a
Craftworld-sized one (image 1x10x10, vector 48), both with the paper's MLP (256x256, 6 actions)
and batch 128, it times

- ``update``: ``DoubleDQN.update`` alone, float32, on batches sampled up front;
- ``bf16 update``: the same with ``update_dtype="bfloat16"`` (matrix products in bfloat16;
  what training uses by default on a CPU with AMX units);
- ``bf16 batch 8``: the bfloat16 update on batches of 8: nearly all of it is the fixed cost of
  an update's ~150 small tensor operations, the part that does not shrink with the batch;
- ``sample+update``: ``ReplayBuffer.sample`` then the float32 ``update``;
- ``plain``: a straightforward double-DQN update of the same network (``nn.Conv2d`` layers,
  default Adam and clipping), the yardstick the update is meant to beat;
- ``act``: one greedy ``DoubleDQN.act`` on a single observation (µs per call).

The figures are measured in short windows taken in turns (so a busy spell of the machine
slows all of them alike), ``--repeats`` windows each; the best and the median are printed.
"""

from __future__ import annotations

import argparse
import copy
import statistics
import time
from collections.abc import Callable

import numpy as np
import torch
import torch.nn.functional as F
from machine import machine_line, update_dtypes
from torch import nn

from hdreprel.config import DQNConfig
from hdreprel.learning.dqn import DoubleDQN, configure_torch
from hdreprel.learning.nets import ImageShape
from hdreprel.learning.replay import Batch, ReplayBuffer

_NETWORKS: tuple[tuple[str, ImageShape, int], ...] = (
    ("taxi", (1, 8, 8), 27),
    ("craftworld", (1, 10, 10), 48),
)
_ACTIONS = 6  # both environments'
_BATCH = 128
_SMALL_BATCH = 8
_FILL = 10_000
_PRESAMPLED = 32


def filled_buffer(
    image_shape: ImageShape, vector_dim: int, rng: np.random.Generator
) -> ReplayBuffer:
    """A buffer of ``_FILL`` random transitions with images of the envs' three grey levels."""
    buffer = ReplayBuffer(_FILL, image_shape, vector_dim)
    shape = (_FILL, *image_shape)
    buffer.add_batch(
        (rng.integers(0, 3, size=shape) / 2).astype(np.float32),
        rng.random((_FILL, vector_dim), dtype=np.float32),
        rng.integers(0, 6, size=_FILL),
        rng.normal(size=_FILL).astype(np.float32),
        (rng.integers(0, 3, size=shape) / 2).astype(np.float32),
        rng.random((_FILL, vector_dim), dtype=np.float32),
        rng.random(_FILL) < 0.05,
    )
    return buffer


class _PlainQNetwork(nn.Module):
    """The same network written the obvious way: ``nn.Conv2d`` layers, then the MLP."""

    def __init__(self, image_shape: ImageShape, vector_dim: int) -> None:
        super().__init__()
        self.cnn = nn.Sequential(
            nn.Conv2d(image_shape[0], 16, 4), nn.ReLU(), nn.Conv2d(16, 32, 4), nn.ReLU()
        )
        flat = self.cnn(torch.zeros(1, *image_shape)).flatten(1).shape[1]
        self.mlp = nn.Sequential(
            nn.Linear(flat + vector_dim, 256),
            nn.ReLU(),
            nn.Linear(256, 256),
            nn.ReLU(),
            nn.Linear(256, _ACTIONS),
        )

    def forward(self, image: torch.Tensor, vector: torch.Tensor) -> torch.Tensor:
        q: torch.Tensor = self.mlp(torch.cat((self.cnn(image).flatten(1), vector), dim=1))
        return q


def plain_update_step(image_shape: ImageShape, vector_dim: int) -> Callable[[Batch], float]:
    """A straightforward double-DQN update of the paper's network, for comparison."""
    online = _PlainQNetwork(image_shape, vector_dim)
    target = copy.deepcopy(online)
    optimizer = torch.optim.Adam(online.parameters(), lr=3e-3)

    def update(batch: Batch) -> float:
        assert batch.images is not None and batch.next_images is not None
        q = online(batch.images, batch.vectors).gather(1, batch.actions[:, None]).squeeze(1)
        with torch.no_grad():
            best = online(batch.next_images, batch.next_vectors).argmax(1, keepdim=True)
            next_q = target(batch.next_images, batch.next_vectors).gather(1, best).squeeze(1)
            y = batch.rewards + 0.99 * (1 - batch.dones) * next_q
        loss = F.smooth_l1_loss(q, y)
        optimizer.zero_grad()
        torch.autograd.backward(loss)
        nn.utils.clip_grad_norm_(online.parameters(), 10.0)
        optimizer.step()
        with torch.no_grad():
            for t, o in zip(target.parameters(), online.parameters(), strict=True):
                t.mul_(0.99).add_(o, alpha=0.01)
        return float(loss.item())

    return update


def rates_in_turns(
    steps: dict[str, Callable[[], object]], seconds: float, repeats: int
) -> dict[str, list[float]]:
    """Calls per second of each step, ``repeats`` windows of about ``seconds`` each, in turns."""
    per_window = {}
    for name, step in steps.items():  # warm-up, and a call count for one window
        calls, start = 0, time.perf_counter()
        while time.perf_counter() - start < max(0.3, seconds):
            step()
            calls += 1
        per_window[name] = max(1, int(calls / (time.perf_counter() - start) * seconds))
    measured: dict[str, list[float]] = {name: [] for name in steps}
    for _ in range(repeats):
        for name, step in steps.items():
            start = time.perf_counter()
            for _ in range(per_window[name]):
                step()
            measured[name].append(per_window[name] / (time.perf_counter() - start))
    return measured


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=0.25, help="length of one window")
    parser.add_argument("--repeats", type=int, default=12, help="windows per figure")
    args = parser.parse_args()
    configure_torch(1)
    print(machine_line(f"float32 and bfloat16, one column each; {update_dtypes()}"))
    print(f"torch {torch.__version__}, 1 thread, batch {_BATCH}; best / median of {args.repeats}")
    header = (
        "update/s",
        "bf16 update/s",
        f"bf16 batch {_SMALL_BATCH}/s",
        "sample+update/s",
        "plain/s",
        "act µs",
    )
    print(f"{'network':<24}" + "".join(f"{h:>18}" for h in header))
    for name, image_shape, vector_dim in _NETWORKS:
        rng = np.random.default_rng(0)
        buffer = filled_buffer(image_shape, vector_dim, rng)
        dqn = DoubleDQN(
            DQNConfig(update_dtype="float32"), image_shape, vector_dim, _ACTIONS, seed=0
        )
        low = DoubleDQN(
            DQNConfig(update_dtype="bfloat16"), image_shape, vector_dim, _ACTIONS, seed=0
        )
        plain = plain_update_step(image_shape, vector_dim)
        batches = [buffer.sample(_BATCH, rng) for _ in range(_PRESAMPLED)]
        small = [buffer.sample(_SMALL_BATCH, rng) for _ in range(_PRESAMPLED)]
        image = batches[0].images
        assert image is not None
        obs_image, obs_vector = image[0].numpy(), batches[0].vectors[0].numpy()
        turn = iter(range(1 << 62))
        steps: dict[str, Callable[[], object]] = {
            "update": lambda: dqn.update(batches[next(turn) % _PRESAMPLED]),  # noqa: B023
            "bf16 update": lambda: low.update(batches[next(turn) % _PRESAMPLED]),  # noqa: B023
            "bf16 small": lambda: low.update(small[next(turn) % _PRESAMPLED]),  # noqa: B023
            "sample+update": lambda: dqn.update(buffer.sample(_BATCH, rng)),  # noqa: B023
            "plain": lambda: plain(batches[next(turn) % _PRESAMPLED]),  # noqa: B023
            "act": lambda: dqn.act(obs_image, obs_vector, 0.0, rng),  # noqa: B023
        }
        measured = rates_in_turns(steps, args.seconds, args.repeats)
        cells = []
        for step_name, rates in measured.items():
            if step_name == "act":  # a latency: the best is the smallest
                best, median = 1e6 / max(rates), 1e6 / statistics.median(rates)
            else:
                best, median = max(rates), statistics.median(rates)
            cells.append(f"{best:>9.0f} / {median:<6.0f}")
        label = f"{name} {'x'.join(map(str, image_shape))} + {vector_dim}"
        print(f"{label:<24}" + "".join(f"{c:>18}" for c in cells))


if __name__ == "__main__":
    main()
