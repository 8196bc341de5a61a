"""The commands on a grid: ``experiment`` and ``report``."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from hdreprel.cli.common import Commands, say
from hdreprel.text import counted


def add_experiment_command(sub: Commands) -> None:
    """``hdreprel experiment``: every run of a grid file, on Ray."""
    experiment = sub.add_parser(
        "experiment", help="run every (task, agent, seed) of a grid file on Ray, resumably"
    )
    experiment.add_argument("grid", type=Path, help="a grid file, e.g. experiments/paper.toml")
    experiment.add_argument(
        "--out", type=Path, help="folder of the run folders (default runs/<grid name>)"
    )
    experiment.add_argument(
        "--results",
        type=Path,
        help="where each finished run's small files are copied, to commit (default "
        "results/<grid name>)",
    )
    experiment.add_argument(
        "--address",
        help="a running Ray cluster (host:port, ray://host:port or auto; default RAY_ADDRESS, "
        "else a local cluster on this machine)",
    )
    experiment.add_argument(
        "--num-cpus", type=int, help="CPUs of the local cluster (default: all; one run each)"
    )
    experiment.add_argument(
        "--tasks",
        type=lambda text: [t for t in text.split(",") if t],
        metavar="TASK[,TASK]",
        help="run only these tasks of the grid, and the tasks their +T runs start from",
    )
    experiment.add_argument("--check", action="store_true", help="check the grid file and stop")
    experiment.add_argument("--quiet", action="store_true", help="no progress bar")


def add_report_command(sub: Commands) -> None:
    """``hdreprel report``: results.md and the figures of a grid."""
    report = sub.add_parser(
        "report", help="figures and results.md from the run folders of one grid or several"
    )
    report.add_argument(
        "runs",
        type=Path,
        nargs="+",
        help="a grid's run or results folder (holds grid.json); several are reported as one, "
        "a run that two grids name with one config counted once (the first folder's where two "
        "hold a task and agent with different configs)",
    )
    report.add_argument(
        "--out", type=Path, default=Path("docs"), help="where results.md and figures/ go (docs)"
    )
    report.add_argument(
        "--tasks",
        type=lambda text: [t for t in text.split(",") if t],
        metavar="TASK[,TASK]",
        help="report only these tasks of the grids (docs/baselines: the baselines grid's, "
        "not every task of results/paper that it shares cells with)",
    )
    report.add_argument(
        "--readme",
        type=Path,
        help="also write the grid's summary table into this file, between its two marker "
        "lines (<!-- results of the grid NAME: ... -->; make figures: README.md)",
    )


def experiment(args: argparse.Namespace) -> int:
    from hdreprel.grids.grid import load_grid

    grid = load_grid(args.grid)
    runs = grid.runs if args.tasks is None else grid.select(args.tasks)
    if args.num_cpus is not None and args.num_cpus < 1:
        raise ValueError(f"--num-cpus must be at least 1, not {args.num_cpus}")
    print(
        f"{grid.file}: {counted(len(runs), 'run')} "
        f"({counted(len({r.task.name for r in runs}), 'task')}), "
        f"{sum(r.config.run.steps for r in runs):,} environment steps in all",
        file=sys.stderr,
    )
    from hdreprel.envs.check import preflight
    from hdreprel.grids.experiment import check_folders, run_grid

    out = args.out or Path("runs") / grid.name
    results = args.results or Path("results") / grid.name
    check_folders(out, results)
    for domain, task in dict.fromkeys((r.config.run.domain, r.config.run.task) for r in runs):
        preflight(domain, task)  # imports the entry point; an env at odds never trains
    from hdreprel.runs.memory import check_memory

    checked = {r.config.replace(seed=0): r for r in runs}  # one run per config, as train checks
    for config, run in checked.items():
        try:
            check_memory(config)
        except ValueError as e:
            raise ValueError(f"{grid.file}: task {run.task.name}, {run.agent}: {e}") from e
    if args.check:
        return 0
    result = run_grid(grid, out, results, args.address, args.num_cpus, not args.quiet, args.tasks)
    counts = {s: result.count(s) for s in ("finished", "failed", "skipped", "interrupted")}
    print(
        "hdreprel: grid "
        + ", ".join(f"{n} {s}" for s, n in counts.items() if n)
        + f" of {len(runs)} runs ({out}; results in {results})",
        file=sys.stderr,
    )
    if result.interrupted:
        print("hdreprel: run the same command again to resume", file=sys.stderr)
    return result.exit_status


def report(args: argparse.Namespace) -> int:
    from hdreprel.grids.report import write_report
    from hdreprel.grids.results import Folder, read_folders

    results = read_folders(args.runs)
    if args.tasks is not None:
        results = results.only(args.tasks)
    written = write_report(args.runs, args.out, args.readme, results)
    # results.md lists every run left out, these too
    for folder in results.folders or (Folder(args.runs[0], results),):
        for name, why in folder.results.damaged:
            say(f"{folder.root / name}: not counted: {why}")
    for conflict in results.conflicts:
        say(f"not counted: {conflict}")
    for path in written:
        print(path)
    return 0
