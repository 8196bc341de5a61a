"""An agent's latent values: the grounding network's reading of the image, or none.

``AgentConfig.ground_latents`` (ours) trains a grounding network
(hdreprel.learning.grounding) on the latent facts of the training steps. Its reading of the
image (where the taxi or the Craftworld agent is) joins the inputs of the options whose
closure has the ``img:`` literal (with ``AgentConfig.abstraction`` full, of every option, all
of it, as each gets the image: hdreprel.agents.inputs.WholeObservation), and the front of the
baseline's vector; stored transitions
hold the true values, acting reads the image. Which of the two parts below an agent has is
chosen once, when it is built (``latents_for``): ``GroundedLatents`` with a network,
``NoLatents`` (an empty latent vector) without, so the agents never ask which they have.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, ClassVar, Protocol

import numpy as np

from hdreprel.agents.controller import Observation, Step, Vector
from hdreprel.config import TrainConfig
from hdreprel.knowledge import Domain
from hdreprel.learning.grounding import GROUNDING, LatentGrounder


def _empty() -> Vector:
    return np.zeros(0, dtype=np.float32)


class Latents(Protocol):
    """The latent values of an agent's inputs during training and acting."""

    @property
    def grounder(self) -> LatentGrounder | None:
        """The grounding network, if any."""
        ...

    @property
    def dim(self) -> int:
        """Entries of the latent vector."""
        ...

    @property
    def truth(self) -> Vector:
        """The true latent vector of the training episode's current state."""
        ...

    @property
    def loss_names(self) -> tuple[str, ...]: ...

    def reset(self, obs: Observation, info: dict[str, Any]) -> None: ...

    def read(self, obs: Observation) -> Vector:
        """The latent vector read off the image (acting, evaluation)."""
        ...

    def read_counted(self, obs: Observation) -> Vector:
        """The same, a misread counted against ``truth`` (acting in training)."""
        ...

    def observe(self, step: Step) -> tuple[Vector, Vector]:
        """The true latent vectors before and after a training step."""
        ...

    def train(self, rng: np.random.Generator) -> dict[str, list[float]]:
        """A training phase's updates, their losses by name."""
        ...

    def state_dict(self) -> dict[str, Any]:
        """What a checkpoint keeps (under the agent's key ``grounding``)."""
        ...

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Restore from the agent's whole checkpoint state."""
        ...

    def network_states(self) -> dict[str, dict[str, Any]]:
        """The network, by name, for a transfer (+T)."""
        ...

    def load_network(self, state: dict[str, Any] | None) -> None:
        """Start from a transferred network (None: the source had none)."""
        ...


class NoLatents:
    """No grounding network (switched off, or a domain that declares no latent_field/1):
    the latent vector is empty."""

    grounder = None
    dim = 0
    loss_names: tuple[str, ...] = ()

    @property
    def truth(self) -> Vector:
        return _empty()

    def reset(self, obs: Observation, info: dict[str, Any]) -> None:
        pass

    def read(self, obs: Observation) -> Vector:
        return _empty()

    def read_counted(self, obs: Observation) -> Vector:
        return _empty()

    def observe(self, step: Step) -> tuple[Vector, Vector]:
        return _empty(), _empty()

    def train(self, rng: np.random.Generator) -> dict[str, list[float]]:
        return {}

    def state_dict(self) -> dict[str, Any]:
        return {"grounding": None}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        pass

    def network_states(self) -> dict[str, dict[str, Any]]:
        return {}

    def load_network(self, state: dict[str, Any] | None) -> None:
        pass


@dataclass
class GroundedLatents:
    """An agent's grounding network during training: the true latent vector of the current
    state, the examples it collects, and its share of the training phases (one update per
    ``every`` environment steps)."""

    grounder: LatentGrounder
    every: int
    truth: Vector = field(default_factory=_empty)
    steps: int = 0
    loss_names: ClassVar[tuple[str, ...]] = (GROUNDING,)

    @property
    def dim(self) -> int:
        return self.grounder.dim

    def reset(self, obs: Observation, info: dict[str, Any]) -> None:
        classes = self.grounder.classes(info["facts"])
        self.truth = self.grounder.encode(classes[None])[0]
        self.grounder.add(obs["image"], classes)

    def read(self, obs: Observation) -> Vector:
        return self.grounder.read_one(obs["image"])

    def read_counted(self, obs: Observation) -> Vector:
        return self.grounder.read_one(obs["image"], self.truth)

    def observe(self, step: Step) -> tuple[Vector, Vector]:
        before = self.truth
        self.reset(step.next_obs, step.info)
        self.steps += 1
        return before, self.truth

    def train(self, rng: np.random.Generator) -> dict[str, list[float]]:
        n, self.steps = divmod(self.steps, self.every)
        losses = [self.grounder.update(rng) for _ in range(n)]
        return {GROUNDING: [x for x in losses if x is not None]}

    def state_dict(self) -> dict[str, Any]:
        state = {"grounder": self.grounder.state_dict(), "truth": self.truth, "steps": self.steps}
        return {"grounding": state}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        grounding = state["grounding"]
        self.grounder.load_state_dict(grounding["grounder"])
        self.truth = grounding["truth"]
        self.steps = int(grounding["steps"])

    def network_states(self) -> dict[str, dict[str, Any]]:
        return {GROUNDING: self.grounder.network_state()}

    def load_network(self, state: dict[str, Any] | None) -> None:
        if state is not None:
            self.grounder.load_network(state)


def make_grounder(
    config: TrainConfig, domain: Domain | None, image_shape: tuple[int, int, int]
) -> LatentGrounder | None:
    """The grounding network a config asks for, or None (switched off, or a domain that
    declares no latent_field/1)."""
    if not config.agent.ground_latents or domain is None or not domain.latent_layout().fields:
        return None
    return LatentGrounder(
        domain.latent_layout(),
        image_shape,
        lr=config.agent.grounding_lr,
        batch_size=config.learner.batch_size,
        capacity=config.learner.buffer_size,
    )


def latents_for(grounder: LatentGrounder | None, every: int) -> Latents:
    """The latent part of an agent with ``grounder`` (updated once per ``every`` steps)."""
    return NoLatents() if grounder is None else GroundedLatents(grounder, every)
