"""The one training entry point: train a run of a config into its folder, or continue it.

Training runs in batch mode (paper Sec. III-E): ``collect_steps`` environment steps fill the
agents' buffers, then each learner does its share of ``updates_per_step`` updates per new
transition. Every ``eval_every`` steps the greedy policy is evaluated on a fixed set of seeds,
counting the environment's return only (never t_R). SIGINT or SIGTERM finishes the current
step, writes a checkpoint and stops; ``resume`` continues from it to the very same result an
uninterrupted run gives.
"""

from __future__ import annotations

import math
import pickle
import random
import signal
from collections import deque
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from types import FrameType
from typing import Any

import gymnasium
import numpy as np
import torch

from hdreprel.agents import Step
from hdreprel.config import TrainConfig
from hdreprel.envs.check import preflight
from hdreprel.errors import CheckpointError, TrainingDiverged, TrainingInterrupted
from hdreprel.learning.dqn import configure_torch
from hdreprel.learning.grounding import GROUNDING
from hdreprel.runs.build import Agent, build_agent, make_env, seed_everything
from hdreprel.runs.evaluate import EvalResult, action_mask, evaluate
from hdreprel.runs.folder import FIRST_CHECKPOINT, METRIC_COLUMNS, RunFolder, refusal
from hdreprel.runs.log import ProgressLine, TensorBoard, Timers, plot_learning_curve
from hdreprel.runs.memory import check_memory
from hdreprel.runs.resume import resumable, start_from

# --- training --------------------------------------------------------------------------------


@contextmanager
def _stop_on_signals() -> Iterator[Callable[[], int | None]]:
    """While inside, SIGINT and SIGTERM only ask the loop to stop; yields a poll."""
    caught: list[int] = []

    def handler(signum: int, frame: FrameType | None) -> None:
        caught.append(signum)

    signals = (signal.SIGINT, signal.SIGTERM)
    previous = {s: signal.signal(s, handler) for s in signals}
    # a parent may hand its blocked signals down: a process started from a Ray worker has
    # SIGINT blocked, and would never see the grid's Ctrl-C
    signal.pthread_sigmask(signal.SIG_UNBLOCK, signals)
    try:
        yield lambda: caught[0] if caught else None
    finally:
        for s, h in previous.items():
            signal.signal(s, h)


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
    with _stop_on_signals() as stopped:
        return _train(config, out, resume, transfer, progress, stopped)


def _train(
    config: TrainConfig,
    out: Path,
    resume: bool,
    transfer: Path | None,
    progress: bool,
    stopped: Callable[[], int | None],
) -> EvalResult:
    run = _build_run(config, out)
    if transfer is not None:  # checked against this config before anything is written
        start_from(transfer, config, run.agent)
    with run.folder.locked():
        checkpoint = resumable(run.folder, config) if resume else None
        at = _start(run, create=not resume) if checkpoint is None else _restore(run, checkpoint)
        return _loop(run, at, _open_log(run, at, progress), stopped)


@dataclass
class _Run:
    """The parts of a training run, built once: its config, folder, agent, environments (one
    to train in, one per evaluation episode) and random generator."""

    config: TrainConfig
    folder: RunFolder
    agent: Agent
    env: gymnasium.Env[Any, Any]
    eval_envs: list[gymnasium.Env[Any, Any]]
    rng: np.random.Generator
    columns: tuple[str, ...]
    """the columns of metrics.csv"""
    timers: Timers = field(default_factory=Timers)


@dataclass
class _Position:
    """Where the loop stands: the training episode's observation, the counters, what the
    episodes and updates since the last evaluation gave, and the metrics rows so far."""

    obs: Any
    info: dict[str, Any]
    step: int
    episodes: int
    updates: int
    episode_return: float
    episode_length: int
    recent: list[tuple[float, bool]]
    """(return, success) of each training episode since the last evaluation"""
    losses: dict[str, list[float]]
    """each learner's losses since the last evaluation"""
    rows: list[dict[str, Any]]


@dataclass
class _Log:
    """Where the loop reports: the learning curve, TensorBoard, the progress line (over the
    last 20 training episodes) and its record in progress.jsonl, and the best evaluation so
    far (its (success, return))."""

    board: TensorBoard
    bar: ProgressLine
    title: str
    best: tuple[float, float] | None
    window: deque[tuple[float, bool]]


def _build_run(config: TrainConfig, out: Path) -> _Run:
    """The parts of a run of ``config`` in the folder ``out``, from its seed (nothing is
    written yet)."""
    configure_torch(config.run.threads)
    rng = seed_everything(config.run.seed)  # before any network exists (a resume restores later)
    env = make_env(config)
    eval_envs = [make_env(config) for _ in range(config.run.eval_episodes)]
    agent = build_agent(config, env)
    columns = METRIC_COLUMNS + tuple(f"loss_{n}" for n in agent.loss_names)
    if agent.grounder is not None:
        columns += ("grounding_error",)  # training steps whose latent reading was wrong
    return _Run(config, RunFolder(out), agent, env, eval_envs, rng, columns)


def _start(run: _Run, create: bool) -> _Position:
    """Step 0 of a new run (``create``: its folder made and its config written first)."""
    if create:
        run.folder.create(run.config)
    obs, info = run.env.reset(seed=run.config.run.seed)
    run.agent.reset(obs, info)
    losses: dict[str, list[float]] = {n: [] for n in run.agent.loss_names}
    return _Position(obs, info, 0, 0, 0, 0.0, 0, [], losses, [])


def _restore(run: _Run, checkpoint: dict[str, Any]) -> _Position:
    """Where ``checkpoint`` (a ``latest.pt``) left the run: the agent, the environment and the
    generators as they were; metrics.csv cut back to its step, config.json written again."""
    run.agent.load_state_dict(checkpoint["agent"])
    run.env = pickle.loads(checkpoint["env"])
    run.rng.bit_generator.state = checkpoint["rng"]["numpy"]
    random.setstate(checkpoint["rng"]["python"])
    torch.set_rng_state(checkpoint["rng"]["torch"])
    # the seconds spent before the checkpoint, so that summary.json counts the whole run
    run.timers.seconds = dict(checkpoint["seconds"])
    step = checkpoint["step"]
    rows = [r for r in run.folder.metric_rows() if int(r["step"]) <= step]
    run.folder.write_metrics(rows, run.columns)
    run.folder.write_config(run.config)
    return _Position(
        checkpoint["obs"],
        checkpoint["info"],
        step,
        checkpoint["episodes"],
        checkpoint["updates"],
        checkpoint["episode_return"],
        checkpoint["episode_length"],
        checkpoint["recent"],
        checkpoint["losses"],
        rows,
    )


def _open_log(run: _Run, at: _Position, progress: bool) -> _Log:
    """The reports of a run that stands at ``at`` (``progress``: a progress line on stderr)."""
    r = run.config.run
    return _Log(
        TensorBoard(run.folder.path / "tb"),
        ProgressLine(r.steps, progress, file=run.folder.progress_file),
        f"{r.agent} on {r.domain} task {r.task}, seed {r.seed}",
        max(map(_score, at.rows), default=None),
        deque(at.recent[-20:], maxlen=20),
    )


def _loop(run: _Run, at: _Position, log: _Log, stopped: Callable[[], int | None]) -> EvalResult:
    """Train from ``at`` to the config's steps: each step collects, every ``collect_steps``
    the learners train, every ``eval_every`` the greedy policy is evaluated; checkpoints, and
    a stop at a signal, in between. Returns the last evaluation."""
    config = run.config.run
    last = EvalResult(0, float("nan"), float("nan"), float("nan"))
    if at.step == 0:
        last = _evaluate_and_log(run, at, log)
    log.bar.start(at.step)
    while at.step < config.steps:
        epsilon = run.config.agent.epsilon(at.step)
        _collect_step(run, at, log, epsilon)
        if at.step % config.collect_steps == 0 and at.step >= config.learning_starts:
            _train_phase(run, at, log)
        if at.step % config.eval_every == 0 or at.step == config.steps:
            last = _evaluate_and_log(run, at, log)
        if at.step % config.checkpoint_every == 0 or at.step in (FIRST_CHECKPOINT, config.steps):
            _checkpoint(run, at)
        log.bar.update(at.step, epsilon, log.window)
        signum = stopped()
        if signum is not None and at.step < config.steps:
            _checkpoint(run, at)
            log.board.close()
            raise TrainingInterrupted(signum, at.step, run.folder.latest)
    log.bar.update(at.step, run.config.agent.epsilon(at.step), log.window, force=True)
    run.folder.finish(
        {
            "status": "finished",
            "step": at.step,
            "episodes": at.episodes,
            "final_eval": last.to_json(),
            "seconds": run.timers.seconds,
        }
    )
    log.board.close()
    return last


def _collect_step(run: _Run, at: _Position, log: _Log, epsilon: float) -> None:
    """One environment step with an ``epsilon``-greedy action, which the agent observes (and
    stores); a new episode where this one ended."""
    agent, env, timers = run.agent, run.env, run.timers
    with timers.time("act"):
        mask = action_mask(at.info, run.config.agent.mask_noops)
        action = agent.act(at.obs, epsilon, run.rng, mask)
    with timers.time("env"):
        next_obs, reward, terminated, truncated, next_info = env.step(action)
    with timers.time("observe"):
        agent.observe(
            Step(at.obs, action, float(reward), next_obs, next_info, terminated, truncated)
        )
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


def _train_phase(run: _Run, at: _Position, log: _Log) -> None:
    """Each learner's share of the updates (and the grounding network's); a loss that is not
    finite fails the run (TrainingDiverged, summary.json says so)."""
    with run.timers.time("update"):
        for name, values in run.agent.train(run.rng).items():
            if not all(map(math.isfinite, values)):
                error = TrainingDiverged(name, at.step, run.folder.latest)
                run.folder.finish({"status": "failed", "reason": str(error), "step": at.step})
                log.board.close()
                raise error
            at.losses[name].extend(values)
            if name != GROUNDING:
                at.updates += len(values)


def _evaluate_and_log(run: _Run, at: _Position, log: _Log) -> EvalResult:
    """Evaluate the greedy policy; its metrics row joins metrics.csv (with what training did
    since the last one), a better one than all before keeps its networks as best.pt, and the
    learning curve and TensorBoard follow."""
    config, agent = run.config, run.agent
    with run.timers.time("eval"):
        result = evaluate(agent, run.eval_envs, mask_noops=config.agent.mask_noops)
    at.rows.append({k: _format(v) for k, v in _metrics_row(run, at, result).items()})
    run.folder.write_metrics(at.rows, run.columns)
    # the best is judged on the rounded figures the metrics keep, as a resume reads them
    if _better(_score(at.rows[-1]), log.best):
        log.best = _score(at.rows[-1])
        run.folder.save_best(agent.network_states(), config, at.step, result)
    plot_learning_curve(at.rows, run.folder.path / "learning_curve.png", log.title)
    log.board.scalars(
        at.step,
        {
            "eval/return": result.mean_return,
            "eval/success": result.success_rate,
            "eval/length": result.mean_length,
            "train/epsilon": config.agent.epsilon(at.step),
            **{f"time/{k}": v for k, v in run.timers.seconds.items()},
        },
    )
    return result


def _metrics_row(run: _Run, at: _Position, result: EvalResult) -> dict[str, Any]:
    """The metrics row of evaluation ``result`` at ``at``; the training episodes and losses
    it sums up are cleared, for the next row to sum up what comes after."""
    agent, recent = run.agent, at.recent
    row: dict[str, Any] = {
        "step": at.step,
        "episodes": at.episodes,
        "eval_return": result.mean_return,
        "eval_success": result.success_rate,
        "eval_length": result.mean_length,
        "train_return": float(np.mean([r for r, _ in recent])) if recent else "",
        "train_success": float(np.mean([s for _, s in recent])) if recent else "",
        "epsilon": run.config.agent.epsilon(at.step),
        "updates": at.updates,
        "replans": "" if agent.replans is None else agent.replans,
    }
    for name in agent.loss_names:
        row[f"loss_{name}"] = float(np.mean(at.losses[name])) if at.losses[name] else ""
        at.losses[name] = []
    if agent.grounder is not None:
        error = agent.grounder.error_rate()
        row["grounding_error"] = "" if error is None else error
    recent.clear()
    return row


def _checkpoint(run: _Run, at: _Position) -> None:
    """Save everything a resume needs (``latest.pt``) and the networks (``step_<N>.pt``)."""
    run.folder.save_checkpoint(
        {
            "config": run.config.to_json(),
            "step": at.step,
            "episodes": at.episodes,
            "updates": at.updates,
            "episode_return": at.episode_return,
            "episode_length": at.episode_length,
            "recent": list(at.recent),
            "losses": at.losses,
            "seconds": dict(run.timers.seconds),
            "agent": run.agent.state_dict(),
            "networks": run.agent.network_states(),
            "env": pickle.dumps(run.env),
            "obs": at.obs,
            "info": at.info,
            "rng": {
                "numpy": run.rng.bit_generator.state,
                "python": random.getstate(),
                "torch": torch.get_rng_state(),
            },
        },
        at.step,
    )


def _format(value: Any) -> Any:
    return f"{value:.6g}" if isinstance(value, float) else value


def _score(row: dict[str, Any]) -> tuple[float, float]:
    """A metrics row's evaluation as (greedy success, return), the order ``_better`` ranks."""
    return float(row["eval_success"]), float(row["eval_return"])


def _better(score: tuple[float, float], best: tuple[float, float] | None) -> bool:
    """Whether an evaluation's ``score`` beats ``best``: higher greedy success, then higher
    return; an equal one does not (the earliest best is kept)."""
    return best is None or score > best
