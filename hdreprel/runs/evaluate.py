"""Greedy evaluation: the policy of every option, without exploration, on fixed seeds.

``GreedyEpisode`` steps one greedy episode; evaluation runs many in lockstep, and
``hdreprel explain`` (hdreprel.watch.explain) and ``hdreprel probe`` (hdreprel.watch.probe)
step theirs with it, so all three run the episode the same way."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import gymnasium
import numpy as np

from hdreprel.agents import Agent, Controller, Step, greedy_actions
from hdreprel.agents.executor import OptionStep
from hdreprel.config import EVAL_SEED_BASE
from hdreprel.learning.dqn import Mask


@dataclass(frozen=True)
class EvalResult:
    """Greedy evaluation on fixed seeds: environment return, success, length."""

    episodes: int
    mean_return: float
    success_rate: float
    mean_length: float
    no_plan: int = 0
    """Episodes the planner gave up on (no plan, or it timed out): failures, counted apart."""

    def to_json(self) -> dict[str, float]:
        return {
            "episodes": self.episodes,
            "mean_return": self.mean_return,
            "success_rate": self.success_rate,
            "mean_length": self.mean_length,
            "no_plan": self.no_plan,
        }


def evaluate(
    agent: Agent,
    envs: list[gymnasium.Env[Any, Any]],
    seed_base: int = EVAL_SEED_BASE,
    mask_noops: bool = False,
) -> EvalResult:
    """Run the greedy policy for one episode in each of ``envs``, on seeds ``seed_base + i``
    (``mask_noops``: each action among those ``info["action_mask"]`` allows).

    The episodes run in lockstep, so each step is one forward pass per network for all of
    them; the environment's return is counted (never t_R). An episode the planner gives up on
    counts as a failure.
    """
    controllers = [agent.greedy() for _ in envs]
    episodes = [
        GreedyEpisode.start(env, controller, seed_base + i, mask_noops)
        for i, (env, controller) in enumerate(zip(envs, controllers, strict=True))
    ]
    active = [e for e in episodes if not e.controller.gave_up]
    while active:
        inputs = [e.controller.policy_input(e.obs) for e in active]
        by_network: dict[int, list[int]] = {}  # the active episodes each network acts in
        for k, (dqn, _, _) in enumerate(inputs):
            by_network.setdefault(id(dqn), []).append(k)
        for members in by_network.values():
            dqn = inputs[members[0]][0]
            images = [inputs[k][1] for k in members]
            vectors = [inputs[k][2] for k in members]
            actions = greedy_actions(dqn, images, vectors, [active[k].mask for k in members])
            for k, action in zip(members, actions, strict=True):
                active[k].step(int(action))
        active = [e for e in active if e.running]
    return EvalResult(
        len(envs),
        float(np.mean([e.episode_return for e in episodes])),
        float(np.mean([e.success for e in episodes])),
        float(np.mean([e.length for e in episodes])),
        sum(e.controller.gave_up and not e.success for e in episodes),
    )


@dataclass
class GreedyEpisode:
    """One greedy episode: its environment, its policy, where it stands (``obs`` and
    ``info`` of the current state, the mask its action keeps to) and what it earned.

    The caller chooses each action (evaluation: a batch's greedy action; the probe: its
    shortest-path oracle's) and ``step`` takes it."""

    env: gymnasium.Env[Any, Any]
    controller: Controller
    obs: Any
    info: dict[str, Any]
    mask: Mask | None
    mask_noops: bool
    episode_return: float = 0.0
    length: int = 0
    success: bool = False
    running: bool = True

    @classmethod
    def start(
        cls, env: gymnasium.Env[Any, Any], controller: Controller, seed: int, mask_noops: bool
    ) -> GreedyEpisode:
        """Reset ``env`` on ``seed`` and ``controller`` at its first state (``mask_noops``:
        the actions keep to ``info["action_mask"]``)."""
        obs, info = env.reset(seed=seed)
        controller.reset(obs, info)
        return cls(env, controller, obs, info, action_mask(info, mask_noops), mask_noops)

    def step(self, action: int) -> tuple[Step, OptionStep | None]:
        """Take ``action``; the episode runs on unless it ended or the planner gave up. The
        step, and what it meant for the running option (``Controller.observe``)."""
        next_obs, reward, terminated, truncated, info = self.env.step(action)
        step = Step(self.obs, action, float(reward), next_obs, info, terminated, truncated)
        outcome = self.controller.observe(step)
        self.obs, self.info = next_obs, info
        self.mask = action_mask(info, self.mask_noops)
        self.episode_return += float(reward)
        self.length += 1
        self.success = self.success or bool(terminated)
        self.running = not (terminated or truncated or self.controller.gave_up)
        return step, outcome


def action_mask(info: dict[str, Any], wanted: bool) -> Mask | None:
    """The environment's ``info["action_mask"]`` where masking is ``wanted`` (None if it
    gives none)."""
    mask: Mask | None = info.get("action_mask") if wanted else None
    return mask
