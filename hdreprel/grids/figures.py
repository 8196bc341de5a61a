"""The report's figures: per figure the grid names, a column per panel, greedy success above and
return below, a line per (task, agent) with its 95% band (taxi like the paper's Fig. 5,
craftworld like its Fig. 6). Each agent keeps its colour in every figure of every report."""

from __future__ import annotations

import zlib
from collections.abc import Iterable
from pathlib import Path
from typing import TYPE_CHECKING

from hdreprel.files import replacing
from hdreprel.grids.results import Results
from hdreprel.grids.rows import seeds_text
from hdreprel.grids.statistics import curve

if TYPE_CHECKING:
    from matplotlib.artist import Artist
    from matplotlib.figure import Figure

AGENT_COLOURS = {
    "hdreprel": "tab:blue",
    "dqn": "tab:orange",
    "sb3-ppo": "tab:green",
    "sb3-dqn": "tab:red",
    "planner-only": "tab:purple",
}
"""The colours of the agents the project's grids run."""
OTHER_COLOURS = ("tab:brown", "tab:pink", "tab:olive", "tab:cyan", "tab:gray")
"""The colours of any other agent, picked by its name."""
LEGEND_INSIDE = 4
"""Lines a panel's legend may hold inside its axes; with more, one legend goes below the
figure."""
PANEL_WIDTH = 4.2
"""A panel's width, inches."""
LEGEND_COLUMN_WIDTH = 2.8
"""Inches a column of the legend below the figure takes: its longest label, "HDRePReL, no
latent grounding (5 seeds)", at 8 points, and the line before it."""


def agent_colours(agents: Iterable[str]) -> dict[str, str]:
    """A colour per agent: its own (AGENT_COLOURS), else one of OTHER_COLOURS picked by a hash
    of its name (the same in every run of the report), the next free one where two agents of
    ``agents`` would share it."""
    colours = {a: AGENT_COLOURS[a] for a in agents if a in AGENT_COLOURS}
    for agent in agents:
        if agent in colours:
            continue
        start = zlib.crc32(agent.encode())
        for i in range(len(OTHER_COLOURS)):
            colour = OTHER_COLOURS[(start + i) % len(OTHER_COLOURS)]
            if colour not in colours.values():
                break
        colours[agent] = colour  # with more agents than colours, some share one
    return colours


def plot_figure(results: Results, figure: str, path: Path) -> None:
    """Write ``draw_figure(results, figure)`` to ``path`` (a PNG), grown to hold a legend
    below the figure."""
    import matplotlib.pyplot as plt

    fig = draw_figure(results, figure)
    path.parent.mkdir(parents=True, exist_ok=True)
    try:
        with replacing(path, ".tmp.png") as tmp:  # matplotlib reads the format off the name
            fig.savefig(tmp, dpi=100, bbox_inches="tight" if fig.legends else None)
    finally:
        plt.close(fig)


def draw_figure(results: Results, figure: str) -> Figure:
    """One figure of the grid: a column per panel, greedy success above and return below;
    a line per (task, agent) with its 95% band, +T runs dashed. A panel of up to
    LEGEND_INSIDE lines has its legend inside; with more, one legend below the whole figure
    names every line once, in as many columns as its width holds."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import matplotlib.ticker

    from hdreprel.runs.log import steps_label

    tasks = [t for t in results.grid["tasks"] if t["figure"] == figure]
    panels = list(dict.fromkeys(t["panel"] for t in tasks))
    colours = agent_colours(results.agents)
    width = PANEL_WIDTH * len(panels)
    fig, axes = plt.subplots(2, len(panels), figsize=(width, 6.4), squeeze=False)
    tops = axes[0]
    for column, panel in enumerate(panels):
        top, bottom = axes[0][column], axes[1][column]
        top.set_title(panel)
        for task in (t for t in tasks if t["panel"] == panel):
            for agent in results.agents:
                runs = results.of(task["name"], agent)
                if not runs:
                    continue
                style = "--" if task.get("source") else "-"
                label = results.label(agent) + (" +T" if task.get("source") else "")
                label += f" ({seeds_text(len(runs))})"
                for ax, metric in ((top, lambda r: r.success), (bottom, lambda r: r.returns)):
                    steps, mean, low, high = curve(runs, metric)
                    colour = colours[agent]
                    ax.plot(steps, mean, style, color=colour, label=label)
                    ax.fill_between(steps, low, high, color=colour, alpha=0.2, linewidth=0)
        top.set(ylim=(-0.03, 1.03), ylabel="greedy success" if column == 0 else None)
        bottom.set(xlabel="environment steps", ylabel="greedy return" if column == 0 else None)
        for ax in (top, bottom):
            ax.grid(alpha=0.3)
            ax.xaxis.set_major_formatter(matplotlib.ticker.FuncFormatter(steps_label))
            if not ax.lines:
                ax.text(0.5, 0.5, "no finished runs yet", ha="center", transform=ax.transAxes)
    fig.suptitle(f"{figure}: mean over seeds, 95% bootstrap confidence band (rliable)")
    fig.tight_layout()
    if any(len(top.lines) > LEGEND_INSIDE for top in tops):  # below, clear of the curves
        lines: dict[str, Artist] = {}
        for top in tops:
            for handle, label in zip(*top.get_legend_handles_labels(), strict=True):
                lines.setdefault(label, handle)
        columns = max(1, int(width // LEGEND_COLUMN_WIDTH))
        fig.legend(
            handles=list(lines.values()),
            labels=list(lines),
            fontsize=8,
            loc="upper center",
            bbox_to_anchor=(0.5, 0.0),
            ncol=min(columns, len(lines)),
        )
    else:
        for top in tops:
            if top.lines:
                top.legend(fontsize=8, loc="lower right")
    return fig
