"""Which plan the executor runs: the planner's first, or the one the agent's own options make
cheapest (``--plan-choice first|learned``).

The planner tries methods in file order, so its first plan is the order a domain file
happens to list things in: taxi's passengers in the order of the facts, whatever the map.
:class:`LearnedPlan` asks the planner for its alternatives (at most :data:`MOST_PLANS`,
within the executor's planning time: orderings, method choices, groundings) and ranks them
by a cost the agent learns from its own options: how many steps each option took, keyed on
what the planner predicts for it. The key of an option in a plan is its lifted option, the
facts of the predicted state before it that name its arguments (``pick(P1)`` with
``at(P1,r)``, ``dest(P1,g)``), and the same of the option before it, which says where the
agent will stand (``drop(P1)`` after a pick at r). Where the option's facts and the previous
option's (or, for the first, the agent's latent cell) hold cells, a coarser key takes the
grid distance between them instead: on an office of 81 cells a pair of cells is rarely
measured twice, a distance often. The planner's predicted states are all it has for the
options after the first; docs/design.md says why the cost reads nothing else. An option's
cost is the mean of its measured steps under the most specific key that has any, backing off
to fewer parts of the key (an order never run costs what its options took elsewhere), and 0
where none has. In training one plan in ten is drawn at random among the alternatives, so
that each is measured, and measured again as the options improve; the greedy policy always
takes the cheapest (the first among equals, so with nothing measured it is the first plan).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np

from hdreprel.knowledge import Alternative, Domain, Option

MOST_PLANS = 24
"""The most alternative plans the planner enumerates at a (re)plan."""
EXPLORE = 0.1
"""The chance that a training episode's (re)plan is drawn at random among the alternatives."""
RECENT = 0.05
"""The weight of a new measurement once a key has many: its mean then follows the options
as they learn (until then it is the plain mean)."""

CostKey = tuple[Any, ...]


class PlanChoice(Protocol):
    """Chooses the plan an executor runs, and hears how long each of its options took."""

    def choose(
        self, domain: Domain, facts: Sequence[str], task: str, time_limit: float
    ) -> tuple[Option, ...]:
        """The plan for ``task`` from ``facts``; raises NoPlanError where there is none."""
        ...

    def ended(self, index: int, steps: int) -> None:
        """Option ``index`` of the last chosen plan ran ``steps`` steps and stopped."""
        ...

    def reset(self, obs: Any, info: dict[str, Any]) -> None:
        """A training episode starts (an agent's part: nothing to do)."""
        ...

    def greedy(self) -> PlanChoice:
        """The same choice for the greedy policy: it learns nothing and explores nothing."""
        ...

    def state_dict(self) -> dict[str, Any]: ...

    def load_state_dict(self, state: dict[str, Any]) -> None: ...


@dataclass
class FirstPlan:
    """The planner's first plan (``--plan-choice first``): methods in file order."""

    def choose(
        self, domain: Domain, facts: Sequence[str], task: str, time_limit: float
    ) -> tuple[Option, ...]:
        return domain.plan(facts, task, time_limit)

    def ended(self, index: int, steps: int) -> None:
        pass

    def reset(self, obs: Any, info: dict[str, Any]) -> None:
        pass

    def greedy(self) -> PlanChoice:
        return self

    def state_dict(self) -> dict[str, Any]:
        return {}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        pass


@dataclass
class OptionCosts:
    """The measured steps of options, by cost key: a mean and a count per key."""

    means: dict[CostKey, float] = field(default_factory=dict)
    counts: dict[CostKey, int] = field(default_factory=dict)

    def add(self, keys: Sequence[CostKey], steps: int) -> None:
        for key in keys:
            n = self.counts.get(key, 0) + 1
            self.counts[key] = n
            mean = self.means.get(key, 0.0)
            self.means[key] = mean + (steps - mean) * max(1.0 / n, RECENT)

    def estimate(self, keys: Sequence[CostKey]) -> float:
        """The mean under the first of ``keys`` (most specific first) that was measured;
        0 where none was."""
        for key in keys:
            if key in self.counts:
                return self.means[key]
        return 0.0


def cost_keys(alternative: Alternative, index: int) -> tuple[CostKey, ...]:
    """The keys of option ``index`` of ``alternative``, most specific first: with the option
    before it; where both name cells, with the grid distance between them; without the
    option before; and the lifted option alone."""
    option = alternative.plan[index].lifted
    context = alternative.contexts[index]
    if index == 0:
        before: CostKey = ("start",)
        there = alternative.start
    else:
        before = (alternative.plan[index - 1].lifted, alternative.contexts[index - 1])
        there = alternative.cells[index - 1] if alternative.cells else ()
    keys: list[CostKey] = [(option, context, before)]
    here = alternative.cells[index] if alternative.cells else ()
    if here and there:
        apart = abs(here[0][0] - there[0][0]) + abs(here[0][1] - there[0][1])
        keys.append((option, before[0], ("cells apart", apart)))
    return (*keys, (option, context), (option,))


def plan_cost(costs: OptionCosts, alternative: Alternative) -> float:
    """The estimated steps of a whole plan: the sum of its options'."""
    return sum(costs.estimate(cost_keys(alternative, i)) for i in range(len(alternative.plan)))


@dataclass
class LearnedPlan:
    """The cheapest of the planner's alternatives by the options' measured steps
    (``--plan-choice learned``); ``explore`` draws one at random now and then, and
    ``learns`` records what the options took."""

    costs: OptionCosts = field(default_factory=OptionCosts)
    rng: np.random.Generator = field(default_factory=lambda: np.random.default_rng(0))
    explore: float = EXPLORE
    learns: bool = True
    chosen: Alternative | None = None

    def choose(
        self, domain: Domain, facts: Sequence[str], task: str, time_limit: float
    ) -> tuple[Option, ...]:
        alternatives, _ = domain.alternatives(facts, task, MOST_PLANS, time_limit)
        if len(alternatives) > 1 and self.explore and self.rng.random() < self.explore:
            chosen = alternatives[int(self.rng.integers(len(alternatives)))]
        else:  # min keeps the first of equals: the planner's order breaks ties
            chosen = min(alternatives, key=lambda a: plan_cost(self.costs, a))
        self.chosen = chosen
        return chosen.plan

    def ended(self, index: int, steps: int) -> None:
        if self.learns and self.chosen is not None and index < len(self.chosen.plan):
            self.costs.add(cost_keys(self.chosen, index), steps)

    def reset(self, obs: Any, info: dict[str, Any]) -> None:
        pass

    def greedy(self) -> PlanChoice:
        return LearnedPlan(self.costs, self.rng, explore=0.0, learns=False)

    def state_dict(self) -> dict[str, Any]:
        """The costs, the generator and the chosen plan (a checkpoint's ``plan_choice``)."""
        return {
            "plan_choice": {
                "means": dict(self.costs.means),
                "counts": dict(self.costs.counts),
                "rng": self.rng.bit_generator.state,
                "chosen": self.chosen,
            }
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        saved = state.get("plan_choice")
        if saved is None:  # a checkpoint of a run that chose its first plans
            return
        self.costs.means = dict(saved["means"])
        self.costs.counts = dict(saved["counts"])
        self.rng.bit_generator.state = saved["rng"]
        self.chosen = saved["chosen"]


def plan_choice_for(choice: str, seed: int) -> PlanChoice:
    """The part ``--plan-choice`` names (``first`` or ``learned``), its draws from ``seed``."""
    if choice == "learned":
        # a generator of its own: choosing plans draws nothing from the run's
        return LearnedPlan(rng=np.random.default_rng([seed, 0x9A17]))
    return FirstPlan()


__all__ = [
    "EXPLORE",
    "MOST_PLANS",
    "FirstPlan",
    "LearnedPlan",
    "OptionCosts",
    "PlanChoice",
    "cost_keys",
    "plan_choice_for",
    "plan_cost",
]
