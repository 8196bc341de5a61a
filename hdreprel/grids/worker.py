"""One run of a grid inside its Ray task: train (or resume) it, evaluate it zero-shot, record its
greedy episode, and bring its small files home.

The run trains in a child process (``python -m hdreprel.cli train``: one Prolog engine and one
torch per run, and a crash takes only that run with it), writing its output to a log file
beside the run folder, then runs the task's zero-shot evaluations into ``zero_shot.json``. A
+T run's source returns its final networks with its files, and the +T run writes them beside
its own folder to start from: no shared file system is needed.
"""

from __future__ import annotations

import ctypes
import fcntl
import json
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from datetime import datetime, timezone
from pathlib import Path
from typing import Any, TextIO

from hdreprel.config import TrainConfig
from hdreprel.files import write_atomic
from hdreprel.grids.grid import EPISODE_STEPS
from hdreprel.runs.folder import LOCK_FILE, RunFolder
from hdreprel.train_flags import config_arguments

RESULT_FILES = (
    "config.json", "metrics.csv", "summary.json", "zero_shot.json", "episode.txt", "episode.gif",
    "dynamics.json",
)  # fmt: skip
"""The small files of a finished run that go into the results folder (never checkpoints):
episode.* is the greedy episode (``hdreprel explain``) of each task's first seed;
dynamics.json what its domain file did not explain (the report counts it per cell)."""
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
    if state == "finished" and summary_step(folder / "summary.json") >= config.run.steps:
        return "finished", ""
    return "interrupted", ""


def _differences(saved: TrainConfig, wanted: TrainConfig) -> str:
    """The fields (other than steps, which may grow) where two configs differ, as text."""
    differ = saved.differences(wanted, ignore=("steps",))
    return ", ".join(f"{k}: {there!r} there, {here!r} here" for k, (there, here) in differ.items())


def summary_step(path: Path) -> int:
    """The step the summary.json at ``path`` gives, -1 where it gives none."""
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
            argv = ["train", "--out", spec.folder]  # its progress.jsonl feeds the grid's bar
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
    step = summary_step(folder / "summary.json")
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
    write_atomic(Path(spec.folder) / "zero_shot.json", text)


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
