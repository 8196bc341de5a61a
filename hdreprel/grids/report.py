"""The report of an experiment grid, generated from its run folders: figures and results.md.

``hdreprel report DIR --out DOCS`` reads ``DIR/grid.json`` (written by ``hdreprel experiment``)
and each run's ``config.json``, ``metrics.csv``, ``summary.json`` and ``zero_shot.json``, and
writes ``DOCS/results.md`` and one ``DOCS/figures/<figure>.png`` per figure the grid names
(taxi like the paper's Fig. 5, craftworld like its Fig. 6).

Intervals are rliable's (Agarwal et al., NeurIPS 2021): percentile stratified-bootstrap 95%
confidence intervals over seeds, and the probability of improvement of HDRePReL over the
baseline (a Mann-Whitney statistic over the seeds' scores). Only finished runs whose config is
the one the grid asks for, and whose metrics.csv is whole and holds every evaluation up to the
step summary.json gives, count; the others are listed with the reason, never averaged in.
"""

from __future__ import annotations

import json
import os
import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from hdreprel.config import TrainConfig
from hdreprel.errors import CheckpointError
from hdreprel.grids.grid import EPISODE_STEPS, ZeroShot

SUCCESS = 0.95
"""The greedy success an evaluation must reach for 'steps to >= 95%'."""
BOOTSTRAP_REPS = 2000
AGENT_NAMES = {"hdreprel": "HDRePReL", "dqn": "DQN"}
AGENT_COLOURS = {"hdreprel": "tab:blue", "dqn": "tab:orange"}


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
        grid = json.loads(grid_file.read_bytes().decode())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as e:
        raise ValueError(f"{grid_file} is unreadable: {getattr(e, 'strerror', None) or e}") from e
    results = Results(grid)
    sized = {t["name"]: _zero_shot_of(t).parameter for t in grid["tasks"] if t.get("zero_shot")}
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


def _zero_shot_of(task: dict[str, Any]) -> ZeroShot:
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
    if saved != wanted:
        a, b = saved.to_json(), wanted.to_json()
        differ = ", ".join(f"{k} {a[k]!r} (the grid: {b[k]!r})" for k in a if a[k] != b[k])
        raise _NotCounted(f"another config: {differ}")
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
            for r in json.loads(path.read_bytes().decode())["results"]:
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


# --- statistics (rliable) --------------------------------------------------------------------


def interval(values: Sequence[float]) -> tuple[float, float, float]:
    """The mean of ``values`` (one per seed) and its 95% stratified-bootstrap CI."""
    from rliable import library, metrics

    scores = np.asarray(values, dtype=float).reshape(-1, 1)
    if len(scores) == 1 or np.all(scores == scores[0]):
        v = float(scores.mean())
        return v, v, v
    point, ci = _bootstrap(
        library,
        {"x": scores},
        lambda s: np.array([metrics.aggregate_mean(s)]),
        reps=BOOTSTRAP_REPS,
    )
    return float(point["x"][0]), float(ci["x"][0][0]), float(ci["x"][1][0])


def _bootstrap(library: Any, scores: dict[str, Any], func: Any, **kwargs: Any) -> Any:
    """rliable's interval estimates, the same for the same scores: its stratified bootstrap
    draws from numpy's global generator whatever ``random_state`` says (rliable 1.2), so the
    global one is seeded here and put back after."""
    state = np.random.get_state()
    np.random.seed(0)
    try:
        with warnings.catch_warnings():  # rliable hands arch a RandomState the deprecated way
            warnings.simplefilter("ignore", FutureWarning)
            return library.get_interval_estimates(scores, func, **kwargs)
    finally:
        np.random.set_state(state)


def improvement(ours: Sequence[float], theirs: Sequence[float]) -> tuple[float, float, float]:
    """P(a run of ours scores higher than one of theirs), with its 95% bootstrap CI."""
    from rliable import library, metrics

    x = np.asarray(ours, dtype=float).reshape(-1, 1)
    y = np.asarray(theirs, dtype=float).reshape(-1, 1)
    if len(x) < 2 or len(y) < 2:
        p = float(metrics.probability_of_improvement(x, y))
        return p, p, p
    point, ci = _bootstrap(
        library,
        {"pair": (x, y)},
        metrics.probability_of_improvement,
        reps=BOOTSTRAP_REPS,
    )
    low, high = np.ravel(ci["pair"])
    return float(np.ravel(point["pair"])[0]), float(low), float(high)


def curve(runs: list[Run], metric: Callable[[Run], np.ndarray]) -> tuple[np.ndarray, ...]:
    """Steps, mean and CI bounds of ``metric`` over ``runs`` at the evaluations all share:
    one bootstrap of the whole curve (rliable's way for sample-efficiency curves)."""
    from rliable import library, metrics

    steps = runs[0].steps
    for r in runs[1:]:
        steps = np.intersect1d(steps, r.steps)
    # runs x 1 task x evaluations
    scores = np.array([[metric(r)[np.searchsorted(r.steps, steps)]] for r in runs], dtype=float)
    if len(runs) == 1:
        mean = scores[0, 0]
        return steps, mean, mean, mean

    def means(s: np.ndarray) -> np.ndarray:
        return np.array([metrics.aggregate_mean(s[..., i]) for i in range(s.shape[-1])])

    point, ci = _bootstrap(library, {"x": scores}, means, reps=BOOTSTRAP_REPS)
    return steps, point["x"], ci["x"][0], ci["x"][1]


# --- results.md --------------------------------------------------------------------------------


def _k(step: float) -> str:
    """Steps in thousands, to the nearest half thousand: 29K, 23.5K."""
    return f"{round(step / 500) / 2:g}K"


def _ci(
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


def _table(results: Results) -> list[str]:
    lines = [
        "| task | agent | seeds | first evaluation ≥ 95%, per seed | its mean [95% CI] "
        "| final success | area under the success curve |",
        "|---|---|---|---|---|---|---|",
    ]
    for task in results.grid["tasks"]:
        for agent in results.agents:
            runs = sorted(results.of(task["name"], agent), key=lambda r: r.seed)
            if not runs:
                lines.append(f"| {task['name']} | {_agent(agent)} | 0 | - | - | - | - |")
                continue
            row = TaskRow(task["name"], agent, runs)
            per_seed = ", ".join("never" if f is None else _k(f) for f in row.firsts)
            mean, censored = row.first_mean()
            first = ("≥ " if censored else "") + _ci(mean, fmt=_k)
            lines.append(
                f"| {task['name']} | {_agent(agent)} | {len(runs)} | {per_seed} "
                f"| {first} | {_ci(row.final())} | {_ci(row.auc())} |"
            )
    return lines


def _agent(agent: str) -> str:
    return AGENT_NAMES.get(agent, agent)


def _verdict(p: tuple[float, float, float], seeds: int) -> str:
    """What P(HDRePReL > DQN) and its CI say, over at least two seeds of the fewer agent."""
    if seeds < 2:
        return "too few seeds to tell"
    if p[1] > 0.5:
        return "HDRePReL ahead"
    if p[2] < 0.5:
        return "the baseline ahead"
    return "no clear difference"


def _comparison(results: Results) -> tuple[list[str], dict[str, tuple[float, float, float]]]:
    lines = [
        "| task | P(HDRePReL > DQN) on the area under the curve [95% CI] | seeds | reading |",
        "|---|---|---|---|",
    ]
    found: dict[str, tuple[float, float, float]] = {}
    for task in results.grid["tasks"]:
        ours, theirs = results.of(task["name"], "hdreprel"), results.of(task["name"], "dqn")
        if not ours or not theirs:
            continue
        p = improvement([r.auc() for r in ours], [r.auc() for r in theirs])
        found[task["name"]] = p
        lines.append(
            f"| {task['name']} | {_ci(p)} | {len(ours)} vs {len(theirs)} "
            f"| {_verdict(p, min(len(ours), len(theirs)))} |"
        )
    return lines, found


def _zero_shot(results: Results) -> list[str]:
    lines: list[str] = []
    for task in results.grid["tasks"]:
        if not task.get("zero_shot"):
            continue
        zero_shot = _zero_shot_of(task)
        counts, objects = zero_shot.sizes, zero_shot.parameter
        lines += [
            f"Zero-shot greedy success of the {task['name']} runs' final networks on more "
            f"{objects} ({zero_shot.episodes} episodes each; mean over seeds [95% CI]):",
            "",
            "| agent | seeds | " + " | ".join(f"{n} {objects}" for n in counts) + " |",
            "|---|---|" + "---|" * len(counts),
        ]
        for agent in results.agents:
            runs = results.of(task["name"], agent)
            cells = []
            for n in counts:
                values = [r.zero_shot.get(n) for r in runs if n in r.zero_shot]
                if not values:
                    cells.append("-")
                elif any(v is None for v in values):
                    cells.append("cannot take them (its input has fewer slots)")
                else:
                    cells.append(_ci(interval([float(v) for v in values if v is not None])))
            lines.append(f"| {_agent(agent)} | {len(runs)} | " + " | ".join(cells) + " |")
        lines.append("")
    return lines


def _answers(results: Results, found: dict[str, tuple[float, float, float]]) -> list[str]:
    """Q1 and Q2 in words, each sentence built from the numbers above."""
    lines = ["**Q1, sample efficiency** (the area under the greedy-success curve, HDRePReL against "
             "the DQN baseline):", ""]  # fmt: skip
    scratch = [t for t in results.grid["tasks"] if not t.get("source")]
    for task in scratch:
        name = task["name"]
        if name not in found:
            lines.append(f"- {name}: not both agents have finished runs yet.")
            continue
        ours = TaskRow(name, "hdreprel", results.of(name, "hdreprel"))
        theirs = TaskRow(name, "dqn", results.of(name, "dqn"))
        lines.append(
            f"- {name}: {_verdict(found[name], min(len(ours.runs), len(theirs.runs)))} "
            f"(P = {_ci(found[name])}); area "
            f"{_ci(ours.auc())} against {_ci(theirs.auc())}, final success {_ci(ours.final())} "
            f"against {_ci(theirs.final())}; ≥ 95% first at {_first(ours)} against "
            f"{_first(theirs)}."
        )
    transfers = [t for t in results.grid["tasks"] if t.get("source")]
    if transfers:
        lines += ["", "**Q2, generalization** (+T: each seed's run starts from the same seed's "
                  "run on the task before; step 0 is its zero-shot evaluation on the new task):",
                  ""]  # fmt: skip
    for task in transfers:
        name = task["name"]
        same = [
            t["name"] for t in scratch if (t["domain"], t["task"]) == (task["domain"], task["task"])
        ]
        parts = []
        for agent in results.agents:
            runs = results.of(name, agent)
            if not runs:
                continue
            row = TaskRow(name, agent, runs)
            start = interval([float(r.success[0]) for r in runs])
            text = (
                f"{_agent(agent)} +T starts at {_ci(start)}, area "
                f"{_ci(row.auc())}, ≥ 95% first at {_first(row)}"
            )
            for other in same:
                if results.of(other, agent):
                    base = TaskRow(other, agent, results.of(other, agent))
                    text += (
                        f" (from scratch on {other}: area {_ci(base.auc())}, ≥ 95% at "
                        f"{_first(base)})"
                    )
            parts.append(text)
        lines.append(f"- {name}: " + ("; ".join(parts) if parts else "no finished runs yet") + ".")
    zero = [t for t in scratch if t.get("zero_shot")]
    for task in zero:
        for agent in results.agents:
            runs = results.of(task["name"], agent)
            zero_shot = _zero_shot_of(task)
            for n in zero_shot.sizes:
                values = [r.zero_shot.get(n) for r in runs if n in r.zero_shot]
                if values and all(v is not None for v in values):
                    success = _ci(interval([float(v) for v in values if v is not None]))
                    lines.append(
                        f"- {_agent(agent)} trained on {task['name']}, zero-shot on "
                        f"{n} {zero_shot.parameter}: {success}."
                    )
    return lines


def _first(row: TaskRow, short: bool = False) -> str:
    """Mean steps to the first evaluation >= 95%, and how many seeds never got there
    (``short``: "(1 never)", for the README's table)."""
    mean, censored = row.first_mean()
    never = sum(f is None for f in row.firsts)
    text = ("≥ " if censored else "") + _k(mean[0])
    seeds = "" if short else f" of {len(row.runs)} seeds"
    return text + (f" ({never}{seeds} never)" if never else "")


def results_markdown(results: Results) -> str:
    grid = results.grid
    budgets = ", ".join(f"{t['name']} {_k(t['steps'])}" for t in grid["tasks"])
    counted = sum(len(v) for v in results.runs.values())
    lines = [
        f"# Results of the grid `{grid['name']}`",
        "",
        f"Generated by `hdreprel report` from the run folders of `{grid['file']}`; do not edit. "
        f"{counted} of {len(grid['runs'])} runs are finished and counted. Greedy success on 20 "
        f"fixed evaluation seeds per evaluation; means over seeds with 95% stratified-bootstrap "
        f"confidence intervals (rliable, {BOOTSTRAP_REPS} resamples). Budgets: {budgets}.",
        "",
        "A seed that never reaches 95% is counted at its budget, so a mean marked ≥ is a lower "
        "bound. The area under the curve is the mean greedy success over the run (1.00: "
        "succeeding from the first evaluation).",
        "",
        *_table(results),
        "",
    ]
    comparison, found = _comparison(results)
    if found:
        lines += [
            "Probability of improvement (rliable): the chance that a HDRePReL run has a larger "
            "area under its success curve than a baseline run of the same task; 0.5 is a tie.",
            "",
            *comparison,
            "",
        ]
    lines += _zero_shot(results)
    if set(AGENT_NAMES) <= set(results.agents):
        lines += _answers(results, found)
    else:
        lines.append(
            f"The grid runs {' and '.join(map(_agent, results.agents))} only: Q1 and Q2, which "
            "compare HDRePReL with the DQN baseline, are for grids that run both."
        )
    if results.excluded:
        lines += ["", "Runs not counted:", ""]
        waiting: dict[str, list[str]] = {}
        for name, why in results.excluded:
            if why == "not run yet":
                task, run = name.split("/", 1)
                waiting.setdefault(task, []).append(run)
            else:
                lines.append(f"- `{name}`: {why}")
        lines += [f"- not run yet: {t} {', '.join(runs)}" for t, runs in waiting.items()]
    return "\n".join(lines) + "\n"


# --- figures -------------------------------------------------------------------------------------


def plot_figure(results: Results, figure: str, path: Path) -> None:
    """One figure of the grid: a column per panel, greedy success above and return below;
    a line per (task, agent) with its 95% band, +T runs dashed."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import matplotlib.ticker

    from hdreprel.runs.log import steps_label

    tasks = [t for t in results.grid["tasks"] if t["figure"] == figure]
    panels = list(dict.fromkeys(t["panel"] for t in tasks))
    fig, axes = plt.subplots(2, len(panels), figsize=(4.2 * len(panels), 6.4), squeeze=False)
    for column, panel in enumerate(panels):
        top, bottom = axes[0][column], axes[1][column]
        top.set_title(panel)
        for task in (t for t in tasks if t["panel"] == panel):
            for agent in results.agents:
                runs = results.of(task["name"], agent)
                if not runs:
                    continue
                style = "--" if task.get("source") else "-"
                label = _agent(agent) + (" +T" if task.get("source") else "")
                label += f" ({len(runs)} seeds)"
                for ax, metric in ((top, lambda r: r.success), (bottom, lambda r: r.returns)):
                    steps, mean, low, high = curve(runs, metric)
                    colour = AGENT_COLOURS.get(agent)
                    ax.plot(steps, mean, style, color=colour, label=label)
                    ax.fill_between(steps, low, high, color=colour, alpha=0.2, linewidth=0)
        top.set(ylim=(-0.03, 1.03), ylabel="greedy success" if column == 0 else None)
        bottom.set(xlabel="environment steps", ylabel="greedy return" if column == 0 else None)
        for ax in (top, bottom):
            ax.grid(alpha=0.3)
            ax.xaxis.set_major_formatter(matplotlib.ticker.FuncFormatter(steps_label))
            if not ax.lines:
                ax.text(0.5, 0.5, "no finished runs yet", ha="center", transform=ax.transAxes)
        if top.lines:
            top.legend(fontsize=8, loc="lower right")
    fig.suptitle(f"{figure}: mean over seeds, 95% bootstrap confidence band (rliable)")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp.png")
    fig.savefig(tmp, dpi=100)
    plt.close(fig)
    os.replace(tmp, path)


def copy_episodes(root: Path, results: Results, out: Path) -> list[str]:
    """Copy each task's recorded greedy episodes (trace and GIF of its first seed's counted
    run, per agent) to ``out/episodes/`` and return the markdown that shows them."""
    lines: list[str] = []
    counted = {r.name for runs in results.runs.values() for r in runs}
    for name, spec in results.grid["runs"].items():
        folder = root / name
        if name not in counted or not (folder / "episode.gif").exists():
            continue
        stem = f"{spec['task']}-{spec['agent']}-s{spec['seed']}"
        (out / "episodes").mkdir(parents=True, exist_ok=True)
        for suffix in ("gif", "txt"):
            if (folder / f"episode.{suffix}").exists():
                (out / "episodes" / f"{stem}.{suffix}").write_bytes(
                    (folder / f"episode.{suffix}").read_bytes()
                )
        lines += [
            f"- {spec['task']}, {_agent(spec['agent'])}, seed {spec['seed']} "
            f"([trace](episodes/{stem}.txt)):",
            "",
            f"  ![{stem}](episodes/{stem}.gif)",
            "",
        ]
    if lines:
        lines = ["", "Greedy episodes of the final networks (`hdreprel explain`) on the first "
                 f"evaluation seed, cut off after {EPISODE_STEPS} steps:", "", *lines]  # fmt: skip
    return lines


def summary_markdown(results: Results, details: str) -> list[str]:
    """The README's table of a grid: per task, each agent's seeds, mean steps to the first
    evaluation >= 95% and final success, and P(HDRePReL > DQN); ``details`` is the path of
    the full results.md."""
    agents = results.agents
    names = [_agent(a) for a in agents]
    lines = [
        "| task | seeds | "
        + " | ".join(f"{n}: first ≥ 95% | {n}: final success" for n in names)
        + " | P(HDRePReL > DQN) |",
        "|---|---|" + "---|---|" * len(agents) + "---|",
    ]
    _, found = _comparison(results)
    for task in results.grid["tasks"]:
        seeds, cells = [], []
        for agent in agents:
            runs = results.of(task["name"], agent)
            seeds.append(str(len(runs)))
            if not runs:
                cells += ["-", "-"]
                continue
            row = TaskRow(task["name"], agent, runs)
            cells += [_first(row, short=True), _ci(row.final())]
        p = found.get(task["name"])
        lines.append(
            f"| {task['name']} | {' + '.join(seeds)} | "
            + " | ".join(cells)
            + f" | {_ci(p) if p else '-'} |"
        )
    counted = sum(len(v) for v in results.runs.values())
    return [
        *lines,
        "",
        f"{counted} of {len(results.grid['runs'])} runs of `{results.grid['file']}` counted; "
        f"means over seeds [95% CI]; seeds given as {' + '.join(names)}. Per-seed steps, "
        f"areas under the curve and the answers to Q1 and Q2: "
        f"[{details}]({details}).",
    ]


def readme_markers(grid: str) -> tuple[str, str]:
    """The lines between which ``hdreprel report --readme`` writes a grid's table."""
    return (
        f"<!-- results of the grid {grid}: written by hdreprel report, do not edit -->",
        f"<!-- end of the results of the grid {grid} -->",
    )


def readme_lines(path: Path, grid: str) -> tuple[list[str], int, int]:
    """The lines of the README ``path`` and the indices of ``readme_markers(grid)`` in it; a
    ValueError names the file where it is no readable UTF-8 text file or lacks a marker, or
    they come in the wrong order."""
    begin, end = readme_markers(grid)
    if path.is_dir():
        raise ValueError(f"--readme {path} is a folder, not a file")
    try:
        kept = path.read_bytes().decode().splitlines()
    except OSError as e:
        raise ValueError(f"--readme {path}: cannot read it: {e.strerror or e}") from e
    except UnicodeDecodeError as e:
        raise ValueError(
            f"--readme {path} is not UTF-8 text (byte {e.object[e.start]:#04x} at offset {e.start})"
        ) from e
    for marker in (begin, end):
        if marker not in kept:
            raise ValueError(f"{path}: no line {marker!r} to write the table of {grid} at")
    first, last = kept.index(begin), kept.index(end)
    if last < first:
        raise ValueError(f"{path}: {end!r} comes before {begin!r}")
    return kept, first, last


def update_readme(path: Path, grid: str, lines: Sequence[str]) -> None:
    """Replace what stands between ``readme_markers(grid)`` in ``path`` with ``lines``; a file
    that ``readme_lines`` refuses is a ValueError naming it."""
    kept, first, last = readme_lines(path, grid)
    new = [*kept[: first + 1], *lines, *kept[last:]]
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text("\n".join(new) + "\n", encoding="utf-8")
    tmp.replace(path)


def write_report(
    root: Path, out: Path, readme: Path | None = None, results: Results | None = None
) -> list[Path]:
    """Write results.md and the figures of the grid under ``root`` (``results``: as
    ``read_results`` read it) into ``out``, and, given ``readme``, the grid's summary table
    into it (see update_readme). Both are checked before anything is written: a ValueError
    names ``out`` where it is a file or cannot be made or written, ``readme`` where
    ``readme_lines`` refuses it."""
    if out.exists() and not out.is_dir():
        raise ValueError(f"--out {out} is a file, not a folder")
    results = read_results(root) if results is None else results
    if readme is not None:
        readme_lines(readme, results.grid["name"])
    try:
        out.mkdir(parents=True, exist_ok=True)
        written = []
        for figure in dict.fromkeys(t["figure"] for t in results.grid["tasks"]):
            path = out / "figures" / f"{figure}.png"
            plot_figure(results, figure, path)
            written.append(path)
        target = out / "results.md"
        episodes = copy_episodes(root, results, out)
        text = results_markdown(results) + "".join(f"{line}\n" for line in episodes)
        target.write_text(text, encoding="utf-8")
        written.append(target)
        if readme is not None:
            details = os.path.relpath(target.resolve(), readme.resolve().parent)
            update_readme(readme, results.grid["name"], summary_markdown(results, details))
            written.append(readme)
    except OSError as e:
        where = e.filename or out
        raise ValueError(f"cannot write {where}: {e.strerror or e}") from e
    return written
