"""A grid's runs read back for its report: each finished run's curve and zero-shot evaluations,
and, for every run that does not count, why.

Only finished runs whose config is the one the grid asks for, and whose metrics.csv is whole
and holds every evaluation up to the step summary.json gives, count; the others are listed
with the reason, never averaged in.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from hdreprel.config import TrainConfig
from hdreprel.errors import CheckpointError
from hdreprel.files import read_text
from hdreprel.grids.grid import ZeroShot

SUCCESS = 0.95
"""The greedy success an evaluation must reach for 'steps to >= 95%'."""
AGENT_NAMES = {"hdreprel": "HDRePReL", "dqn": "DQN"}


@dataclass(frozen=True)
class Run:
    """One finished run as the report reads it."""

    name: str
    task: str
    agent: str
    seed: int
    steps: np.ndarray
    success: np.ndarray
    returns: np.ndarray
    budget: int
    zero_shot: dict[int, float | None]
    """Success per passenger count; None where the agent cannot take that many."""

    def first_success(self) -> int | None:
        """The step of the first evaluation at >= 95% greedy success, None if none is."""
        hits = np.flatnonzero(self.success >= SUCCESS)
        return int(self.steps[hits[0]]) if hits.size else None

    def auc(self) -> float:
        """Area under the success curve over the budget, as a mean success in [0, 1]."""
        if self.steps.size < 2:
            return float(self.success[0]) if self.success.size else 0.0
        areas = (self.success[1:] + self.success[:-1]) / 2 * np.diff(self.steps)
        return float(areas.sum() / (self.steps[-1] - self.steps[0]))


@dataclass
class Results:
    """Every run of a grid, read and sorted into what counts and what does not."""

    grid: dict[str, Any]
    runs: dict[tuple[str, str], list[Run]] = field(default_factory=dict)
    excluded: list[tuple[str, str]] = field(default_factory=list)
    """(run, why) of each run that is not counted: unfinished, missing, another config,
    damaged files."""
    damaged: list[tuple[str, str]] = field(default_factory=list)
    """(run, why) of the excluded runs whose files cannot be read or were cut."""

    def of(self, task: str, agent: str) -> list[Run]:
        return self.runs.get((task, agent), [])

    @property
    def agents(self) -> list[str]:
        seen = dict.fromkeys(r["agent"] for r in self.grid["runs"].values())
        return list(seen)


def read_results(root: Path) -> Results:
    """The grid's runs under ``root``; raises ValueError when ``root`` holds no grid."""
    grid_file = root / "grid.json"
    if not grid_file.exists():
        raise ValueError(f"{root} holds no grid.json: give the --out or --results folder of a grid")
    try:
        grid = json.loads(read_text(grid_file, "a grid.json"))
    except (OSError, ValueError) as e:
        raise ValueError(f"{grid_file} is unreadable: {getattr(e, 'strerror', None) or e}") from e
    results = Results(grid)
    sized = {t["name"]: zero_shot_of(t).parameter for t in grid["tasks"] if t.get("zero_shot")}
    for name, spec in grid["runs"].items():
        folder = root / name
        try:
            rows = _counted_rows(folder, TrainConfig.from_json(spec["config"]))
            run = _read_run(folder, name, spec, sized.get(spec["task"]), rows)
        except _NotCounted as e:
            results.excluded.append((name, e.why))
            if e.damaged:
                results.damaged.append((name, e.why))
            continue
        results.runs.setdefault((spec["task"], spec["agent"]), []).append(run)
    return results


class _NotCounted(Exception):
    """Why a run is left out of the report (``damaged``: a file of it cannot be read or was
    cut, rather than the run not being done)."""

    def __init__(self, why: str, damaged: bool = False) -> None:
        self.why, self.damaged = why, damaged
        super().__init__(why)


def zero_shot_of(task: dict[str, Any]) -> ZeroShot:
    """A grid.json task's zero-shot evaluations: ``{"passengers": [2, 3], "episodes": 100}``."""
    return ZeroShot.from_json(task["zero_shot"])


def _counted_rows(folder: Path, wanted: TrainConfig) -> list[dict[str, str]]:
    """The metrics rows of the run in ``folder`` if it counts: run with the ``wanted`` config,
    finished, its metrics.csv whole and holding every evaluation up to the step its
    summary.json gives (``RunFolder.evaluations``); raises _NotCounted, saying why, if not."""
    from hdreprel.runs.folder import RunFolder

    run = RunFolder(folder)
    if not run.config_file.exists():
        raise _NotCounted("not run yet")
    try:
        saved = TrainConfig.load(run.config_file)
    except ValueError as e:
        raise _NotCounted(_within(folder, e), damaged=True) from e
    differ = saved.differences(wanted)
    if differ:
        text = ", ".join(
            f"{k} {there!r} (the grid: {grid!r})" for k, (there, grid) in differ.items()
        )
        raise _NotCounted(f"another config: {text}")
    try:
        state, why = run.state()
        if state == "interrupted":
            rows = run.metric_rows()
            at = rows[-1]["step"] if rows else 0
            raise _NotCounted(f"unfinished (at step {at} of {wanted.run.steps})")
        if state != "finished":
            raise _NotCounted(f"{state} ({why})" if why else state)
        step = (run.summary() or {}).get("step")
        if not isinstance(step, int) or isinstance(step, bool):
            raise _NotCounted("summary.json gives no step it finished at", damaged=True)
        return run.evaluations(step, wanted.run.eval_every, final=True)
    except CheckpointError as e:
        raise _NotCounted(_within(folder, e), damaged=True) from e


def _within(folder: Path, error: Exception) -> str:
    """``error``'s message with the files of the run ``folder`` named by their names alone
    (results.md is committed: no machine's paths in it)."""
    return str(error).replace(f"{folder}{os.sep}", "")


def _read_run(
    folder: Path,
    name: str,
    spec: dict[str, Any],
    parameter: str | None,
    rows: list[dict[str, str]],
) -> Run:
    """One run of metrics ``rows`` and its zero-shot evaluations; ``parameter`` is the size
    those change."""
    zero_shot: dict[int, float | None] = {}
    path = folder / "zero_shot.json"
    if parameter is not None and path.exists():
        try:
            for r in json.loads(read_text(path, "a zero_shot.json"))["results"]:
                zero_shot[int(r[parameter])] = r.get("success_rate")
        except (OSError, ValueError, KeyError, TypeError, AttributeError) as e:
            why = getattr(e, "strerror", None) or f"{type(e).__name__}: {e}"
            raise _NotCounted(f"zero_shot.json is unreadable: {why}", damaged=True) from e
    return Run(
        name=name,
        task=spec["task"],
        agent=spec["agent"],
        seed=int(spec["seed"]),
        steps=np.array([int(r["step"]) for r in rows]),
        success=np.array([float(r["eval_success"]) for r in rows]),
        returns=np.array([float(r["eval_return"]) for r in rows]),
        budget=int(spec["config"]["steps"]),
        zero_shot=zero_shot,
    )


def agent_name(agent: str) -> str:
    """An agent as the report names it: HDRePReL, DQN."""
    return AGENT_NAMES.get(agent, agent)
