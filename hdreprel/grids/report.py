"""The report of an experiment grid, generated from its run folders: figures and results.md.

``hdreprel report DIR --out DOCS`` reads ``DIR/grid.json`` (written by ``hdreprel experiment``)
and each run's ``config.json``, ``metrics.csv``, ``summary.json`` and ``zero_shot.json``
(``hdreprel.grids.results``), and writes ``DOCS/results.md`` and one
``DOCS/figures/<figure>.png`` per figure the grid names (``hdreprel.grids.figures``).

Intervals are rliable's (``hdreprel.grids.statistics``): percentile stratified-bootstrap 95%
confidence intervals over seeds, and the probability of improvement of HDRePReL over the
baseline. Only the runs that count are averaged; the others are listed with the reason.
"""

from __future__ import annotations

import os
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from hdreprel.files import FileWriteError, write_atomic
from hdreprel.grids.figures import plot_figure
from hdreprel.grids.grid import EPISODE_STEPS
from hdreprel.grids.readme import readme_lines, update_readme
from hdreprel.grids.results import AGENT_NAMES, Results, Run, read_results, zero_shot_of
from hdreprel.grids.results import agent_name as _agent
from hdreprel.grids.statistics import BOOTSTRAP_REPS, improvement, interval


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
        zero_shot = zero_shot_of(task)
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
            zero_shot = zero_shot_of(task)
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
                write_atomic(
                    out / "episodes" / f"{stem}.{suffix}",
                    (folder / f"episode.{suffix}").read_bytes(),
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
        write_atomic(target, text)
        written.append(target)
        if readme is not None:
            details = os.path.relpath(target.resolve(), readme.resolve().parent)
            update_readme(readme, results.grid["name"], summary_markdown(results, details))
            written.append(readme)
    except FileWriteError as e:  # it names the file
        raise ValueError(str(e)) from e
    except OSError as e:
        where = e.filename or out
        raise ValueError(f"cannot write {where}: {e.strerror or e}") from e
    return written
