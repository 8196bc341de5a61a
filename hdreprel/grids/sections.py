"""The sections a report gains where its grids run agent variants or it reads several
results folders: the folders read and how far each grid got, the variants, and the ablation
table of each task a variant runs on."""

from __future__ import annotations

from typing import Any

from hdreprel.grids.results import Results
from hdreprel.grids.rows import TaskRow, first_with_ci, with_ci


def folders_section(results: Results) -> list[str]:
    """Which results folders a report of several read, how far each grid got, and the cells
    two of them hold with different configs."""
    lines = [
        "The results folders read, in this order (a run that two grids name with one config "
        "is one run, counted once, from the first folder that holds it finished):",
        "",
        "| results folder | grid | grid file | runs finished and counted, of the runs it names |",
        "|---|---|---|---|",
    ]
    for folder in results.folders:
        grid = folder.results.grid
        lines.append(
            f"| `{folder.root}` | {grid['name']} | `{grid['file']}` "
            f"| {folder.counted} of {len(grid['runs'])} |"
        )
    lines.append("")
    if results.conflicts:
        lines += ["Cells that two folders hold with different configs: they are two experiments "
                  "under one name, so only the first folder's runs of each count here (rename "
                  "the task in one grid file to report both):", ""]  # fmt: skip
        lines += [f"- {conflict}" for conflict in results.conflicts]
        lines.append("")
    return lines


def variants_section(results: Results) -> list[str]:
    """The agent variants the grids run, each with what makes it one."""
    if not results.variants:
        return []
    lines = ["Agent variants (an agent with train flags of its own, in the grid file's "
             "`[agents.NAME]` table):", ""]  # fmt: skip
    for name, spec in results.variants.items():
        flags = ", ".join(f"{k} = {_toml(v)}" for k, v in spec["train"].items()) or "no flags"
        lines.append(
            f"- `{name}` ({results.label(name)}): the {results.label(spec['agent'])} agent "
            f"(`{spec['agent']}`) with {flags}"
        )
    return [*lines, ""]


def _toml(value: Any) -> str:
    """A flag's value as a grid file writes it."""
    if isinstance(value, str):
        return f'"{value}"'
    if isinstance(value, bool):
        return str(value).lower()
    return str(value)


def ablation_section(results: Results) -> list[str]:
    """Per task that a grid runs an agent variant on, every agent named on it side by side."""
    tasks = [
        t
        for t in results.grid["tasks"]
        if any(results.named(t["name"], v) for v in results.variants)
    ]
    if not tasks:
        return []
    lines = ["Each task an agent variant runs on, every agent side by side (means over seeds "
             "[95% CI]; a seed that never reaches 95% counted at its budget):", ""]  # fmt: skip
    for task in tasks:
        lines += [
            f"{task['name']}:",
            "",
            "| agent | seeds | area under the success curve | first evaluation ≥ 95% "
            "| final success |",
            "|---|---|---|---|---|",
        ]
        for agent in results.agents:
            if not results.named(task["name"], agent):
                continue
            runs = results.of(task["name"], agent)
            if not runs:
                lines.append(f"| {results.label(agent)} | 0 | - | - | - |")
                continue
            row = TaskRow(task["name"], agent, runs)
            auc, first, final = with_ci(row.auc()), first_with_ci(row), with_ci(row.final())
            lines.append(f"| {results.label(agent)} | {len(runs)} | {auc} | {first} | {final} |")
        lines.append("")
    return lines
