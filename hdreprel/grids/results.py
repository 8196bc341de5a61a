"""A grid's runs read back for its report: each finished run's curve and zero-shot evaluations,
and, for every run that does not count, why.

Only finished runs whose config is the one the grid asks for, and whose metrics.csv is whole
and holds every evaluation up to the step summary.json gives, count; the others are listed
with the reason, never averaged in.

A report may read several results folders (``read_folders``): a run that two grids name with
the same config (the same task name, agent and seed) is one run, counted from the first folder
that holds it finished. A (task, agent) cell that two folders hold with different configs is
two different experiments under one name: the first folder's runs of it count, the other's
are set aside as a ``Conflict``, which the report lists.
"""

from __future__ import annotations

import json
import os
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from hdreprel.config import TrainConfig
from hdreprel.errors import CheckpointError
from hdreprel.files import read_text
from hdreprel.grids.grid import REPORT_SECTIONS, ZeroShot, default_pairs

SUCCESS = 0.95
"""The greedy success an evaluation must reach for 'steps to >= 95%'."""
AGENT_NAMES = {"hdreprel": "HDRePReL", "dqn": "DQN", "sb3-ppo": "SB3 PPO", "sb3-dqn": "SB3 DQN"}
"""The report's names of the agents of AGENTS; a variant's is its ``label``, else its name."""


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
    folder: Path
    """Its run folder."""
    lengths: np.ndarray = field(default_factory=lambda: np.zeros(0))
    """The greedy episodes' mean length at each evaluation."""
    updates: np.ndarray = field(default_factory=lambda: np.zeros(0))
    """The learners' updates done by each evaluation (NaN where metrics.csv has none)."""
    unexplained: int | None = None
    """Changes of facts its domain file did not explain (dynamics.json; None: the run kept
    no such record, from before the watch or with ``--no-watch-dynamics``)."""

    def first_success(self) -> int | None:
        """The step of the first evaluation at >= 95% greedy success, None if none is."""
        at = self.first_success_index()
        return None if at is None else int(self.steps[at])

    def first_success_index(self) -> int | None:
        """The index (row of metrics.csv) of the first evaluation at >= 95% greedy success,
        None if none is."""
        hits = np.flatnonzero(self.success >= SUCCESS)
        return int(hits[0]) if hits.size else None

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

    folders: tuple[Folder, ...] = ()
    """The results folders of a report of several, each as read alone; empty for one."""
    conflicts: list[Conflict] = field(default_factory=list)

    def of(self, task: str, agent: str) -> list[Run]:
        return self.runs.get((task, agent), [])

    @property
    def agents(self) -> list[str]:
        seen = dict.fromkeys(r["agent"] for r in self.grid["runs"].values())
        return list(seen)

    def cells(self) -> Iterator[tuple[str, str, list[Run]]]:
        """(task, agent, runs) of every cell a grid read names that has counted runs, in
        the grid's order of tasks and agents."""
        for task in self.grid["tasks"]:
            for agent in self.agents:
                runs = self.of(task["name"], agent)
                if runs and self.named(task["name"], agent):
                    yield task["name"], agent, runs

    def named(self, task: str, agent: str) -> bool:
        """Whether a grid read names runs of ``agent`` on ``task``."""
        return any(r["task"] == task and r["agent"] == agent for r in self.grid["runs"].values())

    def label(self, agent: str) -> str:
        """An agent as the report names it: its variant's label, HDRePReL, DQN, or its name."""
        spec = self.grid.get("agents", {}).get(agent, {})
        return str(spec.get("label") or AGENT_NAMES.get(agent, agent))

    @property
    def variants(self) -> dict[str, dict[str, Any]]:
        """The agent variants of the grids read, by name: ``{"agent": ..., "train": ...}``."""
        return {
            name: spec
            for name, spec in self.grid.get("agents", {}).items()
            if spec["agent"] != name
        }

    @property
    def given_pairs(self) -> list[tuple[str, str]]:
        """The (agent, baseline) pairs the grids name, ``[report] pairs`` (a grid.json from
        before them: ``default_pairs``)."""
        pairs = self.grid.get("pairs")
        return list(default_pairs(self.agents)) if pairs is None else [(a, b) for a, b in pairs]

    @property
    def pairs(self) -> list[tuple[str, str]]:
        """The pairs to compare: those given whose agents both have runs named here."""
        return [(a, b) for a, b in self.given_pairs if a in self.agents and b in self.agents]

    def only(self, tasks: Sequence[str]) -> Results:
        """These results on ``tasks`` alone, as if the grids named no other task (each folder
        of a report of several too). A ValueError names a task no grid read has."""
        known = [t["name"] for t in self.grid["tasks"]]
        for name in tasks:
            if name not in known:
                raise ValueError(f"--tasks: no task {name!r} (the tasks: {', '.join(known)})")
        return self._on(set(tasks))

    def _on(self, keep: set[str]) -> Results:
        specs = self.grid["runs"]
        grid = {
            **self.grid,
            "tasks": [t for t in self.grid["tasks"] if t["name"] in keep],
            "runs": {name: spec for name, spec in specs.items() if spec["task"] in keep},
        }
        return Results(
            grid,
            {cell: runs for cell, runs in self.runs.items() if cell[0] in keep},
            [(name, why) for name, why in self.excluded if specs[name]["task"] in keep],
            [(name, why) for name, why in self.damaged if specs[name]["task"] in keep],
            tuple(Folder(f.root, f.results._on(keep)) for f in self.folders),
            [c for c in self.conflicts if c.task in keep],
        )


@dataclass(frozen=True)
class Folder:
    """One results folder of a report of several: where it is and what it holds."""

    root: Path
    results: Results

    @property
    def counted(self) -> int:
        return sum(len(v) for v in self.results.runs.values())


@dataclass(frozen=True)
class Conflict:
    """A (task, agent) cell that two results folders hold with different configs: the runs of
    ``kept``, the first folder, count; those of ``other`` do not."""

    task: str
    agent: str
    kept: Path
    other: Path
    differences: dict[str, tuple[Any, Any]]
    """The config fields that differ: (``other``'s value, ``kept``'s)."""

    def __str__(self) -> str:
        text = ", ".join(
            f"{k} {theirs!r} (in {self.kept}: {ours!r})"
            for k, (theirs, ours) in self.differences.items()
        )
        return (
            f"{self.task}/{self.agent}: {self.other} holds it with another config than "
            f"{self.kept}: {text}"
        )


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


def read_folders(roots: Sequence[Path]) -> Results:
    """The runs of the grids under ``roots`` as one: one folder as ``read_results`` reads it;
    several merged, the tasks, agents and pairs of all, a run that two of them hold with one
    config counted once, a cell that two hold with different configs taken from the first
    (the other's a ``Conflict``). A ValueError names a folder given twice or holding no grid."""
    if not roots:
        raise ValueError("no results folder to report")
    seen: dict[Path, Path] = {}
    for root in roots:
        if root.resolve() in seen:
            raise ValueError(f"{root} is given twice (as {seen[root.resolve()]})")
        seen[root.resolve()] = root
    if len(roots) == 1:
        return read_results(roots[0])
    folders = tuple(Folder(root, read_results(root)) for root in roots)
    tasks: dict[str, dict[str, Any]] = {}
    agents: dict[str, dict[str, Any]] = {}
    pairs: dict[tuple[str, str], None] = {}
    runs: dict[str, dict[str, Any]] = {}
    cells: dict[tuple[str, str], tuple[Path, TrainConfig]] = {}
    conflicts: dict[tuple[str, str, Path], Conflict] = {}
    for folder in folders:
        grid = folder.results.grid
        for task in grid["tasks"]:
            tasks.setdefault(task["name"], task)
        for name, spec in grid.get("agents", {}).items():
            agents.setdefault(name, spec)
        pairs.update(dict.fromkeys(folder.results.given_pairs))
        for name, spec in grid["runs"].items():
            cell = (spec["task"], spec["agent"])
            config = TrainConfig.from_json(spec["config"]).replace(seed=0)
            kept, first = cells.setdefault(cell, (folder.root, config))
            differ = config.differences(first)
            if differ:
                conflicts.setdefault(
                    (*cell, folder.root), Conflict(*cell, kept, folder.root, differ)
                )
                continue
            runs.setdefault(name, spec)
    merged = Results(
        {
            "name": "+".join(f.results.grid["name"] for f in folders),
            "file": ", ".join(f.results.grid["file"] for f in folders),
            "tasks": list(tasks.values()),
            "agents": agents,
            "pairs": [list(p) for p in pairs],
            **{
                section: True
                for section in REPORT_SECTIONS
                if any(f.results.grid.get(section) for f in folders)
            },
            "runs": runs,
        },
        folders=folders,
        conflicts=list(conflicts.values()),
    )
    counted: dict[str, Run] = {}
    for folder in folders:
        for (task, agent), of_cell in folder.results.runs.items():
            if (task, agent, folder.root) not in conflicts:
                for run in of_cell:
                    counted.setdefault(run.name, run)
    for name, spec in runs.items():  # in the grids' order
        if name in counted:
            merged.runs.setdefault((spec["task"], spec["agent"]), []).append(counted[name])
    for folder in folders:
        for name, why in folder.results.excluded:
            if name in runs and name not in counted and name not in dict(merged.excluded):
                merged.excluded.append((name, why))
        merged.damaged += folder.results.damaged
    return merged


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
    unexplained = None
    path = folder / "dynamics.json"
    if path.exists():
        try:
            unexplained = int(json.loads(read_text(path, "a dynamics.json"))["unexplained"])
        except (OSError, ValueError, KeyError, TypeError) as e:
            why = getattr(e, "strerror", None) or f"{type(e).__name__}: {e}"
            raise _NotCounted(f"dynamics.json is unreadable: {why}", damaged=True) from e
    return Run(
        name=name,
        task=spec["task"],
        agent=spec["agent"],
        seed=int(spec["seed"]),
        steps=np.array([int(r["step"]) for r in rows]),
        success=np.array([float(r["eval_success"]) for r in rows]),
        returns=np.array([float(r["eval_return"]) for r in rows]),
        lengths=np.array([float(r.get("eval_length") or "nan") for r in rows]),
        updates=np.array([float(r.get("updates") or "nan") for r in rows]),
        budget=int(spec["config"]["steps"]),
        zero_shot=zero_shot,
        folder=folder,
        unexplained=unexplained,
    )


def agent_name(agent: str) -> str:
    """An agent of AGENTS as the report names it: HDRePReL, DQN (a variant's name:
    ``Results.label``)."""
    return AGENT_NAMES.get(agent, agent)
