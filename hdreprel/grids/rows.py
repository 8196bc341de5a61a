"""One (task, agent) cell of a report: its runs summed up (``TaskRow``), and how a report
writes the figures: steps in thousands, a mean with its interval."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

from hdreprel.grids.results import Run
from hdreprel.grids.statistics import interval


def thousands(step: float) -> str:
    """Steps in thousands, to the nearest half thousand: 29K, 23.5K."""
    return f"{round(step / 500) / 2:g}K"


def with_ci(
    v: tuple[float, float, float], digits: int = 2, fmt: Callable[[float], str] | None = None
) -> str:
    show = fmt or (lambda x: f"{x:.{digits}f}")
    if v[1] == v[2]:
        return show(v[0])
    return f"{show(v[0])} [{show(v[1])}, {show(v[2])}]"


@dataclass(frozen=True)
class TaskRow:
    """One (task, agent) line of the results table."""

    task: str
    agent: str
    runs: list[Run]

    @property
    def firsts(self) -> list[int | None]:
        return [r.first_success() for r in self.runs]

    def first_mean(self) -> tuple[tuple[float, float, float], bool]:
        """Mean steps to >= 95% with a never-reaching seed counted at its budget (so the
        mean is then a lower bound: True)."""
        values = [
            f if f is not None else r.budget for f, r in zip(self.firsts, self.runs, strict=True)
        ]
        return interval(values), any(f is None for f in self.firsts)

    def final(self) -> tuple[float, float, float]:
        return interval([float(r.success[-1]) for r in self.runs])

    def auc(self) -> tuple[float, float, float]:
        return interval([r.auc() for r in self.runs])


def first_with_ci(row: TaskRow) -> str:
    """Mean steps to the first evaluation >= 95% with its CI, ≥ where it is a lower bound."""
    mean, censored = row.first_mean()
    return ("≥ " if censored else "") + with_ci(mean, fmt=thousands)


def seeds_text(n: int) -> str:
    """A count of seeds in words: 1 seed, 5 seeds."""
    return f"{n} seed" + ("" if n == 1 else "s")


def first_text(row: TaskRow, short: bool = False) -> str:
    """Mean steps to the first evaluation >= 95%, and how many seeds never got there
    (``short``: "(1 never)", for the README's table)."""
    mean, censored = row.first_mean()
    never = sum(f is None for f in row.firsts)
    text = ("≥ " if censored else "") + thousands(mean[0])
    seeds = "" if short else f" of {seeds_text(len(row.runs))}"
    return text + (f" ({never}{seeds} never)" if never else "")
