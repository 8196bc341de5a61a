"""Continuing a run (resume), starting one from another's networks (+T), and loading a run's
networks to evaluate or watch them."""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Any

import gymnasium

from hdreprel.config import TrainConfig
from hdreprel.declarations import Resize, load_declaration
from hdreprel.errors import CheckpointError, RunFinished
from hdreprel.learning.dqn import configure_torch, size_mismatch
from hdreprel.runs.build import Agent, build_agent, make_env
from hdreprel.runs.folder import RunFolder, refusal


def start_from(run: Path, config: TrainConfig, agent: Agent) -> None:
    """Give ``agent`` the networks of the finished run ``run`` (+T), refusing a run of another
    domain, agent or input, or networks that do not fit ``config``'s shapes."""
    source = RunFolder(run)
    try:
        theirs = source.config()
    except CheckpointError as e:
        raise CheckpointError(f"--from {run}: no run there (no config.json)") from e
    if theirs.run.domain != config.run.domain or theirs.run.agent != config.run.agent:
        raise CheckpointError(
            f"--from {run}: a {theirs.run.agent} run on {theirs.run.domain} cannot "
            f"start a {config.run.agent} run on {config.run.domain}"
        )
    their_fields, our_fields = theirs.to_json(), config.to_json()
    for name in ("ground_latents", "argument_marks", "abstraction", "hidden", "channels"):
        if their_fields[name] != our_fields[name]:
            raise CheckpointError(
                f"--from {run}: its networks were trained with {name}="
                f"{their_fields[name]}; this run has {name}={our_fields[name]}"
            )
    try:
        agent.transfer_from(source.load_checkpoint()["networks"])
    except RuntimeError as e:
        raise CheckpointError(
            f"--from {run}: its networks do not fit this config's ({size_mismatch(e)})"
        ) from e


def resumable(folder: RunFolder, config: TrainConfig) -> dict[str, Any] | None:
    """The checkpoint ``--resume`` continues from, or None to start again from step 0 (the
    run stopped before its first checkpoint). Refuses a failed run, another config, fewer
    steps than done; a finished run is left as it is unless ``config`` has more steps."""
    state, why = folder.state()
    if state in ("new", "foreign"):
        raise CheckpointError(f"--resume: {folder.path} holds no run")
    if state == "failed":
        raise CheckpointError(refusal(folder.path, state, why))
    if not folder.latest.exists():
        print(
            f"hdreprel: {folder.path} stopped before its first checkpoint: starting it again "
            "from step 0",
            file=sys.stderr,
        )
        (folder.path / "checkpoints").mkdir(exist_ok=True)
        return None
    checkpoint = folder.load_checkpoint()
    missing = sorted(CHECKPOINT_KEYS - set(checkpoint))
    if missing:
        raise CheckpointError(f"{folder.latest} is not a whole checkpoint: it lacks {missing}")
    saved = TrainConfig.from_json(checkpoint["config"])
    if saved.differences(config, ignore=("steps",)):
        raise CheckpointError(
            f"{folder.path} was trained with another config; only --steps may change on --resume"
        )
    done = int(checkpoint["step"])
    if config.run.steps < done:
        raise CheckpointError(
            f"{folder.path} has trained {done} steps; --steps {config.run.steps} would be fewer"
        )
    try:  # latest.pt holds no metrics rows: lost ones cannot be written again
        folder.evaluations(done, config.run.eval_every, final=state == "finished")
    except CheckpointError as e:
        raise CheckpointError(
            f"--resume: {e}; the run's curve up to its checkpoint at step {done} is lost, and "
            "latest.pt does not hold it: --restart trains the run again (the old folder is "
            "moved aside)"
        ) from e
    if state == "finished" and config.run.steps <= done:
        raise RunFinished(
            f"{folder.path} is finished ({why}); nothing changed (--steps N with N > {done} "
            f"extends it)"
        )
    return checkpoint


CHECKPOINT_KEYS = frozenset(
    ("config", "step", "episodes", "updates", "episode_return", "episode_length", "recent",
     "losses", "seconds", "agent", "networks", "env", "obs", "info", "rng")
)  # fmt: skip
"""What ``latest.pt`` holds (in the current format: ``hdreprel.runs.checkpoints``): everything a
resume needs."""


def load_run(
    run: Path,
    episodes: int,
    checkpoint: str = "latest",
    resize: Resize | None = None,
    **env_overrides: Any,
) -> tuple[TrainConfig, Agent, list[gymnasium.Env[Any, Any]], int]:
    """A run's config, its agent with the networks of ``checkpoint`` (``latest``, ``best``,
    ``step_<N>``), ``episodes`` evaluation environments (``resize``: with another number of
    objects, for zero-shot generalization, and the time limit of the task preset with as
    many; ``env_overrides``: other constructor arguments), and the step the networks are
    from."""
    folder = RunFolder(run)
    config = folder.config()
    # as in training: one thread, subnormals flushed (without, a 5-episode evaluation on 2
    # passengers took 52 s instead of 8 s here, the other core busy)
    configure_torch(config.run.threads)
    path = folder.checkpoint_path(checkpoint)
    if not path.exists():
        raise CheckpointError(
            f"{run} has no checkpoint {checkpoint!r}; it has "
            f"{', '.join(folder.checkpoint_names()) or 'none'}"
        )
    if resize is not None:
        env_overrides = {**load_declaration(config.run.domain).resized(resize), **env_overrides}
    envs = [make_env(config, **env_overrides) for _ in range(episodes)]
    agent = build_agent(config, envs[0])
    try:
        state = folder.load_checkpoint(path)
        agent.transfer_from(state["networks"])
    except RuntimeError as e:  # a network of another shape (the baseline's whole vector)
        raise CheckpointError(
            f"the networks of {run} do not fit this environment ({size_mismatch(e)})"
        ) from e
    return config, agent, envs, int(state["step"])
