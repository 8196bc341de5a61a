"""What every agent is to the rest of the package: the ``Agent`` protocol, and the
``SteppedAgent`` the project's own run loop steps.

The run loop (hdreprel.runs.loop) acts, observes and trains a ``SteppedAgent``; evaluation,
``hdreprel explain`` and ``hdreprel probe`` step its greedy policy (``greedy``, a
``Controller``); checkpoints save and restore it (hdreprel.runs.folder, .resume). HDRePReL
(hdreprel.agents.hdreprel_agent) and the DQN baseline (hdreprel.agents.dqn_agent) satisfy
it, and so must any other agent (an adapter around another library's learner): where a
member concerns a part one agent lacks, it has a null value there (no planner: no
``domain``, no ``lifted_options``, ``replans`` None; no grounding network: ``grounder``
None), so nothing outside the agents asks which agent it holds.
"""

from __future__ import annotations

from collections.abc import Set
from typing import Any, Protocol, runtime_checkable

import numpy as np

from hdreprel.agents.controller import Controller, Observation, Step
from hdreprel.agents.executor import OptionStep
from hdreprel.agents.options import LiftedOption
from hdreprel.knowledge import Domain
from hdreprel.learning.dqn import Mask
from hdreprel.learning.grounding import LatentGrounder


class Agent(Protocol):
    """What every agent is: its losses, its greedy policy, its networks and checkpoints.
    How it trains is the part apart: the project's own agents are a ``SteppedAgent`` that
    the run loop steps; an adapter around another library's learner lets that library's
    own loop train it (hdreprel.agents.sb3, hdreprel.runs.library)."""

    # --- training (hdreprel.runs.loop) -------------------------------------------------------

    @property
    def loss_names(self) -> tuple[str, ...]:
        """The names of its losses, in order: metrics.csv's ``loss_<name>`` columns."""
        ...

    @property
    def replans(self) -> int | None:
        """Plans repaired in the training episode so far (metrics.csv's ``replans``; None
        without a planner, an empty cell there)."""
        ...

    @property
    def grounder(self) -> LatentGrounder | None:
        """The grounding network that reads latent facts off the image (None: none); the
        loop logs its error rate, the probe measures it."""
        ...

    # --- what it learns, for the tools that look inside (hdreprel.watch) ---------------------

    @property
    def domain(self) -> Domain | None:
        """The domain whose plans it follows (None: it follows none); the probe asks it
        where options end."""
        ...

    @property
    def lifted_options(self) -> tuple[LiftedOption, ...]:
        """The lifted options it learns, one learner each (none without a planner)."""
        ...

    @property
    def untrained(self) -> Set[str]:
        """Lifted options (``name/arity``) that started without networks although a transfer
        or a checkpoint gave others: they act untrained (empty for an agent that learns no
        options)."""
        ...

    def greedy(self) -> Controller:
        """A greedy policy sharing its networks, with its own episode state."""
        ...

    # --- checkpoints (hdreprel.runs.folder, hdreprel.runs.resume) ----------------------------

    def state_dict(self) -> dict[str, Any]:
        """Everything a resume needs, bit for bit (a checkpoint's ``agent``)."""
        ...

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Restore what ``state_dict`` saved (and what older versions saved)."""
        ...

    def network_states(self) -> dict[str, dict[str, Any]]:
        """The networks alone, by name (a checkpoint's ``networks``, best.pt): what a
        transfer (+T) and the watching tools take along."""
        ...

    def transfer_from(self, networks: dict[str, dict[str, Any]]) -> None:
        """Start from ``networks`` (another run's ``network_states``), with fresh buffers."""
        ...


@runtime_checkable
class SteppedAgent(Agent, Protocol):
    """An agent the run loop steps (hdreprel.runs.loop): it acts with exploration in the
    training episode, stores what each step teaches it, and trains when the loop asks.
    HDRePReL and the DQN baseline are."""

    def reset(self, obs: Observation, info: dict[str, Any]) -> None:
        """Start a training episode at its first observation and ``info``."""
        ...

    def act(
        self,
        obs: Observation,
        epsilon: float,
        rng: np.random.Generator,
        mask: Mask | None = None,
    ) -> int:
        """An epsilon-greedy action (``rng`` draws the exploration); the greedy one among
        those ``mask`` allows."""
        ...

    def observe(self, step: Step) -> OptionStep | None:
        """Account for the step the last ``act`` chose, and store what it teaches; what it
        meant for the running option (None: the agent runs no options)."""
        ...

    @property
    def gave_up(self) -> bool:
        """No plan reaches the goal from the training episode's state: the loop ends the
        episode (never, without a planner)."""
        ...

    def train(self, rng: np.random.Generator) -> dict[str, list[float]]:
        """A training phase: the losses of its updates, by name (each of ``loss_names``
        that trained)."""
        ...
