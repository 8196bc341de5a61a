"""HDRePReL: the planner's options, each learned by the learner of its lifted option.

The agent is composed of parts built once from the config: the latent values of its inputs
(hdreprel.agents.latents), the options' inputs (hdreprel.agents.inputs.AbstractionInputs: what
its closure selects, or the whole observation in the planner-only ablation), one
learner (a double DQN and its replay buffer) per lifted option (hdreprel.agents.learners),
which groundings could have run, and the experience sources that turn each step into
transitions (hdreprel.agents.experience).
The executor (Prolog plans, terminations, replanning) decides which option acts and what
reward it earns (paper Def. 2).
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass
from typing import Any

import numpy as np

from hdreprel.agents.controller import Image, Observation, PolicyInput, Step, Vector
from hdreprel.agents.executor import OptionEnd, OptionExecutor, OptionStep
from hdreprel.agents.experience import OptionTransition, OptionView, Part, experience_parts
from hdreprel.agents.hindsight import HindsightRule, HindsightRules
from hdreprel.agents.inputs import AbstractionInputs
from hdreprel.agents.latents import latents_for, make_grounder
from hdreprel.agents.learners import Learner, OptionLearners
from hdreprel.agents.options import LiftedOption
from hdreprel.agents.plans import PlanChoice, plan_choice_for
from hdreprel.agents.readback import InputReading, option_input
from hdreprel.config import TrainConfig
from hdreprel.knowledge import Domain, Option
from hdreprel.learning.dqn import Mask
from hdreprel.learning.grounding import GROUNDING, LatentGrounder


@dataclass(frozen=True)
class _Acted:
    """What ``act`` chose with, for ``observe`` to complete: the running option and its
    view of the state (with the true latent values)."""

    option: Option
    image: Image | None
    vector: Vector


class HDRePReLAgent:
    """Planner + reasoner + one learner per lifted option (paper Fig. 3); an ``Agent``.

    Its parts: ``latents`` (the grounding network, or none), ``inputs`` (each option's
    abstract state), ``option_learners`` (the learners), ``siblings`` (which other groundings
    could have run) and ``sources`` (what each step teaches the learners). ``episode`` runs
    the training episode's plan as the greedy policy runs an evaluation episode's.
    """

    def __init__(
        self,
        config: TrainConfig,
        domain: Domain,
        goal: str,
        slots: int,
        image_shape: tuple[int, int, int],
        n_actions: int,
    ) -> None:
        self.config = config
        self.domain = domain
        self.goal = goal
        self.lifted_options = tuple(LiftedOption.parse(o) for o in domain.options)
        self.latents = latents_for(
            make_grounder(config, domain, image_shape), config.agent.grounding_every
        )
        self.inputs = AbstractionInputs(
            domain,
            slots,
            self.latents.grounder,
            config.agent.argument_marks,
            config.agent.abstraction,
        )
        self.option_learners = OptionLearners(config, self.inputs, image_shape, n_actions)
        self._rules = HindsightRules(domain, slots)
        self.siblings, self.sources = experience_parts(
            config.agent, domain, self.option_learners, self._rules
        )
        self.plans = plan_choice_for(config.agent.plan_choice, config.run.seed)
        self._parts: tuple[Part, ...] = (self.latents, self.siblings, *self.sources, self.plans)
        self.episode = GreedyHDRePReL(self, self.plans)  # runs the training episode's plan
        self._acted: _Acted | None = None

    @property
    def grounder(self) -> LatentGrounder | None:
        return self.latents.grounder

    @property
    def learners(self) -> dict[str, Learner]:
        """The learners made so far, by lifted option."""
        return self.option_learners.learners

    @property
    def untrained(self) -> set[str]:
        """Lifted options that started without networks although others were given."""
        return self.option_learners.untrained

    @property
    def loss_names(self) -> tuple[str, ...]:
        """Each lifted option's name (its learner's loss), then the grounding network's."""
        names = tuple(lifted.name for lifted in self.lifted_options)
        return (*names, *self.latents.loss_names)

    def new_executor(self, choice: PlanChoice) -> OptionExecutor:
        return OptionExecutor(
            self.domain,
            self.goal,
            self.config.agent.subgoal_reward,
            self.config.agent.option_step_limit,
            choice=choice,
        )

    def learner(self, option: Option) -> Learner:
        """The learner of ``option``'s lifted option, made on first use."""
        return self.option_learners.learner(option)

    def abstract_state(
        self, option: Option, obs: Observation, latent: Vector | None = None
    ) -> tuple[Image | None, Vector]:
        """``option``'s view of an observation: the image if its selection has it (the
        closure's: where it has latent literals), and the vector: its entries of the latent
        vector ``latent`` (None: the grounding network's reading of the image), then the
        structured entries it selects, then its argument marks."""
        latent = self.latents.read(obs) if latent is None else latent
        return self.option_learners.abstract_state(option, obs, latent)

    def hindsight_rule(self, option: Option) -> HindsightRule | None:
        """Where ``option``'s subgoal can be relabelled in hindsight (hdreprel.agents.hindsight),
        or None."""
        return self._rules(option)

    # --- the training episode ------------------------------------------------------------

    @property
    def executor(self) -> OptionExecutor:
        """The executor of the training episode."""
        return self.episode.executor

    @property
    def replans(self) -> int | None:
        return self.executor.replans

    @property
    def gave_up(self) -> bool:
        return self.episode.gave_up

    def reset(self, obs: Observation, info: dict[str, Any]) -> None:
        self.episode.reset(obs, info)
        for part in self._parts:
            part.reset(obs, info)

    def act(
        self,
        obs: Observation,
        epsilon: float,
        rng: np.random.Generator,
        mask: Mask | None = None,
    ) -> int:
        _, image, vector = self.input_with(self.executor, obs, self.latents.read_counted(obs))
        option = self.executor.current
        assert option is not None
        # the transition observe() completes holds the true latent values
        stored = self.inputs.select(option, obs["objects"], self.latents.truth)
        self._acted = _Acted(option, image, stored)
        return self.learner(option).dqn.act(image, vector, epsilon, rng, mask)

    def policy_input(self, obs: Observation) -> PolicyInput:
        return self.episode.policy_input(obs)

    def input_with(
        self, executor: OptionExecutor, obs: Observation, latent: Vector | None = None
    ) -> PolicyInput:
        """The network of ``executor``'s running option (its learner's double DQN) and that
        option's view of ``obs`` (``latent``: see ``abstract_state``)."""
        option = executor.current
        if option is None:
            raise RuntimeError("no option is running: the episode should have ended")
        image, vector = self.abstract_state(option, obs, latent)
        return self.learner(option).dqn, image, vector

    def observe(self, step: Step) -> OptionStep:
        """Move the executor on, and hand the running option's step to each experience
        source; what the step meant for the running option."""
        assert self._acted is not None, "observe() follows act()"
        acted, self._acted = self._acted, None
        option, facts = acted.option, step.info["facts"]
        latent, next_latent = self.latents.observe(step)
        siblings = self.siblings.step(option, facts)
        outcome = self.executor.step(
            facts, step.reward, step.terminated, step.truncated, siblings.status(option)
        )
        before = OptionView(acted.image, acted.vector, latent)
        next_image, next_vector = self.option_learners.abstract_state(
            option, step.next_obs, next_latent
        )
        after = OptionView(next_image, next_vector, next_latent)
        ends = outcome.end is not OptionEnd.RUNNING or self.executor.current is None
        transition = OptionTransition(step, option, outcome, ends, before, after, siblings)
        for source in self.sources:
            source.add(transition)
        return outcome

    # --- learning ----------------------------------------------------------------------------

    def train(self, rng: np.random.Generator) -> dict[str, list[float]]:
        """A training phase: each option's learner does its share of the updates, then the
        grounding network its own."""
        losses = self.option_learners.train(rng)
        return {**losses, **self.latents.train(rng)}

    def greedy(self) -> GreedyHDRePReL:
        return GreedyHDRePReL(self, self.plans.greedy())

    def state_dict(self) -> dict[str, Any]:
        """Everything a resume needs; each part saves its own entries."""
        state: dict[str, Any] = {
            **self.option_learners.state_dict(),
            "executor": self.executor.state_dict(),
        }
        for part in self._parts:
            entries = part.state_dict()
            clash = entries.keys() & state.keys()
            assert not clash, f"two parts save {sorted(clash)}"
            state.update(entries)
        return state

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Restore the learners, the executor and each part of a checkpoint."""
        self.option_learners.load_state_dict(state)
        for part in self._parts:
            part.load_state_dict(state)
        self.executor.load_state_dict(state["executor"])

    def network_states(self) -> dict[str, dict[str, Any]]:
        """The networks alone, by lifted option (and the grounding network): what a transfer
        (+T) takes along."""
        return {**self.option_learners.network_states(), **self.latents.network_states()}

    def transfer_from(self, networks: dict[str, dict[str, Any]]) -> None:
        """Start each lifted option's network from ``networks`` (fresh buffers)."""
        rest = dict(networks)
        self.latents.load_network(rest.pop(GROUNDING, None))
        self.option_learners.transfer_from(rest)


class GreedyHDRePReL:
    """The HDRePReL greedy policy (a ``Controller``): shares the networks, has its own
    executor, whose plans ``choice`` chooses."""

    def __init__(self, agent: HDRePReLAgent, choice: PlanChoice) -> None:
        self.agent = agent
        self.executor = agent.new_executor(choice)

    def reset(self, obs: Observation, info: dict[str, Any]) -> None:
        self.executor.reset(info["facts"])

    @property
    def gave_up(self) -> bool:
        return self.executor.current is None

    @property
    def plan(self) -> tuple[Option, ...]:
        return tuple(self.executor.plan)

    @property
    def running(self) -> int | None:
        return None if self.executor.current is None else self.executor.index

    @property
    def replans(self) -> int:
        return self.executor.replans

    def policy_input(self, obs: Observation) -> PolicyInput:
        return self.agent.input_with(self.executor, obs)

    def observe(self, step: Step) -> OptionStep:
        """Move the executor on: the running option's end, and a replan's reason."""
        return self.executor.step(step.info["facts"], step.reward, step.terminated, step.truncated)

    def read_input(self, vector: Vector, facts: Iterable[str]) -> InputReading:
        """The running option's input read back (hdreprel.agents.readback.option_input)."""
        option = self.executor.current
        if option is None:
            raise RuntimeError("no option is running: the episode should have ended")
        return option_input(self.agent.inputs, option, vector, facts)
