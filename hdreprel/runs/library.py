"""Training an agent whose library runs its own loop: Stable-Baselines3's ``learn`` trains
an sb3-* agent (hdreprel.agents.sb3), and a callback gives the run what every run has.

The callback sees each environment step SB3 takes, and hands it to the run's watch on the
dynamics (hdreprel.runs.dynamics) but for the first step of each episode: SB3's vectorised
environment resets itself and keeps the reset's info from the callback. At every
``eval_every`` steps it runs the package's one greedy evaluation (hdreprel.runs.evaluate)
and logs its metrics row, as the project's own loop does; the training columns come from
SB3's steps (episodes, their return and success, SB3's exploration rate and update count,
the losses it logs). Checkpoints are written where SB3's state is whole, at the start of a
rollout (every step so far stored and trained on): the first one at or after each
checkpoint step, and there a signal stops the run (within one rollout: DQN's
``collect_steps``, PPO's ``n_steps``), so ``--resume`` continues it as if it had never
stopped. The run ends at exactly its last step, with a final evaluation and checkpoint
mid-rollout: extending a finished run (``--resume --steps N``) starts SB3's next rollout
there (PPO's steps of the cut rollout are not trained on).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import numpy as np
from stable_baselines3 import DQN
from stable_baselines3.common.callbacks import BaseCallback

from hdreprel.agents.sb3 import SB3Agent
from hdreprel.errors import TrainingDiverged, TrainingInterrupted
from hdreprel.runs.evaluate import EvalResult
from hdreprel.runs.folder import FIRST_CHECKPOINT
from hdreprel.runs.session import Log, Position, Run, checkpoint, evaluate_and_log, finish


def library_loop(run: Run, at: Position, log: Log, stopped: Callable[[], int | None]) -> EvalResult:
    """Train ``run``'s SB3 agent from ``at`` to the config's steps with SB3's ``learn``;
    returns the last evaluation (the contract of hdreprel.runs.loop's drivers)."""
    agent = run.agent
    assert isinstance(agent, SB3Agent)
    steps = run.config.run.steps
    model = agent.model
    hooks = _Hooks(run, agent, at, log, stopped)
    if at.step == 0:
        hooks.last = evaluate_and_log(run, at, log, hooks.epsilon())
    else:  # restored: SB3 trains on in the run's environment, from where the run stood
        agent.attach(run.env)
        model._last_obs = at.obs
        if isinstance(model, DQN):
            model._last_original_obs = at.obs
        model._last_episode_starts = np.array([at.episode_length == 0])
    log.bar.start(at.step)
    with run.timers.time("learn"):  # SB3's collecting and updates, and the evaluations
        # no log_interval: SB3 dumps (and clears) its logged losses before they are read
        model.learn(
            steps - at.step,
            callback=hooks,
            reset_num_timesteps=at.step == 0,
            log_interval=None,  # type: ignore[arg-type]
        )
    hooks.take_losses()
    log.bar.update(at.step, hooks.epsilon(), log.window, force=True)
    checkpoint(run, at)
    finish(run, at, log, hooks.last)
    return hooks.last


class _Hooks(BaseCallback):
    """What SB3's loop calls: after each step (``_on_step``) and at each rollout's start
    (``_on_rollout_start``)."""

    def __init__(
        self, run: Run, agent: SB3Agent, at: Position, log: Log, stopped: Callable[[], int | None]
    ) -> None:
        super().__init__()
        self.run, self.agent, self.at, self.log, self.stopped = run, agent, at, log, stopped
        self.last = EvalResult(0, math.nan, math.nan, math.nan)
        self.signum: int | None = None
        self.updates_seen = agent.model._n_updates
        self.next_checkpoint = self._checkpoint_after(at.step)
        self.before: dict[str, Any] | None = at.info if at.step else None
        """the info before the step SB3 takes next, for the watch on the dynamics"""

    def epsilon(self) -> float:
        """SB3's exploration rate at the run's step (DQN's ε, from its schedule over the
        run's steps; NaN for PPO, which explores by sampling)."""
        model = self.agent.model
        if not isinstance(model, DQN):
            return math.nan
        return float(model.exploration_schedule(1.0 - self.at.step / self.run.config.run.steps))

    def _on_step(self) -> bool:
        at, run, log = self.at, self.run, self.log
        reward, done = float(self.locals["rewards"][0]), bool(self.locals["dones"][0])
        info: dict[str, Any] = self.locals["infos"][0]
        at.step = self.agent.model.num_timesteps
        if self.before is not None:  # None: SB3 reset the episode, and kept its first info
            action = int(np.asarray(self.locals["actions"]).reshape(-1)[0])
            run.watch.step(self.before, info, action, None, done, at.step)
        self.before = None if done else info
        at.obs, at.info = self.locals["new_obs"], info
        at.episode_return += reward
        at.episode_length += 1
        if done:  # SB3's VecEnv marks a time limit's end in the info
            at.episodes += 1
            at.recent.append((at.episode_return, not info.get("TimeLimit.truncated", False)))
            log.window.append(at.recent[-1])
            at.episode_return, at.episode_length = 0.0, 0
        config = run.config.run
        if at.step % config.eval_every == 0 or at.step == config.steps:
            self.take_losses()
            self.last = evaluate_and_log(run, at, log, self.epsilon())
        log.bar.update(at.step, self.epsilon(), log.window)
        if self.signum is None:
            self.signum = self.stopped()
        return at.step < config.steps

    def _on_rollout_start(self) -> None:
        at = self.at
        self.take_losses()
        if self.signum is not None and at.step < self.run.config.run.steps:
            checkpoint(self.run, at)
            self.log.board.close()
            raise TrainingInterrupted(self.signum, at.step, self.run.folder.latest)
        if at.step >= self.next_checkpoint:
            checkpoint(self.run, at)
            self.next_checkpoint = self._checkpoint_after(at.step)

    def take_losses(self) -> None:
        """The losses SB3 logged since the last look, if it trained since; a loss that is
        not finite fails the run (TrainingDiverged, summary.json says so)."""
        model, at = self.agent.model, self.at
        if model._n_updates == self.updates_seen:
            return
        at.updates += model._n_updates - self.updates_seen
        self.updates_seen = model._n_updates
        for name, value in self.agent.losses().items():
            if not math.isfinite(value):
                error = TrainingDiverged(name, at.step, self.run.folder.latest)
                self.run.folder.finish({"status": "failed", "reason": str(error), "step": at.step})
                self.log.board.close()
                raise error
            at.losses[name].append(value)

    def _checkpoint_after(self, step: int) -> int:
        """The first checkpoint step after ``step``: FIRST_CHECKPOINT, then each multiple of
        ``checkpoint_every``."""
        every = self.run.config.run.checkpoint_every
        if step < FIRST_CHECKPOINT:
            return min(FIRST_CHECKPOINT, every)
        return (step // every + 1) * every
