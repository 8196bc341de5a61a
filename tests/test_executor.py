"""The option executor (subgoal rewards, replanning) and the merge module's input selection."""

from __future__ import annotations

import numpy as np
import pytest

from hdreprel.agents.executor import OptionEnd, OptionExecutor, option_return
from hdreprel.agents.inputs import AbstractionInputs
from hdreprel.envs import make_task
from hdreprel.envs.base import DOWN, LEFT, PICK, RIGHT, UP
from hdreprel.knowledge import Domain, Option, load_domain


@pytest.fixture
def taxi() -> Domain:
    return load_domain("taxi")


def test_def_2_reward_and_terminal() -> None:
    """R_o = R + t_R where the step reaches beta; terminal there, where the option fails and
    at the task's end; a step cut off (step budget, truncation) is none of them."""
    assert option_return(-1.0, True, False, False, 30.0) == (29.0, True)
    assert option_return(-1.0, False, True, False, 30.0) == (-1.0, True)
    assert option_return(-1.0, False, False, True, 30.0) == (-1.0, True)
    assert option_return(-1.0, False, False, False, 30.0) == (-1.0, False)


def test_subgoal_reward_and_next_option(taxi: Domain) -> None:
    env = make_task("taxi", "1")
    _, info = env.reset(seed=0, options={"taxi": (0, 1), "passengers": [("r", "g")]})
    executor = OptionExecutor(taxi, "deliver_all", subgoal_reward=30.0)
    assert executor.reset(info["facts"]) == Option("pick", ("p1",))
    _, reward, terminated, truncated, info = env.step(LEFT)
    step = executor.step(info["facts"], float(reward), terminated, truncated)
    assert step.end is OptionEnd.RUNNING and step.reward == pytest.approx(-0.1)
    _, reward, terminated, truncated, info = env.step(PICK)
    step = executor.step(info["facts"], float(reward), terminated, truncated)
    # R_o = t_R + R on the step that reaches beta(o); absorbing
    assert step.end is OptionEnd.SUBGOAL and step.terminal
    assert step.reward == pytest.approx(30.0 + 10.0 - 0.1)
    assert executor.current == Option("drop", ("p1",)) and executor.replans == 0
    assert step.replan is None


def test_replan_after_wrong_boarding(taxi: Domain) -> None:
    env = make_task("taxi", "2")
    _, info = env.reset(seed=0, options={"taxi": (0, 7), "passengers": [("r", "y"), ("g", "b")]})
    executor = OptionExecutor(taxi, "deliver_all")
    assert executor.reset(info["facts"]) == Option("pick", ("p1",))
    _, reward, terminated, truncated, info = env.step(PICK)  # boards p2, not p1
    assert "in_taxi(p2)" in info["facts"]
    step = executor.step(info["facts"], float(reward), terminated, truncated)
    assert step.option == Option("pick", ("p1",))
    assert step.end is OptionEnd.FAILED and step.terminal and step.reward == pytest.approx(9.9)
    assert executor.replans == 1
    assert step.replan == "pick(p1) failed: its operator no longer applies"
    assert executor.plan == [
        Option("drop", ("p2",)),
        Option("pick", ("p1",)),
        Option("drop", ("p1",)),
    ]


def test_option_timeout_replans_without_terminal(taxi: Domain) -> None:
    env = make_task("taxi", "1")
    _, info = env.reset(seed=0, options={"taxi": (3, 3), "passengers": [("r", "g")]})
    executor = OptionExecutor(taxi, "deliver_all", option_step_limit=3)
    executor.reset(info["facts"])
    ends = []
    for action in (UP, DOWN, UP):
        _, reward, terminated, truncated, info = env.step(action)
        ends.append(executor.step(info["facts"], float(reward), terminated, truncated))
    assert [s.end for s in ends] == [OptionEnd.RUNNING, OptionEnd.RUNNING, OptionEnd.TIMEOUT]
    assert not ends[-1].terminal
    assert executor.current == Option("pick", ("p1",)) and executor.option_steps == 0
    assert [s.replan for s in ends] == [None, None, "pick(p1) used up its 3 steps"]


def test_task_done_completes_the_running_option() -> None:
    craft = load_domain("craftworld")
    env = make_task("craftworld", "break_rock")
    layout = {"agent": (0, 0), "holding": "hammer", "objects": {"rock": [(0, 1)]}}
    _, info = env.reset(seed=0, options=layout)
    executor = OptionExecutor(craft, "break_rock")
    assert executor.reset(info["facts"]) == Option("go_to", ("rock",))
    _, reward, terminated, truncated, info = env.step(RIGHT)
    assert terminated
    step = executor.step(info["facts"], float(reward), terminated, truncated)
    assert step.end is OptionEnd.SUBGOAL and step.reward == pytest.approx(float(reward) + 30)


def test_no_plan_stops_the_executor(taxi: Domain) -> None:
    craft = load_domain("craftworld")
    executor = OptionExecutor(craft, "make_bread")
    assert executor.reset(["agent_at(cell(0,0))", "at(wheat,cell(2,2))"]) is None
    assert executor.stuck
    with pytest.raises(RuntimeError, match="no option to run"):
        executor.step([], 0.0, False, False)


def test_drop_layouts_match_across_passengers(taxi: Domain) -> None:
    inputs = AbstractionInputs(taxi, slots=3)
    d1, d3 = Option("drop", ("p1",)), Option("drop", ("p3",))
    assert inputs.spec(d1) == inputs.spec(d3)
    assert inputs.spec(d1).uses_image and inputs.spec(d1).vector_dim == 9
    objects = np.zeros(27, dtype=np.float32)
    objects[18 + 2] = 1.0  # p3 waits at y
    objects[18 + 5 + 1] = 1.0  # p3 wants g
    objects[0] = objects[5 + 3] = 1.0  # p1 at r, wants b: must not leak into drop(p3)
    x3 = inputs.select(d3, objects)
    x1 = inputs.select(d1, objects)
    # role-first: at(P,_) one-hot, dest(P,_) one-hot, in_taxi(P)
    np.testing.assert_array_equal(x3, [0, 0, 1, 0, 0, 1, 0, 0, 0])
    np.testing.assert_array_equal(x1, [1, 0, 0, 0, 0, 0, 0, 1, 0])


def test_layouts_extend_to_more_passengers(taxi: Domain) -> None:
    inputs = AbstractionInputs(taxi, slots=7)
    assert inputs.spec(Option("pick", ("p7",))).vector_dim == 5
    np.testing.assert_array_equal(inputs.entries(Option("pick", ("p7",))), [54, 55, 56, 57, 58])


def test_craftworld_pick_needs_no_image() -> None:
    inputs = AbstractionInputs(load_domain("craftworld"), slots=3)
    assert inputs.spec(Option("pick", ("axe",))) == inputs.spec(Option("pick", ("hammer",)))
    assert not inputs.spec(Option("pick", ("axe",))).uses_image
    go_to = inputs.spec(Option("go_to", ("wheat",)))
    # the wheat's three slots, then the holdable types' and the obstacles' (typed closure)
    assert go_to.uses_image and go_to.vector_dim == 6 + 30


def test_argument_marks_say_which_object_go_to_heads_for() -> None:
    craft = load_domain("craftworld")
    marked = AbstractionInputs(craft, slots=3, argument_marks=True)
    plain = AbstractionInputs(craft, slots=3)
    axe, wheat = Option("go_to", ("axe",)), Option("go_to", ("wheat",))
    assert marked.spec(axe) == marked.spec(wheat)
    # one mark per field after the role's: rock, hammer, tree, axe and wood, 3 slots each
    assert marked.spec(axe).vector_dim == plain.spec(axe).vector_dim + 15
    objects = np.linspace(0.1, 0.9, 48, dtype=np.float32)
    for option, first in ((axe, 9), (wheat, None)):
        x = marked.select(option, objects)
        np.testing.assert_array_equal(x[:-15], plain.select(option, objects))
        expected = np.zeros(15, dtype=np.float32)
        if first is not None:
            expected[first : first + 3] = 1.0  # the three instance slots of the argument's type
        np.testing.assert_array_equal(x[-15:], expected)


def test_taxi_inputs_have_no_argument_marks(taxi: Domain) -> None:
    marked = AbstractionInputs(taxi, slots=3, argument_marks=True)
    objects = np.arange(27, dtype=np.float32)
    for option in (Option("drop", ("p2",)), Option("pick", ("p3",))):
        assert marked.spec(option) == AbstractionInputs(taxi, slots=3).spec(option)
        np.testing.assert_array_equal(
            marked.select(option, objects), objects[marked.entries(option)]
        )
