"""Experience sources: what one environment step teaches HDRePReL's option learners.

The running option's step, as the agent saw it (an ``OptionTransition``), goes to each
source in turn, and each turns it into transitions for the learners' replay buffers. The
agent builds the sources once from its config (``experience_parts``); a source keeps its own
state, and puts it in the agent's checkpoints under its own keys.

``RunningOption`` (always) stores the running option's own step: R_o and the terminal flag
of paper Def. 2, as n-step transitions, the only ones that earn updates.

``OtherGroundings`` (``AgentConfig.all_groundings``, ours, not the paper's): the groundings
of a lifted option share one network, so a step taken while go_to(axe) runs is also a step
of go_to(hammer), go_to(wheat), ...: the same action, each grounding's own abstract state,
and the reward that grounding would have earned (t_R where the step reaches its beta). Each
step therefore also stores a one-step transition for every other grounding of the running
lifted option that was applicable and not yet terminated before it; Q-learning is
off-policy, so they are exact experience (Sutton, Precup and Singh's intra-option learning,
applied across groundings; Kaelbling's all-goals updating). They add data, not updates.
A sibling's failure that its own input cannot see (``unseen_failure``: a shared taxi depot)
is left out: its input there is also where its own step succeeds.
Where a lifted option has one grounding at a time (taxi with one passenger), nothing changes.
Which groundings could have run is the agent's ``ApplicableGroundings`` part, which asks
Prolog once per step for their status and the running option's (the executor uses it);
without ``all_groundings`` the part is ``RunningGroundingOnly``, and the executor asks itself.

``HindsightSubgoals`` (``AgentConfig.hindsight``, ours): where the domain file allows it, a
finished run of an option is replayed with its argument on the cells the agent reached
(hdreprel.agents.hindsight), for it and for the other groundings that could have run; more data,
no more updates.

The order of the sources is the order of their transitions in a buffer, and so what a seed
samples: the running option's, its hindsight replays, then the other groundings'.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np

from hdreprel.agents.controller import Image, Observation, Step, Vector
from hdreprel.agents.executor import OptionEnd, OptionStep, option_return
from hdreprel.agents.hindsight import (
    Drawn,
    HindsightRule,
    HindsightRules,
    HindsightSegment,
    SegmentStep,
)
from hdreprel.agents.learners import OptionLearners
from hdreprel.config import AgentConfig
from hdreprel.knowledge import Domain, Option, OptionStatus


class Part(Protocol):
    """A part of the agent with state of its own in the training episode and in checkpoints."""

    def reset(self, obs: Observation, info: dict[str, Any]) -> None: ...

    def state_dict(self) -> dict[str, Any]:
        """Its own entries of the agent's checkpoint state."""
        ...

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Restore its entries of the agent's checkpoint state ``state``."""
        ...


class Stateless:
    """A part that keeps nothing of its own between steps."""

    def reset(self, obs: Observation, info: dict[str, Any]) -> None:
        pass

    def state_dict(self) -> dict[str, Any]:
        return {}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        pass


# --- which groundings could have run ----------------------------------------------------------


@dataclass(frozen=True)
class Siblings:
    """The other groundings of the running lifted option that could have run before a step,
    and the status after it of them and of the running option (where asked)."""

    others: tuple[Option, ...] = ()
    after: Mapping[Option, OptionStatus] = field(default_factory=dict)

    def status(self, option: Option) -> OptionStatus | None:
        """``option``'s status after the step, or None where it was not asked."""
        return self.after.get(option)


class Groundings(Part, Protocol):
    """Which groundings of the running lifted option could have run, step by step."""

    def step(self, option: Option, facts: frozenset[str]) -> Siblings:
        """The siblings of ``option`` before a step whose next facts are ``facts``."""
        ...


@dataclass
class ApplicableGroundings:
    """Every grounding's status in the current state (``all_groundings``)."""

    domain: Domain
    statuses: dict[Option, OptionStatus] = field(default_factory=dict)

    def reset(self, obs: Observation, info: dict[str, Any]) -> None:
        self.statuses = self.domain.groundings(info["facts"])

    def step(self, option: Option, facts: frozenset[str]) -> Siblings:
        """The groundings of ``option``'s lifted option that were applicable and not
        terminated; one Prolog call gives their status after the step and ``option``'s."""
        others = tuple(
            other
            for other, status in self.statuses.items()
            if other != option
            and other.lifted == option.lifted
            and status.applicable
            and not status.terminated
        )
        self.statuses = self.domain.groundings(facts, [option, *others])
        return Siblings(others, self.statuses)

    def state_dict(self) -> dict[str, Any]:
        return {"statuses": [(o.name, o.args, tuple(st)) for o, st in self.statuses.items()]}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.statuses = {  # an older checkpoint gains them in hdreprel.runs.checkpoints
            Option(name, tuple(args)): OptionStatus(*st) for name, args, st in state["statuses"]
        }


class RunningGroundingOnly(Stateless):
    """Only the running option could have run: no siblings, nothing asked."""

    def step(self, option: Option, facts: frozenset[str]) -> Siblings:
        return Siblings()


# --- the sources ------------------------------------------------------------------------------


@dataclass(frozen=True)
class OptionView:
    """An option's view of one state: its input (image, if its closure has latent literals,
    and vector, with the true latent values) and the true latent vector (empty without
    grounding network)."""

    image: Image | None
    vector: Vector
    latent: Vector


@dataclass(frozen=True)
class OptionTransition:
    """One environment step as the running option saw it: what each source reads."""

    step: Step
    option: Option
    outcome: OptionStep
    """the executor's account: R_o, the terminal flag, why the option stopped"""
    ends: bool
    """the option's trajectory ends here: it stopped, or the plan or the episode did"""
    before: OptionView
    after: OptionView
    siblings: Siblings


class ExperienceSource(Part, Protocol):
    """Turns each step of the running option into transitions for the learners."""

    def add(self, t: OptionTransition) -> None: ...


@dataclass
class RunningOption(Stateless):
    """The running option's own step (n-step transitions that earn updates; the n-step
    windows are the learners')."""

    learners: OptionLearners

    def add(self, t: OptionTransition) -> None:
        before, after = t.before, t.after
        self.learners.learner(t.option).store(
            before.image,
            before.vector,
            t.step.action,
            t.outcome.reward,
            after.image,
            after.vector,
            t.outcome.terminal,
            t.ends,
            t.step.next_mask,
        )


@dataclass
class OtherGroundings(Stateless):
    """The step as experience of each sibling of the running option (one-step transitions,
    in the running option's buffer; which siblings could have run is the agent's
    ``ApplicableGroundings``)."""

    learners: OptionLearners
    subgoal_reward: float

    def add(self, t: OptionTransition) -> None:
        buffer = self.learners.learner(t.option).buffer
        for other in t.siblings.others:
            now = t.siblings.after[other]
            image, vector = self.learners.abstract_state(other, t.step.obs, t.before.latent)
            next_image, next_vector = self.learners.abstract_state(
                other, t.step.next_obs, t.after.latent
            )
            if unseen_failure(now, (image, vector), (next_image, next_vector)):
                continue
            reward, terminal = option_return(
                t.step.reward,
                reached=now.terminated,
                failed=not now.applicable,
                task_ended=t.step.terminated,
                subgoal_reward=self.subgoal_reward,
            )
            buffer.add(
                image,
                vector,
                t.step.action,
                reward,
                next_image,
                next_vector,
                terminal,
                next_mask=t.step.next_mask,
            )


AbstractState = tuple[Image | None, Vector]


def unseen_failure(status: OptionStatus, before: AbstractState, after: AbstractState) -> bool:
    """Whether a step ended a sibling grounding's operator (it no longer applies, its subgoal
    not reached) while leaving the sibling's own input unchanged: the cause lies outside what
    the sibling's closure reads, so its input before the step cannot tell this failure from
    the same step's success, and the transition would teach it a wrong value there.

    The taxi's case: p1 and p3 wait at one depot and the taxi, running pick(p1), picks there;
    the lowest-numbered passenger boards, so pick(p3) fails, its input (its own depot, its own
    flag, the taxi's cell) the same before and after, and the same as where its pick boards
    it: one input, targets t_R + 9.9 and 9.9
    (docs/design.md#a-siblings-failure-that-its-input-cannot-see-is-left-out).
    A failure the input shows (its argument's cell or flag changed) stays experience."""
    if status.applicable or status.terminated:
        return False
    (image, vector), (next_image, next_vector) = before, after
    if image is None or next_image is None:
        same_image = image is next_image
    else:
        same_image = np.array_equal(image, next_image)
    return same_image and np.array_equal(vector, next_vector)


Target = tuple[tuple[str, tuple[str, ...]], slice, float | None, Drawn | None]
"""A grounding a step may be replayed for (``SegmentStep.targets``)."""


@dataclass
class HindsightSubgoals:
    """Each finished run of an option that has a hindsight rule, replayed with its
    argument where the agent went, for it and its siblings (one-step transitions)."""

    domain: Domain
    learners: OptionLearners
    rules: HindsightRules
    segment: HindsightSegment
    subgoal_reward: float
    facts: frozenset[str] = frozenset()
    """the current state's"""
    reach_rewards: dict[tuple[Option, frozenset[str]], float] = field(default_factory=dict)
    """the environment's reward when a grounding really reached its subgoal in a state
    where one of its hindsight side-effect conditions held"""

    def reset(self, obs: Observation, info: dict[str, Any]) -> None:
        self.facts = frozenset(info["facts"])

    def add(self, t: OptionTransition) -> None:
        rule = self.rules(t.option)
        if rule is not None:
            self._follow(t, rule)
        self.facts = frozenset(t.step.info["facts"])

    def _follow(self, t: OptionTransition, rule: HindsightRule) -> None:
        step = t.step
        if t.outcome.end is OptionEnd.SUBGOAL:  # what reaching it pays, by condition
            for condition in rule.conditions(self.facts):
                self.reach_rewards[(t.option, condition)] = step.reward
        if not step.terminated:
            cells = self.domain.latent_layout().encode  # the agent's, before and after
            self.segment.add(
                SegmentStep(
                    step.obs["objects"],
                    step.next_obs["objects"],
                    t.before.image,
                    t.after.image,
                    t.before.latent,
                    t.after.latent,
                    step.action,
                    step.reward,
                    cells(self.facts)[rule.cell],
                    cells(step.info["facts"])[rule.cell],
                    self._targets(t, rule),
                    step.next_mask,
                )
            )
        if t.ends:
            self._store(t.option)

    def _targets(self, t: OptionTransition, rule: HindsightRule) -> tuple[Target, ...]:
        """The groundings (the running option and its siblings) that the step may be
        replayed for: each has a hindsight rule that reads the agent's cell where ``rule``
        does and admits the states before and after the step (where its argument would
        steer the agent, the facts that stop it hold: the step is one of a run the option
        could go on with), its argument did not change in the step, and where one of its
        side-effect conditions holds, the reward of reaching its subgoal under it has been
        seen (``reach_rewards``)."""
        obs, next_obs, next_facts = t.step.obs, t.step.next_obs, t.step.info["facts"]
        targets = []
        for grounding in (t.option, *t.siblings.others):
            r = self.rules(grounding)
            if (
                r is None
                or r.cell != rule.cell
                or not (r.admits(self.facts) and r.admits(next_facts))
                or not np.array_equal(obs["objects"][r.target], next_obs["objects"][r.target])
            ):
                continue
            conditions = r.conditions(self.facts)
            reach: float | None = None
            if conditions:
                seen = [self.reach_rewards.get((grounding, c)) for c in conditions]
                if len(seen) != 1 or seen[0] is None:
                    continue
                reach = seen[0]
            targets.append(((grounding.name, grounding.args), r.target, reach, r.drawn))
        return tuple(targets)

    def _store(self, option: Option) -> None:
        """The finished run of ``option`` as experience of its groundings with their
        argument where the agent went."""
        buffer = self.learners.learner(option).buffer
        inputs = self.learners.inputs
        for r in self.segment.relabel(self.subgoal_reward):
            step, grounding = r.step, Option(*r.grounding)
            vector = inputs.select(grounding, r.objects, step.latent)
            next_vector = inputs.select(grounding, r.next_objects, step.next_latent)
            image = step.image if r.image is None else r.image
            next_image = step.next_image if r.next_image is None else r.next_image
            buffer.add(
                image,
                vector,
                step.action,
                r.reward,
                next_image,
                next_vector,
                r.done,
                next_mask=step.next_mask,
            )

    def state_dict(self) -> dict[str, Any]:
        return {
            "hindsight": self.segment.state_dict(),
            "facts": sorted(self.facts),
            "reach_rewards": [
                (o.name, o.args, sorted(c), r) for (o, c), r in self.reach_rewards.items()
            ],
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        # a checkpoint from before hindsight gains these in hdreprel.runs.checkpoints
        self.segment.load_state_dict(state["hindsight"])
        self.facts = frozenset(state["facts"])
        self.reach_rewards = {
            (Option(name, tuple(args)), frozenset(c)): r
            for name, args, c, r in state["reach_rewards"]
        }


def experience_parts(
    config: AgentConfig, domain: Domain, learners: OptionLearners, rules: HindsightRules
) -> tuple[Groundings, list[ExperienceSource]]:
    """The parts an agent's config asks for: which groundings could have run, and the
    experience sources, in the order their transitions go into a buffer."""
    sources: list[ExperienceSource] = [RunningOption(learners)]
    if config.hindsight > 0:
        segment = HindsightSegment(config.hindsight)
        sources.append(HindsightSubgoals(domain, learners, rules, segment, config.subgoal_reward))
    groundings: Groundings = RunningGroundingOnly()
    if config.all_groundings:
        groundings = ApplicableGroundings(domain)
        sources.append(OtherGroundings(learners, config.subgoal_reward))
    return groundings, sources
