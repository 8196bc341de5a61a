"""Building a run's pieces from its config: the environment, the agent, the seeded generators."""

from __future__ import annotations

import random
from typing import Any

import gymnasium
import numpy as np
import torch

from hdreprel.agents import Agent, DQNAgent, HDRePReLAgent, make_grounder
from hdreprel.config import SB3_AGENTS, TrainConfig
from hdreprel.declarations import DeclarationError, load_declaration
from hdreprel.envs import make_task
from hdreprel.envs.check import observation_slots
from hdreprel.errors import ConfigError
from hdreprel.knowledge import load_domain

# Agent is hdreprel.agents's protocol, named here too for the modules that build one
__all__ = ["Agent", "build_agent", "make_env", "seed_everything"]


def make_env(config: TrainConfig, **overrides: Any) -> gymnasium.Env[Any, Any]:
    """The training environment of a config (``overrides`` change its arguments)."""
    return make_task(config.run.domain, config.run.task, **overrides)


def build_agent(config: TrainConfig, env: gymnasium.Env[Any, Any]) -> Agent:
    """The agent a config asks for, shaped for ``env``'s observations and actions."""
    space = env.observation_space
    assert isinstance(space, gymnasium.spaces.Dict)
    image_space, vector_space = space["image"], space["objects"]
    assert image_space.shape is not None and vector_space.shape is not None
    image_shape = tuple(image_space.shape)
    vector_dim = int(vector_space.shape[0])
    assert isinstance(env.action_space, gymnasium.spaces.Discrete)
    n_actions = int(env.action_space.n)
    if config.run.agent in SB3_AGENTS:
        try:
            from hdreprel.agents.sb3 import SB3Agent  # SB3 is imported for its runs only
        except ModuleNotFoundError as e:
            raise ConfigError(
                "agent",
                f"config agent={config.run.agent!r} needs Stable-Baselines3, which is not "
                f"installed ({e}): pip install 'hdreprel[baselines]'",
            ) from e
        return SB3Agent(config, env)
    if config.run.agent == "dqn":
        grounder = None
        if config.agent.ground_latents:  # the baseline reads the domain file for this alone
            grounder = make_grounder(config, load_domain(config.run.domain), image_shape)  # type: ignore[arg-type]
        return DQNAgent(config, image_shape, vector_dim, n_actions, grounder)  # type: ignore[arg-type]
    domain = load_domain(config.run.domain)
    declaration = load_declaration(config.run.domain)
    goal = declaration.task(config.run.task).goal
    if goal not in domain.tasks:
        raise DeclarationError(
            declaration.file,
            f"tasks.{config.run.task}.goal",
            f"{goal!r} is not a task of {domain.file} (its tasks: {', '.join(domain.tasks)})",
        )
    slots = observation_slots(env, domain)
    return HDRePReLAgent(config, domain, goal, slots, image_shape, n_actions)  # type: ignore[arg-type]


def seed_everything(seed: int) -> np.random.Generator:
    """Seed python, numpy and torch; return the run's numpy generator (exploration, replay)."""
    random.seed(seed)
    np.random.seed(seed)
    torch.manual_seed(seed)
    return np.random.default_rng(seed)
