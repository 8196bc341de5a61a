"""The report's updates (``[report] updates``): per cell, the learners' updates done by the
first evaluation at 95% greedy success, and over the whole run.

Updates are most of a run's time (docs/benchmarks.md), so a replay ratio is judged by what
it buys per update: a lower ``updates_per_step`` that needs more steps to 95% may still need
fewer updates. Unlike seconds, an update count is the same on every machine and in every
sitting; the time it stands for is one update's cost, measured in ``make bench``.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from hdreprel.grids.results import Results, Run
from hdreprel.grids.rows import TaskRow, thousands, with_ci
from hdreprel.grids.statistics import interval


def updates_to_success(run: Run) -> tuple[float, bool]:
    """The updates done by ``run``'s first evaluation at >= 95%, and whether it reached one
    (if not: its updates at the end, a lower bound)."""
    at = run.first_success_index()
    return float(run.updates[-1 if at is None else at]), at is not None


def _shown(v: tuple[float, float, float], fmt: Callable[[float], str]) -> str:
    """A mean with its interval, the interval left out where its ends read the same."""
    return fmt(v[0]) if fmt(v[1]) == fmt(v[2]) else with_ci(v, fmt=fmt)


def updates_section(results: Results) -> list[str]:
    """The table of updates per cell: to the first 95%, and over the run."""
    if not results.grid.get("updates"):
        return []
    lines = [
        "## Updates",
        "",
        "The learners' updates (the `updates` column of metrics.csv) done by the first "
        "evaluation at ≥ 95% greedy success, and over the whole run, per cell a mean over "
        "seeds with its 95% CI; a seed that never reaches 95% is counted at its last "
        "evaluation, so a mean marked ≥ is a lower bound (`hdreprel.grids.updates`).",
        "",
        "| task | agent | seeds | updates per step | first evaluation ≥ 95% "
        "| updates to it | updates over the run |",
        "|---|---|---|---|---|---|---|",
    ]
    for task, agent, runs in results.cells():
        if not all(r.updates.size and np.isfinite(r.updates).all() for r in runs):
            continue  # runs that did not count their updates (a library's learners)
        reached = [updates_to_success(r) for r in runs]
        bound = "" if all(hit for _, hit in reached) else "≥ "
        first = interval([u for u, _ in reached])
        total = interval([float(r.updates[-1]) for r in runs])
        ratio = interval([float(r.updates[-1]) / float(r.steps[-1]) for r in runs])
        steps, _ = TaskRow(task, agent, runs).first_mean()  # never: counted at the budget
        to_95 = (bound + _shown(v, thousands) for v in (steps, first))
        lines.append(
            f"| {task} | {results.label(agent)} | {len(runs)} "
            f"| {_shown(ratio, '{:.2f}'.format)} | {' | '.join(to_95)} "
            f"| {_shown(total, thousands)} |"
        )
    return [*lines, ""]


__all__ = ["updates_section", "updates_to_success"]
