"""What the training loop and evaluation talk to: one environment step as a value, and the
interface of the greedy policy that drives an evaluation episode."""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np
import numpy.typing as npt
import torch

from hdreprel.agents.executor import OptionStep
from hdreprel.agents.readback import InputReading
from hdreprel.knowledge import Option
from hdreprel.learning.dqn import Mask

Observation = dict[str, npt.NDArray[np.float32]]
Image = npt.NDArray[np.float32]
Vector = npt.NDArray[np.float32]


class ActionScorer(Protocol):
    """A network that acts greedily: the highest of its action scores (a learner's double
    DQN: its Q-values; an SB3 policy: hdreprel.agents.sb3.SB3Scores)."""

    @property
    def score_name(self) -> str:
        """What the scores are, as ``hdreprel explain`` names them (``Q-values``)."""
        ...

    def action_scores(self, images: list[Image | None], vectors: list[Vector]) -> torch.Tensor:
        """The scores ``(B, actions)`` of a batch of inputs, in one forward pass."""
        ...


PolicyInput = tuple[ActionScorer, Image | None, Vector]
"""The network that acts and its input: the image (None where the network sees none) and the
vector."""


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
    """The greedy policy of an agent, driving one episode (``Agent.greedy``): evaluation,
    ``hdreprel explain`` and ``hdreprel probe`` step it (hdreprel.runs.evaluate.GreedyEpisode).

    It shares the agent's networks and keeps its own episode state (HDRePReL: its own
    executor). An agent without a planner answers the plan members with an empty plan."""

    def reset(self, obs: Observation, info: dict[str, Any]) -> None:
        """Start an episode at its first observation and ``info``."""
        ...

    def policy_input(self, obs: Observation) -> PolicyInput:
        """The network that acts on ``obs`` now and its input, so evaluation can batch many
        episodes into one forward pass per network."""
        ...

    def observe(self, step: Step) -> OptionStep | None:
        """Account for a step taken; what it meant for the running option (None: the agent
        runs no options)."""
        ...

    @property
    def gave_up(self) -> bool:
        """No plan reaches the goal from here: the episode should end (never, without a
        planner)."""
        ...

    @property
    def plan(self) -> tuple[Option, ...]:
        """The plan followed now (empty without a planner, or where no plan exists)."""
        ...

    @property
    def running(self) -> int | None:
        """The index in ``plan`` of the running option (None where none runs)."""
        ...

    @property
    def replans(self) -> int | None:
        """Plans repaired in this episode (None without a planner)."""
        ...

    def read_input(self, vector: Vector, facts: Iterable[str]) -> InputReading:
        """The input ``vector`` of ``policy_input`` read back as the literals it stands for,
        beside the ``facts`` of the state (hdreprel.agents.readback)."""
        ...
