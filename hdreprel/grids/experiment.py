"""Run an experiment grid (``hdreprel.grids.grid``) on Ray: one Ray task of one CPU per run.

Ray Core rather than Ray Tune: a grid is a fixed list of runs, and the only scheduling it
needs is that a +T run waits for its source, which an object ref passed as an argument says
exactly. Tune would add what this project already has in its run folders (trial folders,
checkpointing, resuming, result logging), a second copy of each, kept its own way.

Each task trains its run in a child process (``python -m hdreprel.cli train``: one Prolog
engine and one torch per run, and a crash takes only that run with it), writing its output to
a log file beside the run folder, then runs the task's zero-shot evaluations into
``zero_shot.json``. Running a grid again skips finished runs, resumes interrupted ones from
their checkpoint and starts the rest. The small files of each finished run are returned to
the driver, which copies them into the results folder (to commit), and a +T run's source
returns its final networks too, which reach the +T run through Ray's object store: a cluster
without a shared file system brings every result home and runs +T. A task whose worker or node
dies is retried by Ray: it resumes from the run's last checkpoint where the run folder is on a
shared path, and starts over otherwise (same seed, same curve). The environment code of a
domain of the user's own (its declaration's ``env.python_path``) travels to every worker
through Ray's ``runtime_env``; its ``.pl`` and ``.toml`` are read from their path. With no
address given, the grid starts a Ray cluster of its own and never attaches to one already
running on the machine.
"""

from __future__ import annotations

import ctypes
import fcntl
import json
import logging
import os
import re
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, field
from datetime import datetime, timezone
from pathlib import Path
from typing import Any, TextIO

from hdreprel.config import TrainConfig, config_arguments
from hdreprel.declarations import load_declaration
from hdreprel.grids.grid import EPISODE_STEPS, Grid, GridRun
from hdreprel.runs.folder import LOCK_FILE, RunFolder

RESULT_FILES = (
    "config.json", "metrics.csv", "summary.json", "zero_shot.json", "episode.txt", "episode.gif",
)  # fmt: skip
"""The small files of a finished run that go into the results folder (never checkpoints):
episode.* is the greedy episode (``hdreprel explain``) of each task's first seed."""
NODE_RETRIES = 3
"""How often Ray runs a run's task again after its worker or node died."""
LOCK_WAIT_SECONDS = 120.0
"""How long a retried run waits for the trainer of its earlier try to checkpoint and stop."""
INTERRUPTED = (128 + signal.SIGINT, 128 + signal.SIGTERM)
"""Exit statuses of ``hdreprel train`` stopped by a signal, after its checkpoint."""


@dataclass(frozen=True)
class RunSpec:
    """What a Ray task needs to know to train one run; plain data, so it travels."""

    name: str
    folder: str
    log: str
    config: dict[str, Any]
    transfer: bool = False
    """A +T run: it starts from the networks its source's Outcome brings."""
    feeds_transfer: bool = False
    """A +T run starts from this one: its Outcome brings its final networks along."""
    zero_shot_parameter: str = ""
    """The environment argument the zero-shot evaluations change (the domain's size)."""
    zero_shot_sizes: tuple[int, ...] = ()
    zero_shot_episodes: int = 0
    episode: bool = False
    """Also record the final networks' greedy episode (trace and GIF)."""


@dataclass(frozen=True)
class Outcome:
    """How one run ended: ``finished``, ``failed``, ``interrupted`` or ``skipped``."""

    name: str
    status: str
    message: str = ""
    log: str = ""
    files: dict[str, bytes] = field(default_factory=dict)
    networks: dict[str, bytes] = field(default_factory=dict)
    """For a +T run's source: its config.json and final networks (``checkpoints/latest.pt``),
    which travel through Ray's object store to wherever the +T run trains."""


# --- one run, inside its Ray task --------------------------------------------------------


def run_state(folder: Path, config: TrainConfig) -> tuple[str, str]:
    """What ``folder`` holds for a run of ``config``, and why: ``new``, ``finished``,
    ``interrupted`` (``--resume`` continues it, from step 0 if it has no checkpoint yet, or
    extends it to more steps) or ``other`` (files that are no run, a run of another config,
    a run that failed)."""
    state, why = RunFolder(folder).state()
    if state in ("new", "foreign"):
        return ("new", "") if state == "new" else ("other", why)
    try:
        saved = TrainConfig.load(folder / "config.json")
    except ValueError as e:
        return "other", str(e)
    differ = _differences(saved, config)
    if differ:
        return "other", f"{folder} holds a run of another config ({differ}); move it away to rerun"
    if state == "failed":
        return "other", f"{folder} failed earlier ({why}); move it away to run it again"
    if state == "finished" and _summary_step(folder / "summary.json") >= config.run.steps:
        return "finished", ""
    return "interrupted", ""


def _differences(saved: TrainConfig, wanted: TrainConfig) -> str:
    """The fields (other than steps, which may grow) where two configs differ, as text."""
    a, b = saved.to_json(), wanted.to_json()
    return ", ".join(
        f"{k}: {a[k]!r} there, {b[k]!r} here" for k in a if k != "steps" and a[k] != b[k]
    )


def _summary_step(path: Path) -> int:
    try:
        return int(json.loads(path.read_text())["step"])
    except (OSError, ValueError, KeyError, TypeError):
        return -1


def execute(spec: RunSpec, source: Outcome | None = None) -> Outcome:
    """Train (or resume) one run, then evaluate it zero-shot; never raises for a run that
    fails, except KeyboardInterrupt (Ray's cancel), after the child has checkpointed."""
    # Ray's cancel raises KeyboardInterrupt through Python's SIGINT handler, which a worker
    # lacks when the grid was started with SIGINT ignored (`hdreprel experiment ... &`)
    previous = signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        return _execute(spec, source)
    finally:
        signal.signal(signal.SIGINT, previous)


def _execute(spec: RunSpec, source: Outcome | None) -> Outcome:
    if source is not None and source.status != "finished":
        return Outcome(spec.name, "skipped", f"its source {source.name} is {source.status}")
    folder, log_path = Path(spec.folder), Path(spec.log)
    log_path.parent.mkdir(parents=True, exist_ok=True)
    config = TrainConfig.from_json(spec.config)
    with open(log_path, "a") as log:
        _wait_until_free(folder, log)
        state, why = run_state(folder, config)
        if state == "other":
            return Outcome(spec.name, "failed", why, spec.log)
        shipped = source.networks if source is not None else {}
        if spec.transfer and state == "new" and not shipped:  # resumed, it needs them no more
            return Outcome(spec.name, "skipped", "its source's final networks are not there")
        if state != "finished":
            argv = ["train", "--out", spec.folder]  # its progress lines feed the grid's bar
            if state == "interrupted":
                argv += ["--resume", "--steps", str(config.run.steps)]
            else:
                argv += config_arguments(config)
            with _source_folder(shipped if spec.transfer and state == "new" else {}, folder) as at:
                if at is not None:
                    argv += ["--from", str(at)]
                status = _child(argv, log)
            if status in INTERRUPTED:
                return Outcome(spec.name, "interrupted", "checkpointed", spec.log)
            if status != 0:
                why = f"train exited with status {status}: {_last_line(log_path)}"
                return Outcome(spec.name, "failed", why, spec.log)
        if spec.zero_shot_sizes and not (folder / "zero_shot.json").exists():
            _zero_shot(spec, log)
        if spec.episode and not (folder / "episode.gif").exists():
            _episode(spec, log)
    files = {n: (folder / n).read_bytes() for n in RESULT_FILES if (folder / n).exists()}
    networks = final_networks(folder) if spec.feeds_transfer else {}
    return Outcome(spec.name, "finished", _result_line(files), spec.log, files, networks)


def final_networks(folder: Path) -> dict[str, bytes]:
    """What a +T run needs of the finished run in ``folder``: its config.json and its final
    networks (``step_<last>.pt``, a few MB, not the resume checkpoint with its buffers), as
    the files of a run folder that ``hdreprel train --from`` reads; {} where they are gone."""
    step = _summary_step(folder / "summary.json")
    networks = folder / "checkpoints" / f"step_{step}.pt"
    config = folder / "config.json"
    if not (networks.is_file() and config.is_file()):
        return {}
    return {"config.json": config.read_bytes(), "checkpoints/latest.pt": networks.read_bytes()}


@contextmanager
def _source_folder(networks: dict[str, bytes], folder: Path) -> Iterator[Path | None]:
    """A +T run's source, written beside its run folder from the ``networks`` its Outcome
    brought (no shared file system needed), and removed after; None where there are none."""
    if not networks:
        yield None
        return
    folder.parent.mkdir(parents=True, exist_ok=True)
    place = Path(tempfile.mkdtemp(prefix=f".{folder.name}-from-", dir=folder.parent))
    try:
        for name, data in networks.items():
            (place / name).parent.mkdir(parents=True, exist_ok=True)
            (place / name).write_bytes(data)
        yield place
    finally:
        shutil.rmtree(place, ignore_errors=True)


def _child(argv: list[str], log: TextIO) -> int:
    """Run ``hdreprel ARGV`` with its output in ``log``; on KeyboardInterrupt (Ctrl-C, or
    Ray cancelling the task) ask it to checkpoint and stop, wait for it, and re-raise."""
    command = [sys.executable, "-m", "hdreprel.cli", *argv]
    _note(log, " ".join(command))
    child = subprocess.Popen(
        command, stdout=log, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
        start_new_session=True,  # signals reach it from here only, once
        preexec_fn=_stop_with_parent,
    )  # fmt: skip
    try:
        while child.poll() is None:
            time.sleep(0.25)  # short sleeps, so that an interrupt is seen at once
    except KeyboardInterrupt:
        _note(log, "the grid is stopping: asking the run to checkpoint and stop")
        child.send_signal(signal.SIGINT)
        child.wait()
        raise
    return child.returncode


def _stop_with_parent() -> None:
    """In the child, before it runs: SIGTERM it when this worker dies (Linux), so that a run
    whose node is lost checkpoints and stops instead of training on unwatched beside the
    retry. (Between fork and exec: one system call, nothing imported.)"""
    if _PRCTL is not None:
        _PRCTL(_PR_SET_PDEATHSIG, signal.SIGTERM)


_PR_SET_PDEATHSIG = 1
_PRCTL: Any = ctypes.CDLL(None).prctl if sys.platform.startswith("linux") else None


def _wait_until_free(folder: Path, log: TextIO) -> None:
    """Wait (at most LOCK_WAIT_SECONDS) while another process holds the run folder: the
    trainer of this run's earlier try, stopping after its worker died."""
    lock = folder / LOCK_FILE
    if not lock.exists():
        return
    deadline = time.monotonic() + LOCK_WAIT_SECONDS
    with open(lock, "rb") as f:
        waiting = False
        while True:
            try:
                fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                if not waiting:
                    _note(log, "waiting for the run's earlier trainer to checkpoint and stop")
                    waiting = True
                if time.monotonic() > deadline:
                    return  # train refuses the folder, naming the process that holds it
                time.sleep(0.5)
                continue
            fcntl.flock(f, fcntl.LOCK_UN)
            return


def _zero_shot(spec: RunSpec, log: TextIO) -> None:
    """Greedy evaluations of the run's latest networks on other sizes of its environment."""
    results: list[dict[str, Any]] = []
    for n in spec.zero_shot_sizes:
        argv = ["eval", spec.folder, "--size", str(n), "--episodes"]
        command = [sys.executable, "-m", "hdreprel.cli", *argv, str(spec.zero_shot_episodes)]
        _note(log, " ".join(command) + " --json")
        done = subprocess.run(
            [*command, "--json"], stdout=subprocess.PIPE, stderr=log, stdin=subprocess.DEVNULL,
            text=True, check=False,
        )  # fmt: skip
        if done.returncode == 0:
            reply = json.loads(done.stdout)
            keys = ("episodes", "success_rate", "mean_return", "mean_length", "checkpoint_step")
            results.append({spec.zero_shot_parameter: n, **{k: reply[k] for k in keys}})
        else:  # the baseline cannot read more objects than its vector has slots
            results.append({spec.zero_shot_parameter: n, "error": _last_line(Path(log.name))})
    text = json.dumps({"checkpoint": "latest", "results": results}, indent=2) + "\n"
    target = Path(spec.folder) / "zero_shot.json"
    tmp = target.with_name(target.name + ".tmp")
    tmp.write_text(text)
    tmp.replace(target)


def _episode(spec: RunSpec, log: TextIO) -> None:
    """The final networks' greedy episode on the first evaluation seed, its first
    ``EPISODE_STEPS`` steps: its trace as text and its GIF, for the report (a failure to draw
    it is logged, and costs the run nothing)."""
    folder = Path(spec.folder)
    argv = ["explain", spec.folder, "--steps", str(EPISODE_STEPS)]
    argv += ["--gif", str(folder / "episode.gif")]
    command = [sys.executable, "-m", "hdreprel.cli", *argv]
    _note(log, " ".join(command))
    with open(folder / "episode.txt", "w") as trace:
        done = subprocess.run(
            command, stdout=trace, stderr=log, stdin=subprocess.DEVNULL, check=False
        )
    if done.returncode != 0:
        (folder / "episode.txt").unlink(missing_ok=True)
        (folder / "episode.gif").unlink(missing_ok=True)


def _note(log: TextIO, line: str) -> None:
    stamp = datetime.now(timezone.utc).strftime("%Y-%m-%d %H:%M:%S")
    log.write(f"=== {stamp} {line}\n")
    log.flush()


def _last_line(path: Path) -> str:
    try:
        lines = [ln for ln in path.read_text(errors="replace").splitlines() if ln.strip()]
    except OSError:
        return ""
    return lines[-1].strip() if lines else ""


def _result_line(files: dict[str, bytes]) -> str:
    try:
        summary = json.loads(files["summary.json"])
        final = summary["final_eval"]
        return f"greedy success {final['success_rate']:.2f} at step {summary['step']}"
    except (KeyError, ValueError, TypeError):
        return ""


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
    # SIGTERM stops the grid as Ctrl-C does (ray.init installed a handler that only logs)
    previous = signal.signal(signal.SIGTERM, _interrupt)
    try:
        with _progress_bar(len(runs), todo, out, progress) as bar:
            _schedule(ray, todo, out, results, result, bar)
    finally:
        signal.signal(signal.SIGTERM, previous)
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
    their chain waits on them."""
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
    todo = [r for r in runs if r.name not in done]
    return sorted(todo, key=lambda r: r.source is None or r.source not in done)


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
            tmp = target.with_name(f".{name}.tmp")
            tmp.write_bytes(files[name])
            tmp.replace(target)
        elif target.is_file():
            target.unlink()  # an older copy's episode, say, that this run did not draw


# --- progress ----------------------------------------------------------------------------------

_STEP = re.compile(rb"step +(\d+)/\d+")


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
        """The steps a run has done, read from its log's last progress line or its summary."""
        folder = self.out / run.name
        if _summary_step(folder / "summary.json") >= run.config.run.steps:
            return run.config.run.steps
        try:
            with open(self.out / f"{run.name}.log", "rb") as f:
                f.seek(0, os.SEEK_END)
                f.seek(max(0, f.tell() - 4096))
                found = _STEP.findall(f.read())
        except OSError:
            return 0
        return min(int(found[-1]), run.config.run.steps) if found else 0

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
