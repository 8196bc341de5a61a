"""The one training entry point: train a run of a config into its folder, or continue it.

Training runs in batch mode (paper Sec. III-E): ``collect_steps`` environment steps fill the
agents' buffers, then each learner does its share of ``updates_per_step`` updates per new
transition. Every ``eval_every`` steps the greedy policy is evaluated on a fixed set of seeds,
counting the environment's return only (never t_R). SIGINT or SIGTERM finishes the current
step, writes a checkpoint and stops; ``resume`` continues from it to the very same result an
uninterrupted run gives. A step that does not end within ``STOP_GRACE`` seconds of the signal
(an update or an allocation inside torch, where Python's handlers cannot run), or a second
signal, ends the process at once: the run keeps its last checkpoint, as a killed run does.
"""

from __future__ import annotations

import math
import os
import select
import signal
import sys
import threading
from collections import deque
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from types import FrameType

from hdreprel.agents import Step, SteppedAgent
from hdreprel.config import SB3_AGENTS, TrainConfig
from hdreprel.envs.check import preflight
from hdreprel.errors import CheckpointError, TrainingDiverged, TrainingInterrupted
from hdreprel.learning.grounding import GROUNDING
from hdreprel.runs.evaluate import EvalResult, action_mask
from hdreprel.runs.folder import FIRST_CHECKPOINT, RunFolder, refusal
from hdreprel.runs.memory import check_memory
from hdreprel.runs.resume import resumable, start_from
from hdreprel.runs.session import (
    Log,
    Position,
    Run,
    build_run,
    checkpoint,
    evaluate_and_log,
    finish,
    open_log,
    restore,
    start,
)

Stopped = Callable[[], "int | None"]
"""A poll: the signal that asked the run to stop, or None."""
Driver = Callable[[Run, Position, Log, Stopped], EvalResult]
"""What trains a run from where it stands to its last step, and returns its last evaluation."""

# --- training --------------------------------------------------------------------------------


STOP_GRACE = 5.0
"""Seconds a signal may wait for Python's handler to run before the process ends at once."""


@contextmanager
def _stop_on_signals(out: Path) -> Iterator[Stopped]:
    """While inside, SIGINT and SIGTERM only ask the loop to stop; yields a poll. A signal
    the loop does not take up in time, or a second one, ends the process (``_StopWatch``)."""
    caught: list[int] = []
    watch = _StopWatch(out)

    def handler(signum: int, frame: FrameType | None) -> None:
        caught.append(signum)

    def poll() -> int | None:
        if caught:
            watch.heard()
        return caught[0] if caught else None

    signals = (signal.SIGINT, signal.SIGTERM)
    previous = {s: signal.signal(s, handler) for s in signals}
    # a parent may hand its blocked signals down: a process started from a Ray worker has
    # SIGINT blocked, and would never see the grid's Ctrl-C
    signal.pthread_sigmask(signal.SIG_UNBLOCK, signals)
    try:
        yield poll
    finally:
        watch.close()
        for s, h in previous.items():
            signal.signal(s, h)


class _StopWatch:
    """Ends the process when the loop does not take up a signal in time, or at a second one.

    A signal only asks the loop to stop at the end of its step, and Python runs the signal's
    handler only between bytecodes of the main thread: a step inside one long torch call (an
    update of a huge network, an allocation) or in an environment's step that never returns
    would keep the run going for minutes, or for ever. The signal's number is also written, at
    once and from C, to the wakeup fd (``signal.set_wakeup_fd``), which this thread reads
    (torch and blocking calls give up the GIL, so it runs meanwhile). If the loop has not
    reached the end of its step within ``grace`` seconds, or a second signal comes once it has
    (while it saves), the process ends with the signal's status and no new checkpoint: every
    file of the run folder is written whole (hdreprel.files), so the run keeps its last
    checkpoint and ``--resume`` continues from it, as after a kill.
    """

    def __init__(self, out: Path, grace: float = STOP_GRACE) -> None:
        self.out, self.grace = out, grace
        self._read, self._write = os.pipe()
        os.set_blocking(self._write, False)
        self._previous = signal.set_wakeup_fd(self._write, warn_on_full_buffer=False)
        self._heard = threading.Event()
        self._closed = threading.Event()
        self._pending: deque[int] = deque()
        self._thread = threading.Thread(target=self._watch, name="hdreprel-stop", daemon=True)
        self._thread.start()

    def heard(self) -> None:
        """The loop has seen the signal at the end of its step: it saves and stops."""
        self._heard.set()

    def close(self) -> None:
        self._closed.set()
        self._heard.set()
        signal.set_wakeup_fd(self._previous)
        os.write(self._write, b"\0")  # wakes the thread; no signal has the number 0
        self._thread.join()
        os.close(self._read)
        os.close(self._write)

    def _next_signal(self) -> int | None:
        """The next signal's number, or None once closed."""
        while not self._pending and not self._closed.is_set():
            select.select([self._read], [], [])
            self._pending.extend(n for n in os.read(self._read, 64) if n)
        return None if self._closed.is_set() else self._pending.popleft()

    def _watch(self) -> None:
        signum = self._next_signal()
        if signum is None:
            return
        if self._heard.wait(self.grace):
            signum = self._next_signal()
            why = "a second signal came before the run had saved its checkpoint"
        else:
            why = (
                f"the step in progress (a long call inside torch or the environment) did "
                f"not end within {self.grace:g} s of the signal"
            )
        if signum is None or self._closed.is_set():
            return
        sys.stderr.write(
            f"\nhdreprel: stopped at once by signal {signum}: {why}; the run keeps its last "
            f"checkpoint; continue with: hdreprel train --out {self.out} --resume\n"
        )
        sys.stderr.flush()
        os._exit(128 + signum)


def train(
    config: TrainConfig,
    out: Path,
    resume: bool = False,
    transfer: Path | None = None,
    progress: bool = True,
) -> EvalResult:
    """Train ``config`` into the run folder ``out`` (or continue it with ``resume``).

    ``transfer`` is a finished run of the same domain whose networks start this one (+T,
    fresh buffers). Returns the final evaluation. Raises TrainingInterrupted after a signal,
    with the checkpoint saved; TrainingDiverged when a loss is not finite (summary.json
    says so); RunFinished when ``resume`` finds nothing more to train; CheckpointError for a
    folder that cannot take this run, or one another process is training;
    EnvironmentMismatch, before anything is written, when a short ``hdreprel check`` finds
    the environment at odds with its domain file; ValueError, before anything is made, when
    the run would need more memory than the machine has (``check_memory``).
    """
    if not resume:  # refuse before the seconds of setting up
        state, why = RunFolder(out).state()
        if state != "new":
            raise CheckpointError(refusal(out, state, why))
    preflight(config.run.domain, config.run.task)  # an env at odds with its domain never trains
    check_memory(config)  # before any buffer, network or run folder is made
    with _stop_on_signals(out) as stopped:
        return _train(config, out, resume, transfer, progress, stopped)


def _train(
    config: TrainConfig,
    out: Path,
    resume: bool,
    transfer: Path | None,
    progress: bool,
    stopped: Callable[[], int | None],
) -> EvalResult:
    run = build_run(config, out)
    drive = _driver(config)
    if transfer is not None:  # checked against this config before anything is written
        start_from(transfer, config, run.agent)
    with run.folder.locked():
        checkpoint = resumable(run.folder, config) if resume else None
        at = start(run, create=not resume) if checkpoint is None else restore(run, checkpoint)
        return drive(run, at, open_log(run, at, progress), stopped)


def _driver(config: TrainConfig) -> Driver:
    """What trains a run of ``config``: Stable-Baselines3's own loop for its adapters
    (hdreprel.runs.library), this module's for the agents it steps."""
    if config.run.agent in SB3_AGENTS:
        from hdreprel.runs.library import library_loop  # SB3 is imported for its runs only

        return library_loop
    return _loop


def _loop(run: Run, at: Position, log: Log, stopped: Stopped) -> EvalResult:
    """Train from ``at`` to the config's steps: each step collects, every ``collect_steps``
    the learners train, every ``eval_every`` the greedy policy is evaluated; checkpoints, and
    a stop at a signal, in between. Returns the last evaluation."""
    config, agent = run.config.run, run.agent
    assert isinstance(agent, SteppedAgent)  # DRIVERS gives this loop only such an agent
    last = EvalResult(0, float("nan"), float("nan"), float("nan"))
    if at.step == 0:
        at.obs, at.info = run.env.reset(seed=config.seed)
        agent.reset(at.obs, at.info)
        last = evaluate_and_log(run, at, log)
    log.bar.start(at.step)
    while at.step < config.steps:
        epsilon = run.config.agent.epsilon(at.step)
        _collect_step(run, agent, at, log, epsilon)
        if at.step % config.collect_steps == 0 and at.step >= config.learning_starts:
            _train_phase(run, agent, at, log)
        if at.step % config.eval_every == 0 or at.step == config.steps:
            last = evaluate_and_log(run, at, log)
        if at.step % config.checkpoint_every == 0 or at.step in (FIRST_CHECKPOINT, config.steps):
            checkpoint(run, at)
        log.bar.update(at.step, epsilon, log.window)
        signum = stopped()
        if signum is not None and at.step < config.steps:
            checkpoint(run, at)
            log.board.close()
            raise TrainingInterrupted(signum, at.step, run.folder.latest)
    log.bar.update(at.step, run.config.agent.epsilon(at.step), log.window, force=True)
    finish(run, at, log, last)
    return last


def _collect_step(run: Run, agent: SteppedAgent, at: Position, log: Log, epsilon: float) -> None:
    """One environment step with an ``epsilon``-greedy action, which the agent observes (and
    stores); a new episode where this one ended."""
    env, timers = run.env, run.timers
    with timers.time("act"):
        mask = action_mask(at.info, run.config.masks_actions)
        action = agent.act(at.obs, epsilon, run.rng, mask)
    with timers.time("env"):
        next_obs, reward, terminated, truncated, next_info = env.step(action)
    with timers.time("observe"):
        option_step = agent.observe(
            Step(at.obs, action, float(reward), next_obs, next_info, terminated, truncated)
        )
    with timers.time("dynamics"):
        run.watch.step(at.info, next_info, action, option_step, bool(terminated), at.step + 1)
    at.obs, at.info = next_obs, next_info
    at.step += 1
    at.episode_return += float(reward)
    at.episode_length += 1
    if terminated or truncated or agent.gave_up:
        at.episodes += 1
        at.recent.append((at.episode_return, bool(terminated)))
        log.window.append(at.recent[-1])
        at.obs, at.info = env.reset()
        agent.reset(at.obs, at.info)
        at.episode_return, at.episode_length = 0.0, 0


def _train_phase(run: Run, agent: SteppedAgent, at: Position, log: Log) -> None:
    """Each learner's share of the updates (and the grounding network's); a loss that is not
    finite fails the run (TrainingDiverged, summary.json says so)."""
    with run.timers.time("update"):
        for name, values in agent.train(run.rng).items():
            if not all(map(math.isfinite, values)):
                error = TrainingDiverged(name, at.step, run.folder.latest)
                run.folder.finish({"status": "failed", "reason": str(error), "step": at.step})
                log.board.close()
                raise error
            at.losses[name].extend(values)
            if name != GROUNDING:
                at.updates += len(values)
