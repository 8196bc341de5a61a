"""The learners, and HDRePReL's pool of them, one per lifted option.

A *learner* is one double DQN (hdreprel.learning.dqn.DoubleDQN: the networks and the update)
with its replay buffer, its n-step window and its share of the update budget: the baseline
has one, HDRePReL one per lifted option (``pick/1``), made when a grounding first runs."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
import numpy.typing as npt

from hdreprel.agents.controller import ActionScorer, Image, Observation, Vector
from hdreprel.agents.inputs import AbstractionInputs
from hdreprel.agents.options import LiftedOption
from hdreprel.config import TrainConfig
from hdreprel.errors import CheckpointError
from hdreprel.knowledge import Option
from hdreprel.learning.dqn import DoubleDQN, Mask, masked_argmax, size_mismatch
from hdreprel.learning.replay import ReplayBuffer


def greedy_actions(
    scorer: ActionScorer,
    images: list[Image | None],
    vectors: list[Vector],
    masks: list[Mask | None] | None = None,
) -> npt.NDArray[np.int64]:
    """The greedy actions of one network for a batch of inputs (one forward pass), each
    among the actions its mask allows (see ``masked_argmax``)."""
    return masked_argmax(scorer.action_scores(images, vectors), masks)


@dataclass
class Learner:
    """One double DQN with its replay buffer, its n-step window (``dqn.config.n_step`` steps),
    and its share of the update budget."""

    dqn: DoubleDQN
    buffer: ReplayBuffer
    uses_image: bool
    new_transitions: int = 0
    update_credit: float = 0.0
    window: list[tuple[Image | None, Vector, int, float]] = field(default_factory=list)

    @classmethod
    def build(
        cls,
        config: TrainConfig,
        dqn: DoubleDQN,
        image_shape: tuple[int, int, int] | None,
        vector_dim: int,
    ) -> Learner:
        """A learner of ``dqn`` with an empty buffer of the run's size, which keeps the next
        states' action masks where the targets use them (``AgentConfig.target_masks``)."""
        n_actions = dqn.n_actions if config.agent.target_masks else None
        buffer = ReplayBuffer(
            config.learner.buffer_size, image_shape, vector_dim, n_actions=n_actions
        )
        return cls(dqn, buffer, image_shape is not None)

    def store(
        self,
        image: Image | None,
        vector: Vector,
        action: int,
        reward: float,
        next_image: Image | None,
        next_vector: Vector,
        terminal: bool,
        ends: bool,
        next_mask: Mask | None = None,
    ) -> None:
        """Add one step of this learner's trajectory. Steps become n-step transitions (reward
        the discounted sum over up to n steps, bootstrapped by gamma**k): a full window
        yields its oldest step; a trajectory that ends (``terminal``, or cut off: ``ends``)
        yields all of them. Only these count towards the update budget; other experience
        goes straight to ``buffer``. ``next_mask``: the next state's action mask."""
        self.window.append((image, vector, action, reward))
        gamma = self.dqn.config.gamma
        next_state = (next_image, next_vector, next_mask)
        if terminal or ends:
            while self.window:
                self._emit(gamma, next_state, terminal)
        elif len(self.window) == self.dqn.config.n_step:
            self._emit(gamma, next_state, False)

    def _emit(
        self,
        gamma: float,
        next_state: tuple[Image | None, Vector, Mask | None],
        terminal: bool,
    ) -> None:
        image, vector, action, _ = self.window[0]
        next_image, next_vector, next_mask = next_state
        ret = sum(gamma**i * r for i, (_, _, _, r) in enumerate(self.window))
        self.buffer.add(
            image,
            vector,
            action,
            ret,
            next_image,
            next_vector,
            terminal,
            steps=len(self.window),
            next_mask=next_mask,
        )
        self.window.pop(0)
        self.new_transitions += 1

    def train(self, updates_per_step: float, rng: np.random.Generator) -> list[float]:
        """A training phase: ``updates_per_step`` updates per transition stored since the last
        one (the fractions carried over), once the buffer holds a batch."""
        config = self.dqn.config
        self.update_credit += updates_per_step * self.new_transitions
        self.new_transitions = 0
        if len(self.buffer) < config.batch_size:
            return []
        n = int(self.update_credit)
        self.update_credit -= n
        bound = self.buffer.return_bound() if config.bound_targets else None
        return [
            self.dqn.update(self.buffer.sample(config.batch_size, rng), bound) for _ in range(n)
        ]

    def state_dict(self) -> dict[str, Any]:
        return {
            "dqn": self.dqn.state_dict(),
            "buffer": self.buffer.state_dict(),
            "new_transitions": self.new_transitions,
            "update_credit": self.update_credit,
            "window": list(self.window),
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.dqn.load_state_dict(state["dqn"])
        self.buffer.load_state_dict(state["buffer"])
        self.new_transitions = int(state["new_transitions"])
        self.update_credit = float(state["update_credit"])
        self.window = list(state["window"])


@dataclass
class OptionLearners:
    """One learner per lifted option, made when one of its groundings first needs it (its
    input shape comes from the closure and the observation declaration: ``inputs``; its
    output, one Q-value per action, from the environment: ``n_actions``)."""

    config: TrainConfig
    inputs: AbstractionInputs
    image_shape: tuple[int, int, int]
    n_actions: int
    learners: dict[str, Learner] = field(default_factory=dict)
    groundings: dict[str, Option] = field(default_factory=dict)
    """the option each learner was first made for"""
    untrained: set[str] = field(default_factory=set)
    """Lifted options that started without networks although others were given (a
    checkpoint from a run in which they never ran)."""
    _transfer: dict[str, dict[str, Any]] = field(default_factory=dict)

    def learner(self, option: Option) -> Learner:
        """The learner of ``option``'s lifted option."""
        lifted = option.lifted
        if lifted not in self.learners:
            spec = self.inputs.spec(option)
            image = self.image_shape if spec.uses_image else None
            dqn = DoubleDQN(self.config.learner, image, spec.vector_dim, self.n_actions)
            if lifted in self._transfer:
                _load_fitting(dqn, lifted, self._transfer[lifted])
            elif self._transfer:
                self.untrained.add(lifted)
            self.learners[lifted] = Learner.build(self.config, dqn, image, spec.vector_dim)
            self.groundings[lifted] = option
        return self.learners[lifted]

    def abstract_state(
        self, option: Option, obs: Observation, latent: Vector
    ) -> tuple[Image | None, Vector]:
        """``option``'s view of an observation whose latent vector is ``latent``: the image if
        its input has it (``InputSpec.uses_image``), and its vector
        (``AbstractionInputs.select``)."""
        image = obs["image"] if self.learner(option).uses_image else None
        return image, self.inputs.select(option, obs["objects"], latent)

    def train(self, rng: np.random.Generator) -> dict[str, list[float]]:
        """Each learner's share of the updates, in the order of their ``name/arity`` keys;
        the losses by the lifted option's name (its loss column)."""
        return {
            LiftedOption.of(self.groundings[lifted]).name: learner.train(
                self.config.run.updates_per_step, rng
            )
            for lifted, learner in sorted(self.learners.items())
        }

    def state_dict(self) -> dict[str, Any]:
        return {
            "learners": {k: v.state_dict() for k, v in self.learners.items()},
            "groundings": {k: (o.name, o.args) for k, o in self.groundings.items()},
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        for lifted, learner_state in state["learners"].items():
            name, args = state["groundings"][lifted]
            self.learner(Option(name, tuple(args))).load_state_dict(learner_state)

    def network_states(self) -> dict[str, dict[str, Any]]:
        return {k: v.dqn.network_state() for k, v in self.learners.items()}

    def transfer_from(self, networks: dict[str, dict[str, Any]]) -> None:
        """Start each lifted option's network from ``networks`` (fresh buffers)."""
        self._transfer = networks
        for lifted, learner in self.learners.items():
            if lifted in self._transfer:
                learner.dqn.load_networks_from(self._transfer[lifted])


def _load_fitting(dqn: DoubleDQN, lifted: str, networks: dict[str, Any]) -> None:
    """Start ``dqn`` from the transferred ``networks`` of ``lifted``; a CheckpointError where
    they have other shapes (an input of the whole observation, ``abstraction`` full, grows
    with the objects, as the baseline's does)."""
    try:
        dqn.load_networks_from(networks)
    except RuntimeError as e:
        raise CheckpointError(
            f"the networks of {lifted} do not fit this environment's input ({size_mismatch(e)})"
        ) from e
