"""Running a plan of options through an episode, and the subgoal rewards of paper Def. 2.

The executor plans at reset, runs the current option until its termination condition beta(o)
holds (checked by Prolog over ``info["facts"]``), then moves to the next. It repairs the plan
from the current facts whenever the plan no longer fits: the running option's operator stops
being applicable (the taxi boarded another passenger than pick(p1)'s), or the option has used
up its step budget. It never loops on an empty plan and never dead-ends silently: a state from
which no plan exists is reported, and the trainer ends the episode.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass, field
from enum import Enum
from typing import Any, NamedTuple

from hdreprel.agents.plans import FirstPlan, PlanChoice
from hdreprel.knowledge import Domain, NoPlanError, Option, OptionStatus


class OptionEnd(str, Enum):
    """Why an option stopped running (``RUNNING`` while it goes on)."""

    RUNNING = "running"
    SUBGOAL = "subgoal"  # beta(o) holds, or the task is done: R_o = t_R + R, absorbing
    FAILED = "failed"  # its operator no longer applies: a dead end for this option
    TIMEOUT = "timeout"  # its step budget ran out: cut off, not a terminal state
    EPISODE_END = "episode_end"  # the environment truncated the episode


class OptionReturn(NamedTuple):
    """What one step earns an option, and whether its sub-MDP ends there (paper Def. 2)."""

    reward: float
    terminal: bool


def option_return(
    reward: float, reached: bool, failed: bool, task_ended: bool, subgoal_reward: float
) -> OptionReturn:
    """Paper Def. 2 for one step of an option: R_o is the environment's ``reward``, plus t_R
    (``subgoal_reward``) where the step reaches the option's termination condition beta;
    the transition is terminal (absorbing, no bootstrapping) there, where the option fails
    (its operator no longer applies), and at the task's end. A step that uses up the option's
    step budget, or that the environment truncates, is cut off: not terminal."""
    return OptionReturn(
        reward + subgoal_reward if reached else reward, reached or failed or task_ended
    )


@dataclass(frozen=True)
class OptionStep:
    """What one environment step meant for the option that chose its action.

    ``reward`` is R_o of paper Def. 2; ``terminal`` says the option's sub-MDP ended in an
    absorbing state (no bootstrapping from the next state).
    """

    option: Option
    reward: float
    terminal: bool
    end: OptionEnd
    replan: str | None = None
    """Why the executor repaired the plan after this step (None: it did not)."""


@dataclass
class OptionExecutor:
    """Executes the plan for ``task`` in ``domain`` step by step."""

    domain: Domain
    task: str
    subgoal_reward: float = 30.0
    option_step_limit: int = 100
    plan_time_limit: float = 1.0
    choice: PlanChoice = field(default_factory=FirstPlan)
    """which of the planner's plans it runs (hdreprel.agents.plans), told how long each of
    its options took"""
    plan: list[Option] = field(default_factory=list)
    index: int = 0
    option_steps: int = 0
    replans: int = 0
    stuck: bool = False

    @property
    def current(self) -> Option | None:
        """The running option; None when the plan is done or no plan exists."""
        return self.plan[self.index] if self.index < len(self.plan) else None

    def reset(self, facts: Iterable[str]) -> Option | None:
        """Plan from an episode's first facts; returns the first option."""
        self.replans = 0
        self._replan(list(facts), count=False)
        return self.current

    def step(
        self,
        facts: Iterable[str],
        reward: float,
        terminated: bool,
        truncated: bool,
        status: OptionStatus | None = None,
    ) -> OptionStep:
        """Account for one environment step taken by the current option, then move on.

        ``facts`` are the facts after the step; ``reward`` is the environment's; ``status``
        is the current option's over ``facts`` where the caller already asked Prolog for it.
        Returns the option's view of the transition; afterwards ``current`` is the option for
        the next step.
        """
        option = self.current
        if option is None:
            raise RuntimeError("the executor has no option to run: reset it, or end the episode")
        facts = list(facts)
        self.option_steps += 1
        if status is None:
            status = self.domain.option_status(option, facts)
        if status.terminated or terminated:
            # the task being done completes whatever option was running (break_rock's rock
            # vanishes under the agent, so go_to(rock) can only end this way)
            end = OptionEnd.SUBGOAL
        elif not status.applicable:
            end = OptionEnd.FAILED
        elif truncated:
            end = OptionEnd.EPISODE_END
        elif self.option_steps >= self.option_step_limit:
            end = OptionEnd.TIMEOUT
        else:
            end = OptionEnd.RUNNING
        reward_o, terminal = option_return(
            reward,
            end is OptionEnd.SUBGOAL,
            end is OptionEnd.FAILED,
            terminated,
            self.subgoal_reward,
        )
        if end not in (OptionEnd.RUNNING, OptionEnd.EPISODE_END):
            self.choice.ended(self.index, self.option_steps)
        replan = None
        if end is not OptionEnd.RUNNING and not (terminated or truncated):
            replan = self._advance(facts, end)
        return OptionStep(option, reward_o, terminal, end, replan)

    def state_dict(self) -> dict[str, Any]:
        """Where the executor is in its plan (a checkpoint's ``executor``)."""
        return {
            "plan": [(o.name, o.args) for o in self.plan],
            "index": self.index,
            "option_steps": self.option_steps,
            "replans": self.replans,
            "stuck": self.stuck,
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.plan = [Option(n, tuple(a)) for n, a in state["plan"]]
        self.index = state["index"]
        self.option_steps = state["option_steps"]
        self.replans = state["replans"]
        self.stuck = state["stuck"]

    def _advance(self, facts: list[str], end: OptionEnd) -> str | None:
        """Move to the next option, or repair the plan; why it was repaired (None: not)."""
        option = self.plan[self.index]
        if end is OptionEnd.SUBGOAL and self.index + 1 < len(self.plan):
            nxt = self.plan[self.index + 1]
            if self.domain.option_status(nxt, facts).applicable:
                self.index += 1
                self.option_steps = 0
                return None
            reason = f"{option} reached its subgoal, but the next option {nxt} does not apply"
        elif end is OptionEnd.SUBGOAL:
            reason = f"{option} reached its subgoal at the plan's end, but the task is not done"
        elif end is OptionEnd.FAILED:
            reason = f"{option} failed: its operator no longer applies"
        else:
            reason = f"{option} used up its {self.option_step_limit} steps"
        self._replan(facts)
        return reason

    def _replan(self, facts: list[str], count: bool = True) -> None:
        self.replans += int(count)
        self.index = 0
        self.option_steps = 0
        try:
            self.plan = list(
                self.choice.choose(self.domain, facts, self.task, self.plan_time_limit)
            )
            self.stuck = False
        except NoPlanError:
            self.plan = []
            self.stuck = True
