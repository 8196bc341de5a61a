"""One run as it trains: its parts (``Run``), where it stands (``Position``), where it
reports (``Log``), and what every training driver does the same way: start or restore it,
evaluate and log, checkpoint, finish (hdreprel.runs.loop steps the project's agents;
hdreprel.runs.library lets a library's own loop train its adapters)."""

from __future__ import annotations

import pickle
import random
from collections import deque
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import gymnasium
import numpy as np
import torch

from hdreprel.config import TrainConfig
from hdreprel.declarations import load_declaration
from hdreprel.envs.presets import action_names
from hdreprel.knowledge import load_domain
from hdreprel.learning.dqn import configure_torch
from hdreprel.runs.build import Agent, build_agent, make_env, seed_everything
from hdreprel.runs.dynamics import DynamicsWatch, NoWatch, Watch
from hdreprel.runs.evaluate import EvalResult, evaluate
from hdreprel.runs.folder import METRIC_COLUMNS, RunFolder
from hdreprel.runs.log import ProgressLine, TensorBoard, Timers, plot_learning_curve


@dataclass
class Run:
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
    watch: Watch
    """the watch on the environment's dynamics (NoWatch: none)"""
    timers: Timers = field(default_factory=Timers)


@dataclass
class Position:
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
class Log:
    """Where the loop reports: the learning curve, TensorBoard, the progress line (over the
    last 20 training episodes) and its record in progress.jsonl, and the best evaluation so
    far (its (success, return))."""

    board: TensorBoard
    bar: ProgressLine
    title: str
    best: tuple[float, float] | None
    window: deque[tuple[float, bool]]


def build_run(config: TrainConfig, out: Path) -> Run:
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
    folder = RunFolder(out)
    watch: Watch = NoWatch()
    if config.run.watch_dynamics:
        domain = agent.domain or load_domain(config.run.domain)
        names = action_names(load_declaration(config.run.domain), env)
        watch = DynamicsWatch(domain, folder, config.run.seed, names)
    return Run(config, folder, agent, env, eval_envs, rng, columns + watch.columns, watch)


def start(run: Run, create: bool) -> Position:
    """Step 0 of a new run (``create``: its folder made and its config written first); the
    driver resets the training episode."""
    if create:
        run.folder.create(run.config)
    losses: dict[str, list[float]] = {n: [] for n in run.agent.loss_names}
    return Position(None, {}, 0, 0, 0, 0.0, 0, [], losses, [])


def restore(run: Run, checkpoint: dict[str, Any]) -> Position:
    """Where ``checkpoint`` (a ``latest.pt``) left the run: the agent, the environment and the
    generators as they were; metrics.csv cut back to its step, config.json written again."""
    run.agent.load_state_dict(checkpoint["agent"])
    run.env = pickle.loads(checkpoint["env"])
    run.rng.bit_generator.state = checkpoint["rng"]["numpy"]
    random.setstate(checkpoint["rng"]["python"])
    torch.set_rng_state(checkpoint["rng"]["torch"])
    # the seconds spent before the checkpoint, so that summary.json counts the whole run
    run.timers.seconds = dict(checkpoint["seconds"])
    run.watch.load_state_dict(checkpoint.get("dynamics"))  # none before the watch existed
    step = checkpoint["step"]
    rows = [r for r in run.folder.metric_rows() if int(r["step"]) <= step]
    run.folder.write_metrics(rows, run.columns)
    run.folder.write_config(run.config)
    return Position(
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


def open_log(run: Run, at: Position, progress: bool) -> Log:
    """The reports of a run that stands at ``at`` (``progress``: a progress line on stderr)."""
    r = run.config.run
    return Log(
        TensorBoard(run.folder.path / "tb"),
        ProgressLine(r.steps, progress, file=run.folder.progress_file),
        f"{r.agent} on {r.domain} task {r.task}, seed {r.seed}",
        max(map(_score, at.rows), default=None),
        deque(at.recent[-20:], maxlen=20),
    )


def evaluate_and_log(run: Run, at: Position, log: Log, epsilon: float | None = None) -> EvalResult:
    """Evaluate the greedy policy; its metrics row joins metrics.csv (with what training did
    since the last one), a better one than all before keeps its networks as best.pt, and the
    learning curve and TensorBoard follow."""
    config, agent = run.config, run.agent
    with run.timers.time("eval"):
        result = evaluate(agent, run.eval_envs, mask_noops=config.masks_actions)
    epsilon = config.agent.epsilon(at.step) if epsilon is None else epsilon
    at.rows.append({k: _format(v) for k, v in _metrics_row(run, at, result, epsilon).items()})
    run.folder.write_metrics(at.rows, run.columns)
    run.watch.write()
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
            "train/epsilon": epsilon,
            **{f"time/{k}": v for k, v in run.timers.seconds.items()},
        },
    )
    return result


def _metrics_row(run: Run, at: Position, result: EvalResult, epsilon: float) -> dict[str, Any]:
    """The metrics row of evaluation ``result`` at ``at``, exploring at ``epsilon``; the
    training episodes and losses it sums up are cleared, for the next row to sum up what
    comes after."""
    agent, recent = run.agent, at.recent
    row: dict[str, Any] = {
        "step": at.step,
        "episodes": at.episodes,
        "eval_return": result.mean_return,
        "eval_success": result.success_rate,
        "eval_length": result.mean_length,
        "train_return": float(np.mean([r for r, _ in recent])) if recent else "",
        "train_success": float(np.mean([s for _, s in recent])) if recent else "",
        "epsilon": epsilon,
        "updates": at.updates,
        "replans": "" if agent.replans is None else agent.replans,
    }
    for name in agent.loss_names:
        row[f"loss_{name}"] = float(np.mean(at.losses[name])) if at.losses[name] else ""
        at.losses[name] = []
    if agent.grounder is not None:
        error = agent.grounder.error_rate()
        row["grounding_error"] = "" if error is None else error
    row.update(run.watch.row())
    recent.clear()
    return row


def checkpoint(run: Run, at: Position) -> None:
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
            "dynamics": run.watch.state_dict(),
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


def finish(run: Run, at: Position, log: Log, last: EvalResult) -> None:
    """The run has trained all its steps: summary.json says so, with its last evaluation."""
    run.watch.write()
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
