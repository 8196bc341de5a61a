"""Hindsight subgoals on hand-made runs: which goals each step gets, and what it earns."""

from __future__ import annotations

import numpy as np

from hdreprel.agents.hindsight import Drawn, HindsightSegment, SegmentStep


def cell(r: int, c: int) -> np.ndarray:
    return np.array([(r + 1) / 10, (c + 1) / 10], dtype=np.float32)


def step(before: np.ndarray, after: np.ndarray, *targets: str) -> SegmentStep:
    objects = np.array([0.5, 0.5, 0.9, 0.9], dtype=np.float32)  # objects "a" and "b"
    slots = {"a": slice(0, 2), "b": slice(2, 4)}
    replayed = tuple((t, slots[t], None) for t in targets or ("b",))
    return SegmentStep(objects, objects, None, None, None, None, 3, -1.0, before, after, replayed)


def test_a_goal_where_the_agent_stood_before_the_step_is_skipped() -> None:
    """A -> B -> A: step 0 gets goal B (reached) but not A (the option would have ended
    before it); step 1 gets A (reached)."""
    a, b = cell(0, 0), cell(0, 1)
    segment = HindsightSegment(per_step=2)
    segment.add(step(a, b))
    segment.add(step(b, a))
    out = list(segment.relabel(30.0))
    assert segment.steps == []
    assert [(r.reward, r.done) for r in out] == [(29.0, True), (29.0, True)]
    np.testing.assert_array_equal(out[0].objects[2:], b)
    np.testing.assert_array_equal(out[1].next_objects[2:], a)
    for r in out:  # only the target moved
        np.testing.assert_array_equal(r.objects[:2], [0.5, 0.5])


def test_goals_spread_over_the_rest_of_the_run() -> None:
    """Five steps along a row, 3 goals per step: where the step itself ends, the middle and
    the end of the rest of the run; only the first is reached by the step."""
    cells = [cell(0, c) for c in range(6)]
    segment = HindsightSegment(per_step=3)
    for c in range(5):
        segment.add(step(cells[c], cells[c + 1]))
    out = list(segment.relabel(30.0))
    goals = [(round(float(r.objects[3]) * 10) - 1, r.done) for r in out]
    # (column of the goal, reached by the step), step by step; step 1's middle goal is
    # step round(2.5) = 2's
    assert goals == [
        *[(1, True), (3, False), (5, False)],
        *[(2, True), (3, False), (5, False)],
        *[(3, True), (4, False), (5, False)],
        *[(4, True), (5, False)],
        *[(5, True)],
    ]


def test_goals_go_to_the_groundings_in_turn() -> None:
    """Step 0 may be replayed for a and b, step 1 for none (its goal still serves step 0)."""
    cells = [cell(0, c) for c in range(3)]
    segment = HindsightSegment(per_step=2)
    segment.add(step(cells[0], cells[1], "a", "b"))
    segment.add(step(cells[1], cells[2])._replace(targets=()))
    out = list(segment.relabel(30.0))
    assert [(r.grounding, r.done) for r in out] == [("a", True), ("b", False)]
    np.testing.assert_allclose(out[0].objects, [*cells[1], 0.9, 0.9])  # a moved to goal 1
    np.testing.assert_allclose(out[1].objects, [0.5, 0.5, *cells[2]])  # b to goal 2


def test_a_reach_reward_replaces_the_steps_own_where_given() -> None:
    a, b = cell(0, 0), cell(0, 1)
    segment = HindsightSegment(per_step=1)
    segment.add(step(a, b)._replace(targets=(("b", slice(2, 4), 29.0),)))
    (out,) = segment.relabel(30.0)
    assert (out.reward, out.done) == (59.0, True)


def drawn_step(before: np.ndarray, after: np.ndarray) -> SegmentStep:
    """A step on a 1x10x10 image with an obstacle "a" (drawn 1.0) at (5, 5) and an object
    "b" (not drawn) at (0, 2); the agent (0.5) goes from ``before`` to ``after``."""
    objects = np.array([*cell(5, 5), *cell(0, 2)], dtype=np.float32)
    images = []
    for agent in (before, after):
        image = np.zeros((1, 10, 10), dtype=np.float32)
        image[0, 5, 5] = 1.0
        r, c = (round(float(x) * 10) - 1 for x in agent)
        image[0, r, c] = 0.5
        images.append(image)
    drawn = Drawn(10, np.array([[0, 1], [2, 3]]))
    return SegmentStep(
        objects,
        objects,
        images[0],
        images[1],
        None,
        None,
        3,
        -1.0,
        before,
        after,
        (("a", slice(0, 2), 29.0, drawn),),
    )


def test_a_drawn_argument_moves_its_pixel_and_never_onto_another_object() -> None:
    """(0, 0) -> (0, 1) -> (0, 2) -> (0, 3): the obstacle's pixel moves with it, and a step
    that walks into it finds it gone (a broken rock); the goal (0, 2), where "b" lies, is
    never used."""
    cells = [cell(0, c) for c in range(4)]
    segment = HindsightSegment(per_step=3)
    for c in range(3):
        segment.add(drawn_step(cells[c], cells[c + 1]))
    out = list(segment.relabel(30.0))
    goals = [(round(float(r.objects[1]) * 10) - 1, r.done, r.reward) for r in out]
    assert goals == [(1, True, 59.0), (3, False, -1.0), (3, False, -1.0), (3, True, 59.0)]
    first, second = out[0], out[1]
    assert first.image is not None and first.next_image is not None
    assert (first.image[0, 5, 5], first.image[0, 0, 1], first.image[0, 0, 0]) == (0, 1.0, 0.5)
    assert (first.next_image[0, 5, 5], first.next_image[0, 0, 1]) == (0, 0.5)  # broken
    assert first.next_image.sum() == 0.5
    assert second.image is not None and second.next_image is not None
    assert (second.image[0, 0, 3], second.next_image[0, 0, 3], second.next_image[0, 5, 5]) == (
        1.0,
        1.0,
        0.0,
    )
