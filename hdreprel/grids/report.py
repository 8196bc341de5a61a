"""The report of an experiment grid, generated from its run folders: figures and results.md.

``hdreprel report DIR --out DOCS`` reads ``DIR/grid.json`` (written by ``hdreprel experiment``)
and each run's ``config.json``, ``metrics.csv``, ``summary.json`` and ``zero_shot.json``
(``hdreprel.grids.results``), and writes ``DOCS/results.md`` and one
``DOCS/figures/<figure>.png`` per figure the grid names (``hdreprel.grids.figures``).

``hdreprel report DIR DIR2 ...`` reports several results folders as one
(``hdreprel.grids.results.read_folders``): their tasks and agents side by side, which folders
were read and how far each grid got, and every cell two of them hold with different configs.

Intervals are rliable's (``hdreprel.grids.statistics``): percentile stratified-bootstrap 95%
confidence intervals over seeds, and the probability of improvement of each pair of agents the
grid files name (``[report] pairs``; by default HDRePReL against each other agent). Where a
grid runs an agent variant, a table per task sets every agent side by side (the ablation). Only
the runs that count are averaged; the others are listed with the reason.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path

from hdreprel.files import FileWriteError, write_atomic
from hdreprel.grids.figures import plot_figure
from hdreprel.grids.grid import EPISODE_STEPS
from hdreprel.grids.lengths import lengths_section
from hdreprel.grids.readme import readme_lines, update_readme
from hdreprel.grids.results import Results, Run, read_folders, read_results, zero_shot_of
from hdreprel.grids.rows import (
    TaskRow,
    first_text,
    first_with_ci,
    seeds_text,
    thousands,
    with_ci,
)
from hdreprel.grids.sections import ablation_section, folders_section, variants_section
from hdreprel.grids.statistics import BOOTSTRAP_REPS, improvement, interval
from hdreprel.grids.updates import updates_section

Pair = tuple[str, str]
Found = dict[Pair, dict[str, tuple[float, float, float]]]
"""P(improvement) per (agent, baseline) pair and task."""


def _table(results: Results) -> list[str]:
    # runs that watched their environment's dynamics add a column: what their domain file
    # did not explain (older grids, whose runs kept no such record, read as before)
    watched = any(r.unexplained is not None for cell in results.runs.values() for r in cell)
    extra = " unexplained changes, per seed |" if watched else ""
    lines = [
        "| task | agent | seeds | first evaluation ≥ 95%, per seed | its mean [95% CI] "
        f"| final success | area under the success curve |{extra}",
        "|---|---|---|---|---|---|---|" + "---|" * watched,
    ]
    for task in results.grid["tasks"]:
        for agent in results.agents:
            if not results.named(task["name"], agent):
                continue
            runs = sorted(results.of(task["name"], agent), key=lambda r: r.seed)
            if not runs:
                lines.append(
                    f"| {task['name']} | {results.label(agent)} | 0 | - | - | - | - |"
                    + " - |" * watched
                )
                continue
            row = TaskRow(task["name"], agent, runs)
            per_seed = ", ".join("never" if f is None else thousands(f) for f in row.firsts)
            counts = ", ".join("-" if r.unexplained is None else str(r.unexplained) for r in runs)
            lines.append(
                f"| {task['name']} | {results.label(agent)} | {len(runs)} | {per_seed} "
                f"| {first_with_ci(row)} | {with_ci(row.final())} | {with_ci(row.auc())} |"
                + f" {counts} |"
                * watched
            )
    return lines


def _verdict(p: tuple[float, float, float], seeds: int, ours: str, theirs: str) -> str:
    """What P(ours > theirs) and its CI say, over at least two seeds of the fewer agent."""
    if seeds < 2:
        return "too few seeds to tell"
    if p[1] > 0.5:
        return f"{ours} ahead"
    if p[2] < 0.5:
        return f"{theirs} ahead"
    return "no clear difference"


def _comparison(results: Results) -> tuple[list[str], Found]:
    """A table per pair of P(agent > baseline) on the area under the curve, per task both
    have runs of."""
    lines: list[str] = []
    found: Found = {}
    for ours, theirs in results.pairs:
        a, b = results.label(ours), results.label(theirs)
        table = [
            f"| task | P({a} > {b}) on the area under the curve [95% CI] | seeds | reading |",
            "|---|---|---|---|",
        ]
        found[(ours, theirs)] = {}
        for task in results.grid["tasks"]:
            x, y = results.of(task["name"], ours), results.of(task["name"], theirs)
            if not x or not y:
                continue
            p = improvement([r.auc() for r in x], [r.auc() for r in y])
            found[(ours, theirs)][task["name"]] = p
            table.append(
                f"| {task['name']} | {with_ci(p)} | {len(x)} vs {len(y)} "
                f"| {_verdict(p, min(len(x), len(y)), a, b)} |"
            )
        if found[(ours, theirs)]:
            lines += [*table, ""]
    return lines, found


def _comparison_intro(results: Results, found: Found) -> list[str]:
    shown = [pair for pair, tasks in found.items() if tasks]
    if len(shown) == 1:
        return [
            f"Probability of improvement (rliable): the chance that a {results.label(shown[0][0])} "
            "run has a larger area under its success curve than a baseline run of the same "
            "task; 0.5 is a tie.",
            "",
        ]
    return [
        "Probability of improvement (rliable), for each pair of agents the grid files name "
        "(`[report] pairs`): the chance that a run of the first has a larger area under its "
        "success curve than a run of the second, its baseline, on the same task; 0.5 is a tie.",
        "",
    ]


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
            if not results.named(task["name"], agent):
                continue
            runs = _evaluated(results, task["name"], agent)
            cells = []
            for n in counts:
                values = [r.zero_shot.get(n) for r in runs if n in r.zero_shot]
                if not values:
                    cells.append("-")
                elif any(v is None for v in values):
                    cells.append("cannot take them (its input has fewer slots)")
                else:
                    cells.append(with_ci(interval([float(v) for v in values if v is not None])))
            lines.append(f"| {results.label(agent)} | {len(runs)} | " + " | ".join(cells) + " |")
        lines.append("")
    return lines


def _evaluated(results: Results, task: str, agent: str) -> list[Run]:
    """The counted runs of a cell that hold zero-shot evaluations (a run finished before its
    grid asked for them has none): the seeds a zero-shot mean is over."""
    return [r for r in results.of(task, agent) if r.zero_shot]


def _q1(results: Results, pair: Pair, found: dict[str, tuple[float, float, float]]) -> list[str]:
    """Q1 in words for one (agent, baseline) pair, each sentence built from the numbers."""
    ours, theirs = pair
    a, b = results.label(ours), results.label(theirs)
    lines = [
        f"**Q1, sample efficiency** (the area under the greedy-success curve, {a} against "
        f"the {b} baseline):",
        "",
    ]
    for task in results.grid["tasks"]:
        name = task["name"]
        if task.get("source") or not (results.named(name, ours) and results.named(name, theirs)):
            continue
        if name not in found:
            lines.append(f"- {name}: not both agents have finished runs yet.")
            continue
        x = TaskRow(name, ours, results.of(name, ours))
        y = TaskRow(name, theirs, results.of(name, theirs))
        verdict = _verdict(found[name], min(len(x.runs), len(y.runs)), a, b)
        lines.append(
            f"- {name}: {verdict} (P = {with_ci(found[name])}); area "
            f"{with_ci(x.auc())} against {with_ci(y.auc())}, final success {with_ci(x.final())} "
            f"against {with_ci(y.final())}; ≥ 95% first at {first_text(x)} against {first_text(y)}."
        )
    return lines


def _answers(results: Results, found: Found) -> list[str]:
    """Q1 per pair and Q2 in words, each sentence built from the numbers above."""
    lines: list[str] = []
    for pair in results.pairs:
        lines += ([""] if lines else []) + _q1(results, pair, found.get(pair, {}))
    scratch = [t for t in results.grid["tasks"] if not t.get("source")]
    transfers = [t for t in results.grid["tasks"] if t.get("source")]
    zero = [t for t in scratch if t.get("zero_shot")]
    if transfers:
        lines += ["", "**Q2, generalization** (+T: each seed's run starts from the same seed's "
                  "run on the task before; step 0 is its zero-shot evaluation on the new task):",
                  ""]  # fmt: skip
    elif zero:
        lines += ["", "**Q2, generalization** (zero-shot: a task's final networks on more "
                  "objects, untrained):", ""]  # fmt: skip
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
                f"{results.label(agent)} +T starts at {with_ci(start)}, area "
                f"{with_ci(row.auc())}, ≥ 95% first at {first_text(row)}"
            )
            for other in same:
                if results.of(other, agent):
                    base = TaskRow(other, agent, results.of(other, agent))
                    text += (
                        f" (from scratch on {other}: area {with_ci(base.auc())}, ≥ 95% at "
                        f"{first_text(base)})"
                    )
            parts.append(text)
        lines.append(f"- {name}: " + ("; ".join(parts) if parts else "no finished runs yet") + ".")
    for task in zero:
        for agent in results.agents:
            runs = _evaluated(results, task["name"], agent)
            zero_shot = zero_shot_of(task)
            for n in zero_shot.sizes:
                values = [r.zero_shot.get(n) for r in runs if n in r.zero_shot]
                if values and all(v is not None for v in values):
                    success = with_ci(interval([float(v) for v in values if v is not None]))
                    lines.append(
                        f"- {results.label(agent)} trained on {task['name']}, zero-shot on "
                        f"{n} {zero_shot.parameter}: {success} ({seeds_text(len(values))})."
                    )
    return lines


def _files(results: Results) -> str:
    """The grid files of the report: `a`, `b` and `c`."""
    files = [f"`{f.results.grid['file']}`" for f in results.folders] or [
        f"`{results.grid['file']}`"
    ]
    return files[0] if len(files) == 1 else ", ".join(files[:-1]) + f" and {files[-1]}"


def _not_counted(excluded: Sequence[tuple[str, str]]) -> list[str]:
    lines: list[str] = []
    waiting: dict[str, list[str]] = {}
    for name, why in excluded:
        if why == "not run yet":
            task, run = name.split("/", 1)
            waiting.setdefault(task, []).append(run)
        else:
            lines.append(f"- `{name}`: {why}")
    return lines + [f"- not run yet: {t} {', '.join(runs)}" for t, runs in waiting.items()]


def results_markdown(results: Results) -> str:
    grid = results.grid
    budgets = ", ".join(f"{t['name']} {thousands(t['steps'])}" for t in grid["tasks"])
    counted = sum(len(v) for v in results.runs.values())
    if results.folders:
        names = [f"`{f.results.grid['name']}`" for f in results.folders]
        title = f"# Results of the grids {', '.join(names[:-1])} and {names[-1]}"
        source = f"the results folders of {_files(results)} (below)"
    else:
        title, source = (
            f"# Results of the grid `{grid['name']}`",
            f"the run folders of {_files(results)}",
        )
    lines = [
        title,
        "",
        f"Generated by `hdreprel report` from {source}; do not edit. "
        f"{counted} of {len(grid['runs'])} runs are finished and counted. Greedy success on 20 "
        f"fixed evaluation seeds per evaluation; means over seeds with 95% stratified-bootstrap "
        f"confidence intervals (rliable, {BOOTSTRAP_REPS} resamples). Budgets: {budgets}.",
        "",
        *(folders_section(results) if results.folders else []),
        *variants_section(results),
        "A seed that never reaches 95% is counted at its budget, so a mean marked ≥ is a lower "
        "bound. The area under the curve is the mean greedy success over the run (1.00: "
        "succeeding from the first evaluation).",
        "",
        *_table(results),
        "",
        *lengths_section(results),
        *updates_section(results),
    ]
    comparison, found = _comparison(results)
    if comparison:
        lines += [*_comparison_intro(results, found), *comparison]
    lines += ablation_section(results)
    lines += _zero_shot(results)
    if results.pairs:
        lines += _answers(results, found)
    else:
        lines.append(
            f"The grid runs {' and '.join(map(results.label, results.agents))} only: Q1 and Q2, "
            "which compare two agents (the grid file's `[report] pairs`; by default HDRePReL "
            "with each other agent), are for grids that run both."
        )
    if results.folders:  # each folder's, but for the runs counted from another
        left = {name for name, _ in results.excluded}
        conflicting = {(c.task, c.agent, c.other) for c in results.conflicts}
        for folder in results.folders:
            specs = folder.results.grid["runs"]
            mine = [
                (name, why)
                for name, why in folder.results.excluded
                if name in left
                and (specs[name]["task"], specs[name]["agent"], folder.root) not in conflicting
            ]
            if mine:
                lines += ["", f"Runs of `{folder.root}` not counted:", "", *_not_counted(mine)]
    elif results.excluded:
        lines += ["", "Runs not counted:", "", *_not_counted(results.excluded)]
    return "\n".join(lines) + "\n"


def copy_episodes(results: Results, out: Path) -> list[str]:
    """Copy each task's recorded greedy episodes (trace and GIF of its first seed's counted
    run, per agent) to ``out/episodes/`` and return the markdown that shows them. The
    episodes of an earlier report that this one does not show (a task left out by
    ``--tasks``, a run no longer counted) are removed: the folder is the report's own."""
    lines: list[str] = []
    written: set[Path] = set()
    counted = {r.name: r for runs in results.runs.values() for r in runs}
    for name, spec in results.grid["runs"].items():
        if name not in counted or not (counted[name].folder / "episode.gif").exists():
            continue
        folder = counted[name].folder
        stem = f"{spec['task']}-{spec['agent']}-s{spec['seed']}"
        (out / "episodes").mkdir(parents=True, exist_ok=True)
        for suffix in ("gif", "txt"):
            if (folder / f"episode.{suffix}").exists():
                target = out / "episodes" / f"{stem}.{suffix}"
                write_atomic(target, (folder / f"episode.{suffix}").read_bytes())
                written.add(target)
        lines += [
            f"- {spec['task']}, {results.label(spec['agent'])}, seed {spec['seed']} "
            f"([trace](episodes/{stem}.txt)):",
            "",
            f"  ![{stem}](episodes/{stem}.gif)",
            "",
        ]
    for stale in sorted((out / "episodes").glob("*")):
        if stale.suffix in (".gif", ".txt") and stale not in written:
            stale.unlink()
    if lines:
        lines = ["", "Greedy episodes of the final networks (`hdreprel explain`) on the first "
                 f"evaluation seed, cut off after {EPISODE_STEPS} steps:", "", *lines]  # fmt: skip
    return lines


def summary_markdown(results: Results, details: str) -> list[str]:
    """The README's table of a grid: per task, each agent's seeds, final success and mean
    steps to the first evaluation >= 95% (one cell an agent, so that a grid of six agents
    still reads), and P(agent > baseline) of each pair; ``details`` is the path of the full
    results.md."""
    agents = results.agents
    names = [results.label(a) for a in agents]
    _, found = _comparison(results)
    pairs = [p for p in results.pairs if found.get(p)]
    lines = [
        "| task | seeds | "
        + " | ".join(names)
        + "".join(f" | P({results.label(a)} > {results.label(b)})" for a, b in pairs)
        + " |",
        "|---|---|" + "---|" * len(agents) + "---|" * len(pairs),
    ]
    for task in results.grid["tasks"]:
        seeds, cells = [], []
        for agent in agents:
            runs = results.of(task["name"], agent)
            seeds.append(str(len(runs)))
            if not runs:
                cells.append("-")
                continue
            row = TaskRow(task["name"], agent, runs)
            cells.append(f"{with_ci(row.final())}; {first_text(row, short=True)}")
        ps = [found[pair].get(task["name"]) for pair in pairs]
        lines.append(
            f"| {task['name']} | {' + '.join(seeds)} | "
            + " | ".join(cells)
            + "".join(f" | {with_ci(p) if p else '-'}" for p in ps)
            + " |"
        )
    counted = sum(len(v) for v in results.runs.values())
    return [
        *lines,
        "",
        f"{counted} of {len(results.grid['runs'])} runs of {_files(results)} counted. Each "
        "agent's cell: final greedy success; mean steps to the first evaluation ≥ 95% (≥: "
        "some seeds never got there, counted at the budget); means over seeds [95% CI]; "
        f"seeds given as {' + '.join(names)}. Per-seed steps, "
        f"areas under the curve and the answers to Q1 and Q2: "
        f"[{details}]({details}).",
    ]


def write_report(
    roots: Sequence[Path],
    out: Path,
    readme: Path | None = None,
    results: Results | None = None,
) -> list[Path]:
    """Write results.md and the figures of the grids under ``roots``, one results folder or
    several (``results``: as ``read_folders`` read them) into ``out``, and, given ``readme``,
    their summary table into it (see update_readme). Both are checked before anything is
    written: a ValueError names ``out`` where it is a file or cannot be made or written,
    ``readme`` where ``readme_lines`` refuses it."""
    if out.exists() and not out.is_dir():
        raise ValueError(f"--out {out} is a file, not a folder")
    results = read_folders(roots) if results is None else results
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
        episodes = copy_episodes(results, out)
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


__all__ = ["read_folders", "read_results", "results_markdown", "summary_markdown", "write_report"]
