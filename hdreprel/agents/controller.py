"""What the training loop and evaluation talk to: one environment step as a value, and the
interface of whatever drives an episode."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np
import numpy.typing as npt

from hdreprel.learning.dqn import DoubleDQN, Mask

Observation = dict[str, npt.NDArray[np.float32]]
Image = npt.NDArray[np.float32]
Vector = npt.NDArray[np.float32]


@dataclass(frozen=True)
class Step:
    """One environment step: the observation it started from, the action, and what
    ``env.step`` returned (``info`` is the next state's: its facts, its action mask)."""

    obs: Observation
    action: int
    reward: float
    next_obs: Observation
    info: dict[str, Any]
    terminated: bool
    truncated: bool

    @property
    def next_mask(self) -> Mask | None:
        """The next state's action mask (None where the environment gives none)."""
        mask: Mask | None = self.info.get("action_mask")
        return mask


class Controller(Protocol):
    """Whatever drives one episode: the training agent, or a greedy copy for evaluation."""

    def reset(self, obs: Observation, info: dict[str, Any]) -> None: ...

    def act(
        self,
        obs: Observation,
        epsilon: float,
        rng: np.random.Generator,
        mask: Mask | None = None,
    ) -> int:
        """An epsilon-greedy action; the greedy one among those ``mask`` allows."""
        ...

    def policy_input(self, obs: Observation) -> tuple[DoubleDQN, Image | None, Vector]:
        """The learner that acts now and its input, so evaluation can batch many episodes."""
        ...

    def observe(self, step: Step) -> None:
        """Account for the step the last ``act`` chose."""
        ...

    @property
    def gave_up(self) -> bool:
        """No plan reaches the goal from here: the episode should end."""
        ...


class GreedyPolicy:
    """A policy that acts as ``policy_input`` says: that learner, on that input."""

    def policy_input(self, obs: Observation) -> tuple[DoubleDQN, Image | None, Vector]:
        raise NotImplementedError

    def act(
        self,
        obs: Observation,
        epsilon: float,
        rng: np.random.Generator,
        mask: Mask | None = None,
    ) -> int:
        dqn, image, vector = self.policy_input(obs)
        return dqn.act(image, vector, epsilon, rng, mask)
