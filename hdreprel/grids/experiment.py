"""Run an experiment grid (``hdreprel.grids.grid``) on Ray: one Ray task of one CPU per run.

Ray Core rather than Ray Tune: a grid is a fixed list of runs, and the only scheduling it
needs is that a +T run waits for its source, which an object ref passed as an argument says
exactly. Tune would add what this project already has in its run folders (trial folders,
checkpointing, resuming, result logging), a second copy of each, kept its own way.

Each task (``hdreprel.grids.worker``) trains its run in a child process (``python -m
hdreprel.cli train``: one Prolog engine and one torch per run, and a crash takes only that run
with it), writing its output to a log file beside the run folder, then runs the task's
zero-shot evaluations into ``zero_shot.json``. Running a grid again skips finished runs,
resumes interrupted ones from their checkpoint and starts the rest. The small files of each
finished run are returned to the driver, which copies them into the results folder (to commit),
and a +T run's source returns its final networks too, which reach the +T run through Ray's
object store: a cluster without a shared file system brings every result home and runs +T. A
task whose worker or node dies is retried by Ray: it resumes from the run's last checkpoint
where the run folder is on a shared path, and starts over otherwise (same seed, same curve).
The environment code of a domain of the user's own (its declaration's ``env.python_path``)
travels to every worker through Ray's ``runtime_env``; its ``.pl`` and ``.toml`` are read from
their path. With no address given, the grid starts a Ray cluster of its own and never attaches
to one already running on the machine."""

from __future__ import annotations

import logging
import os
import re
import signal
import socket
import sys
import time
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from hdreprel.declarations import load_declaration
from hdreprel.files import write_atomic
from hdreprel.grids.grid import Grid, GridRun
from hdreprel.grids.worker import (
    RESULT_FILES,
    Outcome,
    RunSpec,
    execute,
    final_networks,
    run_state,
)
from hdreprel.grids.worker import summary_step as _summary_step
from hdreprel.runs.folder import PROGRESS_FILE
from hdreprel.runs.log import last_progress

NODE_RETRIES = 3
"""How often Ray runs a run's task again after its worker or node died."""


# --- the driver ------------------------------------------------------------------------------


@dataclass
class GridResult:
    """What happened to each run of a grid this time."""

    outcomes: dict[str, Outcome] = field(default_factory=dict)
    interrupted: bool = False

    def count(self, status: str) -> int:
        return sum(o.status == status for o in self.outcomes.values())

    @property
    def exit_status(self) -> int:
        """130 when interrupted, else the number of runs that failed (at most 100)."""
        return 130 if self.interrupted else min(self.count("failed"), 100)


def check_address(address: str | None) -> None:
    """Fail at once, naming it, when a Ray cluster address cannot be reached (ray.init
    would retry for minutes); ``None`` and ``auto`` are left to ray.init."""
    if not address or address in ("auto", "local"):
        return
    match = re.fullmatch(r"(?:ray://)?\[?([^\]/]+?)\]?:(\d+)", address)
    if match is None:
        raise ConnectionError(f"Ray address {address!r} is not host:port or ray://host:port")
    host, port = match.group(1), int(match.group(2))
    try:
        socket.create_connection((host, port), timeout=5).close()
    except OSError as e:
        raise ConnectionError(f"cannot reach a Ray cluster at {address}: {e}") from e


def check_folders(out: Path, results: Path | None) -> None:
    """Refuse an ``--out`` and a ``--results`` that are one folder or one inside the other:
    copying a run's results would then write into run folders (or the grid into its own
    results)."""
    if results is None:
        return
    a, b = out.resolve(), results.resolve()
    if a == b or a.is_relative_to(b) or b.is_relative_to(a):
        raise ValueError(
            f"--out {out} and --results {results} must be two separate folders, neither "
            "inside the other: the results copy would write into the run folders"
        )


def run_grid(
    grid: Grid,
    out: Path,
    results: Path | None,
    address: str | None = None,
    num_cpus: int | None = None,
    progress: bool = True,
    tasks: Sequence[str] | None = None,
) -> GridResult:
    """Run every run of ``grid`` (or of its ``tasks`` and their +T sources) that is not
    finished, with run folders under ``out`` and the finished runs' small files copied under
    ``results``. Ctrl-C stops the grid with every running run checkpointed."""
    import ray

    check_folders(out, results)
    address = address or os.environ.get("RAY_ADDRESS") or None
    check_address(address)
    # a local cluster's workers run at Ray's niceness 15 unless told otherwise; the runs are
    # the job here, and at 15 any other load on the machine starved them (30 steps/s)
    os.environ.setdefault("RAY_worker_niceness", "0")
    out = out.resolve()
    grid.save(out / "grid.json")
    if results is not None:
        grid.save(results / "grid.json")
    result = GridResult()
    runs = grid.runs if tasks is None else grid.select(tasks)
    todo = _runs_to_do(runs, out, results, result)
    if not todo:
        return result
    ray.init(
        # "local" starts a cluster of this process's own: never one found running here
        address="local" if address is None else address,
        num_cpus=num_cpus if address is None else None,
        include_dashboard=False,
        log_to_driver=False,
        logging_level=logging.WARNING,
        runtime_env=runtime_env(todo),
    )
    # SIGTERM stops the grid as Ctrl-C does (ray.init installed a handler that only logs);
    # and Ctrl-C does even where the grid was started with SIGINT ignored or blocked (a
    # parent's: Python leaves an inherited SIG_IGN in place, and a mask is inherited too)
    stopping = (signal.SIGINT, signal.SIGTERM)
    previous = {s: signal.signal(s, _interrupt) for s in stopping}
    signal.pthread_sigmask(signal.SIG_UNBLOCK, stopping)
    try:
        with _progress_bar(len(runs), todo, out, progress) as bar:
            _schedule(ray, todo, out, results, result, bar)
    finally:
        for s, handler in previous.items():
            signal.signal(s, handler)
        ray.shutdown()
    return result


def runtime_env(runs: Sequence[GridRun]) -> dict[str, Any] | None:
    """What Ray ships to every worker for ``runs``: the Python code of each domain of the
    user's own (the modules and packages in its declaration's ``env.python_path`` folders),
    as ``py_modules``, so that a local cluster and a remote one import its environment."""
    modules: dict[Path, None] = {}
    for domain in dict.fromkeys(r.config.run.domain for r in runs):
        for folder in load_declaration(domain).python_path:
            for path in sorted(folder.iterdir()):
                package = path.is_dir() and (path / "__init__.py").is_file()
                if package or (path.suffix == ".py" and path.is_file()):
                    modules[path] = None
    return {"py_modules": [str(p) for p in modules]} if modules else None


def _interrupt(signum: int, frame: object) -> None:
    raise KeyboardInterrupt


def _runs_to_do(
    runs: Sequence[GridRun], out: Path, results: Path | None, result: GridResult
) -> list[GridRun]:
    """The runs to submit; the others are recorded as finished. A finished run whose folder
    is gone (only its results are here) runs again if a +T run still needs its networks.
    +T runs whose source is finished come first: they are ready, and the next +T run of
    their chain waits on them. The others go seed by seed (every cell's seed 0, then every
    cell's seed 1, ...): a grid stopped half-way has measured every cell it will report, on
    fewer seeds, not half its cells on all of them. Within a seed, a task comes after the
    task it starts from, as in the grid."""
    done: set[str] = set()
    for run in runs:
        if _finished(run, out / run.name) or (
            results is not None and _finished(run, results / run.name)
        ):
            done.add(run.name)
    needed = {r.source for r in runs if r.name not in done and r.source is not None}
    for name in needed:
        if name in done and not (out / name / "checkpoints" / "latest.pt").exists():
            done.discard(name)
    for name in done:
        result.outcomes[name] = Outcome(name, "finished", "finished earlier")
    by_seed = sorted((r for r in runs if r.name not in done), key=lambda r: r.seed)
    return sorted(by_seed, key=lambda r: r.source is None or r.source not in done)


def _finished(run: GridRun, folder: Path) -> bool:
    state, _ = run_state(folder, run.config)
    zero_shot = run.task.zero_shot is None or (folder / "zero_shot.json").exists()
    # a finished run whose checkpoints are gone cannot draw its episode any more: done
    episode = (
        not run.episode
        or (folder / "episode.gif").exists()
        or not (folder / "checkpoints" / "latest.pt").exists()
    )
    return state == "finished" and zero_shot and episode


def _spec(run: GridRun, out: Path, sources: set[str]) -> RunSpec:
    zero_shot = run.task.zero_shot
    return RunSpec(
        name=run.name,
        folder=str(out / run.name),
        log=str(out / f"{run.name}.log"),
        config=run.config.to_json(),
        transfer=run.source is not None,
        feeds_transfer=run.name in sources,
        zero_shot_parameter="" if zero_shot is None else zero_shot.parameter,
        zero_shot_sizes=() if zero_shot is None else zero_shot.sizes,
        zero_shot_episodes=0 if zero_shot is None else zero_shot.episodes,
        episode=run.episode,
    )


def _schedule(
    ray: Any,
    todo: list[GridRun],
    out: Path,
    results: Path | None,
    result: GridResult,
    bar: _Bar,
) -> None:
    # A task whose worker or node dies is run again (Ray's own retries); it resumes from the
    # run's last checkpoint where the folder is still there, else starts over: the same
    # seed gives the same curve either way.
    remote = ray.remote(num_cpus=1, max_retries=NODE_RETRIES, retry_exceptions=False)(execute)
    refs: dict[str, Any] = {}
    sources = {r.source for r in todo if r.source is not None}
    for run in todo:  # sources come first in a grid
        source: Any = None
        if run.source is not None:  # its networks, from its task or, finished earlier, here
            source = refs.get(run.source) or Outcome(
                run.source, "finished", networks=final_networks(out / run.source)
            )
        refs[run.name] = remote.remote(_spec(run, out, sources), source)
    pending = {ref: name for name, ref in refs.items()}
    try:
        while pending:
            ready, _ = ray.wait(list(pending), num_returns=1, timeout=1.0)
            for ref in ready:
                outcome = _outcome(ray, ref, pending.pop(ref))
                result.outcomes[outcome.name] = outcome
                _report(outcome, results, bar)
            bar.refresh(result, set(pending.values()))
    except KeyboardInterrupt:
        result.interrupted = True
        bar.write("hdreprel: stopping the grid; each running run writes its checkpoint first")
        for ref in pending:
            ray.cancel(ref)
        ray.wait(list(pending), num_returns=len(pending), timeout=600)
        for name in pending.values():
            result.outcomes.setdefault(name, Outcome(name, "interrupted", "stopped by Ctrl-C"))


def _outcome(ray: Any, ref: Any, name: str) -> Outcome:
    try:
        outcome: Outcome = ray.get(ref)
    except ray.exceptions.TaskCancelledError:
        return Outcome(name, "interrupted", "cancelled")
    except ray.exceptions.RayError as e:  # the worker died, or the source's task did
        first = str(e).strip().splitlines()[0] if str(e).strip() else type(e).__name__
        return Outcome(name, "failed", f"Ray: {first}")
    return outcome


def _report(outcome: Outcome, results: Path | None, bar: _Bar) -> None:
    if outcome.status == "finished" and results is not None:
        copy_results(outcome.files, results / outcome.name)
    where = f"; log: {outcome.log}" if outcome.log and outcome.status == "failed" else ""
    bar.write(f"{outcome.status:>11} {outcome.name}: {outcome.message}{where}")


def copy_results(files: dict[str, bytes], folder: Path) -> None:
    """Write a finished run's small files into its results folder, each atomically; of an
    older copy there, only the result files this one lacks are removed. Nothing else in the
    folder is touched, so no checkpoint or log is ever deleted."""
    folder.mkdir(parents=True, exist_ok=True)
    for name in RESULT_FILES:
        target = folder / name
        if name in files:
            write_atomic(target, files[name])
        elif target.is_file():
            target.unlink()  # an older copy's episode, say, that this run did not draw


# --- progress ----------------------------------------------------------------------------------


class _Bar:
    """Runs done / running / left and the time left, as a tqdm bar over environment steps."""

    def __init__(self, total_runs: int, todo: list[GridRun], out: Path, enabled: bool) -> None:
        from tqdm import tqdm

        self.out = out
        self.todo = {r.name: r for r in todo}
        self.started = time.time()
        self.total_runs = total_runs
        self.done_before = total_runs - len(todo)
        total = sum(r.config.run.steps for r in todo)
        self.initial = sum(self._steps(r) for r in todo)
        self.bar = tqdm(
            total=total, initial=self.initial, unit="step", unit_scale=True, desc="grid",
            disable=not enabled, dynamic_ncols=True,
            # a log file gets a line a minute, a terminal one a second
            mininterval=1.0 if sys.stderr.isatty() else 60.0,
        )  # fmt: skip

    def _steps(self, run: GridRun) -> int:
        """The steps a run has done, read from its summary or the last record of its
        progress.jsonl (``hdreprel.runs.log.ProgressRecord``)."""
        folder = self.out / run.name
        if _summary_step(folder / "summary.json") >= run.config.run.steps:
            return run.config.run.steps
        record = last_progress(folder / PROGRESS_FILE)
        return 0 if record is None else min(record.step, run.config.run.steps)

    def refresh(self, result: GridResult, pending: set[str]) -> None:
        steps = sum(
            self.todo[n].config.run.steps
            if result.outcomes.get(n, Outcome(n, "")).status == "finished"
            else self._steps(self.todo[n])
            for n in self.todo
        )  # fmt: skip
        self.bar.update(max(0, steps - self.bar.n))
        running = sum(self._log_touched(n) for n in pending)
        finished = self.done_before + sum(
            result.outcomes[n].status == "finished" for n in self.todo if n in result.outcomes
        )
        self.bar.set_postfix_str(
            f"runs done {finished}/{self.total_runs}, running {running}, "
            f"left {len(pending) - running}, failed {result.count('failed')}",
            refresh=False,
        )

    def _log_touched(self, name: str) -> bool:
        try:
            return (self.out / f"{name}.log").stat().st_mtime >= self.started
        except OSError:
            return False

    def write(self, line: str) -> None:
        self.bar.write(line, file=sys.stderr)


@contextmanager
def _progress_bar(total_runs: int, todo: list[GridRun], out: Path, enabled: bool) -> Iterator[_Bar]:
    bar = _Bar(total_runs, todo, out, enabled)
    try:
        yield bar
    finally:
        bar.bar.close()
