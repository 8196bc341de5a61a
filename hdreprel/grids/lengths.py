"""The report's episode lengths (``[report] lengths``): each cell's greedy episode length at
the end against the shortest episodes the evaluation seeds allow.

A plan choice is measured by how long the greedy agent's episodes are, so the report needs
the floor: the shortest episode from each evaluation seed's start, found exactly by a
breadth-first search over the environment's states (hdreprel.envs.walks.shortest_actions,
over pickled copies; exact where the facts are the whole state and the steps deterministic,
as in every bundled domain). The evaluation seeds are the runs' own: ``EVAL_SEED_BASE + i``
for each of their ``eval_episodes``.
"""

from __future__ import annotations

from functools import cache

import numpy as np

from hdreprel.config import EVAL_SEED_BASE, TrainConfig
from hdreprel.envs.presets import make_task
from hdreprel.envs.walks import legal_actions, shortest_actions
from hdreprel.grids.results import Results
from hdreprel.grids.rows import with_ci
from hdreprel.grids.statistics import interval

SEARCH_LIMIT = 2_000_000
"""Environment steps (on copies) the search for one seed's shortest episode may take."""


@cache
def shortest_lengths(domain: str, task: str, seeds: tuple[int, ...]) -> tuple[int | None, ...]:
    """The fewest steps that complete ``task`` of ``domain`` from the reset of each of
    ``seeds`` (None: no completion within SEARCH_LIMIT)."""
    env = make_task(domain, task)
    try:
        found = []
        for seed in seeds:
            _, info = env.reset(seed=seed)
            path = shortest_actions(env, legal_actions(info), limit=SEARCH_LIMIT)
            found.append(None if path is None else len(path))
        return tuple(found)
    finally:
        env.close()


def lengths_section(results: Results) -> list[str]:
    """The table of greedy episode lengths at the end, per cell, with each task's shortest."""
    if not results.grid.get("lengths"):
        return []
    lines = [
        "## Greedy episode length against the shortest",
        "",
        "The greedy episodes' mean length at the last evaluation (the 20 evaluation seeds; an "
        "episode that fails counts its whole limit), per cell a mean over seeds with its 95% "
        "CI, against the shortest episodes those seeds allow, found exactly by a breadth-first "
        "search over the environment's states from each seed's start "
        "(`hdreprel.grids.lengths`). The ratio is the cell's mean over the shortest mean.",
        "",
        "| task | shortest, mean over the evaluation seeds | agent | seeds | final success "
        "| final length | over the shortest |",
        "|---|---|---|---|---|---|---|",
    ]
    for task, agent, runs in results.cells():
        final = [float(r.lengths[-1]) for r in runs if r.lengths.size]
        if not final or not np.all(np.isfinite(final)):
            continue
        shortest = _task_shortest(results, task)  # one search a task (shortest_lengths)
        success = interval([float(r.success[-1]) for r in runs])
        mean = interval(final)
        ratio = "-" if shortest is None else f"{mean[0] / shortest:.2f}"
        floor = "-" if shortest is None else f"{shortest:.1f}"
        lines.append(
            f"| {task} | {floor} | {results.label(agent)} | {len(runs)} "
            f"| {with_ci(success)} | {with_ci(mean, 1)} | {ratio} |"
        )
    return [*lines, ""]


def _task_shortest(results: Results, task: str) -> float | None:
    """The mean shortest episode over the evaluation seeds of ``task``'s runs."""
    specs = [s for s in results.grid["runs"].values() if s["task"] == task]
    if not specs:
        return None
    config = TrainConfig.from_json(specs[0]["config"])
    seeds = tuple(EVAL_SEED_BASE + i for i in range(config.run.eval_episodes))
    found = shortest_lengths(config.run.domain, config.run.task, seeds)
    if any(f is None for f in found):
        return None
    return float(np.mean([f for f in found if f is not None]))


__all__ = ["lengths_section", "shortest_lengths"]
