"""The paper's baseline: one learner (a double DQN and its replay buffer) on the image and
the whole object vector."""

from __future__ import annotations

from collections.abc import Iterable
from typing import Any

import numpy as np

from hdreprel.agents.controller import Observation, PolicyInput, Step, Vector
from hdreprel.agents.executor import OptionStep
from hdreprel.agents.latents import Latents, latents_for
from hdreprel.agents.learners import Learner
from hdreprel.agents.options import LiftedOption
from hdreprel.agents.readback import InputReading, baseline_latent
from hdreprel.config import TrainConfig
from hdreprel.knowledge import Option
from hdreprel.learning.dqn import DoubleDQN, Mask
from hdreprel.learning.grounding import GROUNDING, LatentGrounder


def joined(latent: Vector, obs: Observation) -> Vector:
    """The baseline's vector: the latent vector (empty without a grounding network), then
    the objects."""
    return np.concatenate((latent, obs["objects"]))


class GreedyDQN:
    """The baseline's greedy policy (a ``Controller``): acts with the network, stores
    nothing, follows no plan."""

    gave_up = False
    plan: tuple[Option, ...] = ()
    running = None
    replans = None  # no planner

    def __init__(self, dqn: DoubleDQN, latents: Latents) -> None:
        self.dqn = dqn
        self.latents = latents

    @property
    def grounder(self) -> LatentGrounder | None:
        return self.latents.grounder

    def reset(self, obs: Observation, info: dict[str, Any]) -> None:
        pass

    def policy_input(self, obs: Observation) -> PolicyInput:
        return self.dqn, obs["image"], joined(self.latents.read(obs), obs)

    def observe(self, step: Step) -> OptionStep | None:
        return None

    def read_input(self, vector: Vector, facts: Iterable[str]) -> InputReading:
        """No structured literals (its objects are not an option's); the latent front."""
        return (), baseline_latent(self.grounder, vector, facts)


class DQNAgent(GreedyDQN):
    """The paper's baseline (an ``Agent``): one learner whose double DQN reads the CNN
    embedding of the image joined with the whole object vector, the same network sizes, the
    environment's reward. It acts as its greedy policy does (with epsilon) and also stores
    what it sees. With a grounding network, the vector starts with the whole latent vector
    (true values when stored, the network's reading when acting)."""

    domain = None  # no planner: no plans, no lifted options
    lifted_options: tuple[LiftedOption, ...] = ()
    untrained: frozenset[str] = frozenset()

    def __init__(
        self,
        config: TrainConfig,
        image_shape: tuple[int, int, int],
        vector_dim: int,
        n_actions: int,
        grounder: LatentGrounder | None = None,
    ) -> None:
        self.config = config
        latents = latents_for(grounder, config.agent.grounding_every)
        dim = vector_dim + latents.dim
        dqn = DoubleDQN(config.learner, image_shape, dim, n_actions)
        super().__init__(dqn, latents)
        self.learner = Learner.build(config, dqn, image_shape, dim)

    @property
    def loss_names(self) -> tuple[str, ...]:
        return ("q", *self.latents.loss_names)

    def reset(self, obs: Observation, info: dict[str, Any]) -> None:
        self.latents.reset(obs, info)

    def act(
        self,
        obs: Observation,
        epsilon: float,
        rng: np.random.Generator,
        mask: Mask | None = None,
    ) -> int:
        vector = joined(self.latents.read_counted(obs), obs)
        return self.dqn.act(obs["image"], vector, epsilon, rng, mask)

    def observe(self, step: Step) -> OptionStep | None:
        latent, next_latent = self.latents.observe(step)
        self.learner.store(
            step.obs["image"],
            joined(latent, step.obs),
            step.action,
            step.reward,
            step.next_obs["image"],
            joined(next_latent, step.next_obs),
            step.terminated,
            step.terminated or step.truncated,
            step.next_mask,
        )
        return None

    def train(self, rng: np.random.Generator) -> dict[str, list[float]]:
        losses = {"q": self.learner.train(self.config.run.updates_per_step, rng)}
        return {**losses, **self.latents.train(rng)}

    def greedy(self) -> GreedyDQN:
        return GreedyDQN(self.learner.dqn, self.latents)

    def state_dict(self) -> dict[str, Any]:
        return {"learners": {"q": self.learner.state_dict()}, **self.latents.state_dict()}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.learner.load_state_dict(state["learners"]["q"])
        self.latents.load_state_dict(state)

    def network_states(self) -> dict[str, dict[str, Any]]:
        return {"q": self.learner.dqn.network_state(), **self.latents.network_states()}

    def transfer_from(self, networks: dict[str, dict[str, Any]]) -> None:
        rest = dict(networks)
        self.latents.load_network(rest.pop(GROUNDING, None))
        self.learner.dqn.load_networks_from(rest["q"])
