"""Where a run reports as it trains: time per part, the learning-curve PNG, TensorBoard, the
progress line and its structured record (progress.jsonl, which a grid's bar reads)."""

from __future__ import annotations

import json
import os
import sys
import time
from collections.abc import Iterable, Iterator
from contextlib import contextmanager
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path
from typing import Any

import numpy as np

from hdreprel.errors import CheckpointError
from hdreprel.files import replacing


@dataclass
class Timers:
    """Seconds spent per part of training, for the progress line and ``make bench``."""

    seconds: dict[str, float] = field(default_factory=dict)

    @contextmanager
    def time(self, name: str) -> Iterator[None]:
        t0 = time.perf_counter()
        try:
            yield
        finally:
            self.seconds[name] = self.seconds.get(name, 0.0) + time.perf_counter() - t0


def steps_label(value: float, _position: object = None) -> str:
    """An axis label for a step count: 0, 500, 25K, 1.5M."""
    for size, suffix in ((1e6, "M"), (1e3, "K")):
        if abs(value) >= size:
            return f"{value / size:g}{suffix}"
    return f"{value:g}"


def plot_learning_curve(rows: list[dict[str, Any]], path: Path, title: str) -> bool:
    """Write the learning-curve PNG; False when matplotlib is not installed."""
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
        import matplotlib.ticker
    except ImportError:
        return False
    steps = [float(r["step"]) for r in rows]
    fig, (ax_r, ax_s) = plt.subplots(1, 2, figsize=(10, 3.6))
    ax_r.plot(steps, [float(r["eval_return"]) for r in rows], marker=".")
    ax_r.set(xlabel="environment steps", ylabel="greedy return (environment reward)")
    ax_s.plot(steps, [float(r["eval_success"]) for r in rows], marker=".", color="tab:green")
    ax_s.set(xlabel="environment steps", ylabel="greedy success rate", ylim=(-0.02, 1.02))
    labels = matplotlib.ticker.FuncFormatter(steps_label)
    for ax in (ax_r, ax_s):
        ax.grid(alpha=0.3)
        ax.xaxis.set_major_formatter(labels)  # 200K, not 200000 (they ran together)
    fig.suptitle(title)
    fig.tight_layout()
    try:
        with replacing(path, ".tmp.png") as tmp:  # matplotlib reads the format from it
            fig.savefig(tmp, dpi=110)
    finally:
        plt.close(fig)
    return True


class TensorBoard:
    """TensorBoard events when the package is there; nothing otherwise."""

    def __init__(self, folder: Path) -> None:
        try:
            from torch.utils.tensorboard import SummaryWriter
        except ImportError:
            self.writer = None
        else:
            self.writer = SummaryWriter(str(folder))

    def scalars(self, step: int, values: dict[str, float]) -> None:
        if self.writer is not None:
            for k, v in values.items():
                self.writer.add_scalar(k, v, step)
            self.writer.flush()

    def close(self) -> None:
        if self.writer is not None:
            self.writer.close()


@dataclass(frozen=True)
class ProgressRecord:
    """One progress update of a training run, a line of its progress.jsonl."""

    step: int
    """environment steps done"""
    total: int
    """environment steps the run trains to"""
    steps_per_second: float
    """since this process started (or resumed) the run"""
    epsilon: float
    time: float
    """when, in seconds since the epoch"""

    def to_json(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_json(cls, data: Any) -> ProgressRecord:
        """The record of a line's object (keys it does not know are passed over); a
        ValueError where it is not one."""
        if not isinstance(data, dict) or not data.keys() >= PROGRESS_KEYS:
            raise ValueError(f"not a progress record: {data!r}")
        try:
            return cls(
                int(data["step"]),
                int(data["total"]),
                float(data["steps_per_second"]),
                float(data["epsilon"]),
                float(data["time"]),
            )
        except (TypeError, ValueError) as e:
            raise ValueError(f"not a progress record: {data!r}") from e


PROGRESS_KEYS = frozenset(f.name for f in fields(ProgressRecord))
PROGRESS_TAIL = 4096
"""The bytes at the end of progress.jsonl that ``last_progress`` reads: several lines."""


def last_progress(path: Path) -> ProgressRecord | None:
    """The last whole record of the progress.jsonl at ``path``, or None where it has none
    (no file, or not one whole line yet). A last line cut short (a writer stopped mid-line)
    or any other line that is no record is passed over."""
    try:
        with open(path, "rb") as f:
            f.seek(0, os.SEEK_END)
            f.seek(max(0, f.tell() - PROGRESS_TAIL))
            tail = f.read()
    except OSError:
        return None
    for line in reversed(tail.split(b"\n")[:-1]):  # the part after the last newline is cut
        try:
            return ProgressRecord.from_json(json.loads(line))
        except ValueError:  # json's errors are ValueErrors too, a line cut at the front
            continue
    return None


class ProgressLine:
    """A progress line on stderr (``enabled``): env steps/s, epsilon, recent return and
    success; and, where ``file`` is given, each update's ``ProgressRecord`` appended to it as
    a JSON line, whether or not the line is shown."""

    def __init__(
        self, total: int, enabled: bool, every: float = 2.0, file: Path | None = None
    ) -> None:
        self.total = total
        self.enabled = enabled
        self.every = every
        self.file = file
        self.tty = sys.stderr.isatty()
        self.t0 = self.last = time.perf_counter()
        self.step0 = 0
        self.printed = -1  # the step of the last line written

    def start(self, step: int) -> None:
        self.step0 = step
        self.t0 = self.last = time.perf_counter()

    def update(
        self, step: int, epsilon: float, recent: Iterable[tuple[float, bool]], force: bool = False
    ) -> None:
        now = time.perf_counter()
        if not (self.enabled or self.file) or (now - self.last < self.every and not force):
            return
        shown = self.enabled and not (force and step == self.printed and not self.tty)
        new = step != self.printed  # the final update may repeat the last one's step
        if not shown and not new:
            return  # the final line is already in the log
        self.last, self.printed = now, step
        rate = (step - self.step0) / max(now - self.t0, 1e-9)
        if self.file is not None and new:
            self._record(ProgressRecord(step, self.total, round(rate, 1), epsilon, time.time()))
        if shown:
            self._show(step, rate, epsilon, recent, force)

    def _show(
        self,
        step: int,
        rate: float,
        epsilon: float,
        recent: Iterable[tuple[float, bool]],
        force: bool,
    ) -> None:
        episodes = list(recent)
        ret = np.mean([r for r, _ in episodes]) if episodes else float("nan")
        succ = np.mean([s for _, s in episodes]) if episodes else float("nan")
        line = (
            f"step {step:>8}/{self.total} | {rate:7.0f} steps/s | eps {epsilon:.3f} | "
            f"return {ret:8.2f} | success {succ:.2f}"
        )
        end = "\r" if self.tty and not force else "\n"
        print(line, end=end, file=sys.stderr, flush=True)

    def _record(self, record: ProgressRecord) -> None:
        """Append ``record`` as one line; a line an earlier writer left cut short is ended
        first, so that it spoils only itself."""
        assert self.file is not None
        line = json.dumps(record.to_json()) + "\n"
        try:
            with open(self.file, "a+b") as f:
                if f.tell() > 0:
                    f.seek(-1, os.SEEK_END)
                    if f.read(1) != b"\n":
                        line = "\n" + line
                f.write(line.encode())
        except OSError as e:
            raise CheckpointError(f"cannot write {self.file}: {e.strerror or e}") from e
