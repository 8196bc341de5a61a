"""``--plan-choice``: the planner enumerates its alternatives, and the agent ranks them by the
steps its own options took (hdreprel.agents.plans)."""

from __future__ import annotations

import pytest

from hdreprel.agents.executor import OptionEnd, OptionExecutor
from hdreprel.agents.plans import FirstPlan, LearnedPlan, OptionCosts, cost_keys, plan_choice_for
from hdreprel.config import TrainConfig
from hdreprel.errors import ConfigError
from hdreprel.knowledge import Option, load_domain

TWO = ["at(p1,r)", "dest(p1,g)", "at(p2,y)", "dest(p2,b)", "taxi_at(cell(3,3))"]
THREE = [*TWO, "at(p3,g)", "dest(p3,y)"]


def test_the_planner_enumerates_its_alternatives_first_plan_first() -> None:
    taxi = load_domain("taxi")
    alternatives, complete = taxi.alternatives(THREE, "deliver_all", 24)
    assert complete and len(alternatives) == 6  # the orderings of three passengers
    assert alternatives[0].plan == taxi.plan(THREE, "deliver_all")
    assert len({a.plan for a in alternatives}) == 6
    first = alternatives[0]
    # what each option is keyed on: the predicted facts that name its argument, as roles
    assert first.contexts[0] == ("at(P1,r)", "dest(P1,g)")
    assert first.contexts[1] == ("dest(P1,g)", "in_taxi(P1)")
    cut, complete = taxi.alternatives(THREE, "deliver_all", 2)
    assert not complete and [a.plan for a in cut] == [a.plan for a in alternatives[:2]]


def test_with_nothing_measured_the_learned_choice_is_the_first_plan() -> None:
    taxi = load_domain("taxi")
    choice = LearnedPlan(explore=0.0)
    assert choice.choose(taxi, TWO, "deliver_all", 1.0) == taxi.plan(TWO, "deliver_all")


def test_the_cheaper_order_wins_once_measured_and_the_greedy_view_learns_nothing() -> None:
    taxi = load_domain("taxi")
    choice = LearnedPlan(explore=0.0)
    (first, second), _ = taxi.alternatives(TWO, "deliver_all", 24)
    assert choice.choose(taxi, TWO, "deliver_all", 1.0) == first.plan
    for i, steps in enumerate((10, 20, 10, 20)):  # p1 first: 60 steps
        choice.ended(i, steps)
    # an order never run is costed at what its options took elsewhere: a tie, the first wins
    assert choice.choose(taxi, TWO, "deliver_all", 1.0) == first.plan
    for i, steps in enumerate((5, 5, 5, 5)):  # p2 first, as an exploring episode ran it
        choice.costs.add(cost_keys(second, i), steps)
    assert choice.choose(taxi, TWO, "deliver_all", 1.0) == second.plan
    greedy = choice.greedy()
    assert greedy.choose(taxi, TWO, "deliver_all", 1.0) == second.plan
    greedy.ended(0, 1000)  # the greedy policy measures nothing
    assert choice.choose(taxi, TWO, "deliver_all", 1.0) == second.plan
    restored = LearnedPlan()
    restored.load_state_dict(choice.state_dict())
    assert restored.costs == choice.costs and restored.chosen == choice.chosen


def test_training_explores_the_alternatives() -> None:
    taxi = load_domain("taxi")
    choice = plan_choice_for("learned", seed=3)
    chosen = {choice.choose(taxi, THREE, "deliver_all", 1.0) for _ in range(200)}
    assert len(chosen) == 6  # every ordering, now and then
    greedy = choice.greedy()
    assert {greedy.choose(taxi, THREE, "deliver_all", 1.0) for _ in range(20)} == {
        taxi.plan(THREE, "deliver_all")
    }


def test_an_option_is_keyed_on_the_option_before_it() -> None:
    taxi = load_domain("taxi")
    (alternative, *_), _ = taxi.alternatives(TWO, "deliver_all", 24)
    specific, without, lifted = cost_keys(alternative, 1)
    assert specific == (
        "drop/1",
        ("dest(P1,g)", "in_taxi(P1)"),
        ("pick/1", ("at(P1,r)", "dest(P1,g)")),
    )
    assert without == ("drop/1", ("dest(P1,g)", "in_taxi(P1)")) and lifted == ("drop/1",)
    assert cost_keys(alternative, 0)[0][2] == ("start",)


def test_the_executor_tells_its_choice_how_long_each_option_took() -> None:
    taxi = load_domain("taxi")
    choice = LearnedPlan(explore=0.0)
    executor = OptionExecutor(taxi, "deliver_all", choice=choice)
    executor.reset(TWO)
    assert executor.current == Option("pick", ("p1",))
    facts = list(TWO)
    for _ in range(3):
        assert executor.step(facts, -1.0, False, False).end is OptionEnd.RUNNING
    boarded = [f for f in facts if f != "at(p1,r)"] + ["in_taxi(p1)"]
    assert executor.step(boarded, -1.0, False, False).end is OptionEnd.SUBGOAL
    (key, *_) = cost_keys(choice.chosen, 0)  # type: ignore[arg-type]
    assert choice.costs.counts[key] == 1 and choice.costs.means[key] == 4.0


def test_plan_choice_is_a_checked_config_field() -> None:
    assert isinstance(plan_choice_for("first", 0), FirstPlan)
    assert TrainConfig.of(plan_choice="learned").agent.plan_choice == "learned"
    with pytest.raises(ConfigError, match="plan_choice"):
        TrainConfig.of(plan_choice="best")


def test_where_options_name_cells_a_key_takes_their_distance() -> None:
    office = load_domain("office")
    facts = ["at(coffee,cell(1,2))", "at(mail,cell(7,5))", "at(office,cell(0,7))",
             "agent_at(cell(4,4))"]  # fmt: skip
    (first, *_), _ = office.alternatives(facts, "deliver_both", 24)
    assert first.start == ((4, 4),) and first.cells[2] == ((7, 5),)
    # go_to(coffee) from the agent's start: 3 + 2 cells apart
    assert cost_keys(first, 0)[1] == ("go_to/1", "start", ("cells apart", 5))
    # go_to(mail) after pick(coffee) at (1,2): 6 + 3 cells apart, whichever cells they are
    assert cost_keys(first, 2)[1] == ("go_to/1", "pick/1", ("cells apart", 9))
    # a distance measured on other cells costs this pair, before any mean of go_to's
    costs = OptionCosts()
    costs.add([("go_to/1", "pick/1", ("cells apart", 9))], 11)
    costs.add([("go_to/1",)], 40)
    assert costs.estimate(cost_keys(first, 2)) == 11.0
    taxi = load_domain("taxi")
    (alternative, *_), _ = taxi.alternatives(TWO, "deliver_all", 24)
    assert len(cost_keys(alternative, 1)) == 3  # depots are no cells: no distance key
