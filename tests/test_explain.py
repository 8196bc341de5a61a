"""Watching a trained agent (hdreprel explain): the traced episode against the environment's
own facts, its JSON lines, its GIF, the probe against a hand computation, and bad input."""

from __future__ import annotations

import json
import re
from collections import deque
from pathlib import Path
from typing import Any

import gymnasium
import numpy as np
import pytest
from PIL import Image
from test_train import tiny

from hdreprel.agents import HDRePReLAgent, greedy_actions
from hdreprel.agents.readback import InputLiteral, option_input
from hdreprel.cli import EXIT_BAD_INPUT, EXIT_RUN, main
from hdreprel.config import EVAL_SEED_BASE
from hdreprel.envs import make_task
from hdreprel.envs.base import DROP, PICK
from hdreprel.envs.taxi import DEPOT_CELLS, DEPOT_NAMES, SIZE, WALL_CELLS
from hdreprel.knowledge import Option, load_domain
from hdreprel.runs.build import make_env
from hdreprel.runs.evaluate import evaluate
from hdreprel.runs.loop import train
from hdreprel.watch.explain import (
    Trace,
    TraceHeader,
    TraceStep,
    WatchedRun,
    format_step,
    open_run,
    trace_episode,
)
from hdreprel.watch.probe import option_graph, probe

STEPS = 40  # traced steps: enough for the option and its input to be checked many times


@pytest.fixture(scope="module")
def taxi_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("explain") / "taxi"
    train(tiny(), out, progress=False)
    return out


@pytest.fixture(scope="module")
def dqn_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("explain") / "dqn"
    train(tiny(agent="dqn", steps=600), out, progress=False)
    return out


@pytest.fixture(scope="module")
def watched(taxi_run: Path) -> WatchedRun:
    return open_run(taxi_run)


@pytest.fixture(scope="module")
def trace(watched: WatchedRun) -> Trace:
    return trace_episode(watched, EVAL_SEED_BASE, STEPS)


def _pattern(literal: str) -> re.Pattern[str]:
    """A literal template as a regular expression: ``_`` stands for any argument."""
    return re.compile(
        "".join("[^,()]+(?:\\([^()]*\\))?" if c == "_" else re.escape(c) for c in literal)
    )


def test_trace_holds_what_the_environment_says(trace: Trace) -> None:
    taxi = load_domain("taxi")
    env = make_task("taxi", "1")
    _, info = env.reset(seed=EVAL_SEED_BASE)
    assert trace.steps[0].plan == tuple(map(str, taxi.plan(info["facts"], "deliver_all")))
    assert trace.options[0] == "pick(p1)"
    for step in trace.steps:
        facts = info["facts"]
        assert step.facts == tuple(sorted(facts))
        assert "@" in step.render and step.render.count("\n") >= 10
        # the running option's input, decoded, is what the facts say
        assert step.inputs and step.option is not None
        for literal in step.inputs:
            if literal.holds:
                assert literal.literal in facts, (step.step, literal)
            else:
                assert not any(_pattern(literal.literal).fullmatch(f) for f in facts)
        (latent,) = step.latent
        assert latent.literal == "img:taxi_at(_)"
        assert latent.truth in facts and latent.truth.startswith("taxi_at(")
        # the action is the greedy one among those the mask allows
        assert step.mask == tuple(int(m) for m in info["action_mask"])
        allowed = [q if m else -np.inf for q, m in zip(step.scores, step.mask, strict=True)]
        assert step.action == int(np.argmax(allowed))
        _, reward, terminated, truncated, info = env.step(step.action)
        assert step.reward == pytest.approx(float(reward))
        # an option that reached its subgoal did, by the domain's beta
        if step.option_end == "subgoal":
            assert terminated or taxi.terminated(step.option, info["facts"])
        else:
            assert step.option_end in ("running", "failed", "timeout", "episode_end")
        if terminated or truncated:
            break
    assert trace.footer.facts == tuple(sorted(info["facts"]))
    assert trace.footer.steps == len(trace.steps)


def test_an_option_that_uses_up_its_steps_is_traced_with_the_replan(watched: WatchedRun) -> None:
    """The tiny run's pick(p1) has not learned to reach p1: each 100 steps the executor gives
    up on it and plans again, and the trace says so where it happened."""
    limit = watched.config.agent.option_step_limit
    trace = trace_episode(watched, EVAL_SEED_BASE, 2 * limit + 50)
    replanned = [step for step in trace.steps if step.replan is not None]
    assert [step.step for step in replanned] == [limit - 1, 2 * limit - 1]
    assert trace.footer.replans == len(replanned)
    for step in replanned:
        assert step.option_end == "timeout"
        assert step.replan == f"pick(p1) used up its {limit} steps"
        after = trace.steps[step.step + 1]
        assert after.plan == step.new_plan == ("pick(p1)", "drop(p1)") and after.running == 0
    assert all(step.new_plan is None for step in trace.steps if step.replan is None)


def test_option_input_reads_back_the_literals_of_a_carried_passenger(
    watched: WatchedRun,
) -> None:
    agent = watched.agent
    assert isinstance(agent, HDRePReLAgent)
    env = make_task("taxi", "1")
    obs, info = env.reset(seed=0, options={"taxi": (3, 2), "passengers": [("taxi", "g")]})
    drop = Option("drop", ("p1",))
    _, vector = agent.abstract_state(drop, obs)
    inputs, latent = option_input(agent.inputs, drop, vector, info["facts"])
    assert [str(i) for i in inputs] == ["at(p1,_)=0", "dest(p1,g)", "in_taxi(p1)"]
    assert [(r.truth, r.literal) for r in latent] == [("taxi_at(cell(3,2))", "img:taxi_at(_)")]


class _Actions(gymnasium.Wrapper[Any, Any, Any, Any]):
    """Records the actions an episode takes."""

    def __init__(self, env: gymnasium.Env[Any, Any]) -> None:
        super().__init__(env)
        self.actions: list[int] = []

    def step(self, action: Any) -> tuple[Any, ...]:
        self.actions.append(int(action))
        return self.env.step(action)


@pytest.mark.parametrize("run", ["taxi_run", "dqn_run"])
def test_explain_traces_the_episode_that_eval_runs(
    run: str, request: pytest.FixtureRequest
) -> None:
    """One stepper: the traced episode is evaluation's on that seed, action for action."""
    watched = open_run(request.getfixturevalue(run))
    trace = trace_episode(watched, EVAL_SEED_BASE)
    env = _Actions(make_env(watched.config))
    result = evaluate(watched.agent, [env], EVAL_SEED_BASE, watched.config.agent.mask_noops)
    assert env.actions == [s.action for s in trace.steps]
    assert result.mean_length == trace.footer.steps
    assert result.mean_return == pytest.approx(trace.footer.episode_return)
    assert result.success_rate == float(trace.footer.end == "done")


def test_json_lines_round_trip(
    taxi_run: Path, trace: Trace, capsys: pytest.CaptureFixture[str]
) -> None:
    assert Trace.from_json_lines(trace.to_json_lines()) == trace
    assert main(["explain", str(taxi_run), "--steps", str(STEPS), "--json"]) == 0
    lines = capsys.readouterr().out.splitlines()
    kinds = [json.loads(line)["kind"] for line in lines]
    assert kinds == ["header", *["step"] * len(trace.steps), "footer"]
    assert Trace.from_json_lines(lines) == trace  # the same greedy episode, the same trace


def test_text_trace_marks_the_running_option_and_the_chosen_action(
    taxi_run: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(["explain", str(taxi_run), "--steps", "2"]) == 0
    out = capsys.readouterr().out
    assert "plan: [pick(p1)] ; drop(p1)" in out
    assert re.search(r"input of pick\(p1\): at\(p1,[rgyb]\)  in_taxi\(p1\)=0", out)
    assert re.search(r"Q-values: .*\[(up|down|left|right|pick|drop) -?\d+\.\d\d\]", out)
    assert "cut off by --steps after 2 steps" in out


def test_gif_has_a_frame_per_step_and_one_for_the_reset(
    taxi_run: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    gif = tmp_path / "episode.gif"
    assert main(["explain", str(taxi_run), "--steps", "6", "--json", "--gif", str(gif)]) == 0
    footer = json.loads(capsys.readouterr().out.splitlines()[-1])
    with Image.open(gif) as picture:
        assert picture.n_frames == footer["steps"] + 1 == 7


def test_baseline_trace_has_q_values_and_the_grounding_reading(dqn_run: Path) -> None:
    trace = trace_episode(open_run(dqn_run), EVAL_SEED_BASE, 3)
    assert trace.header.agent == "dqn" and trace.footer.replans is None
    for step in trace.steps:
        assert step.plan == () and step.option is None and step.inputs == ()
        assert len(step.scores) == 6
        (latent,) = step.latent
        assert latent.read is not None and latent.truth in step.facts


def _grid_distances(target: tuple[int, int]) -> dict[tuple[int, int], int]:
    """Moves from each taxi cell to ``target``, by hand: walls block, the grid's edge too."""
    distances = {target: 0}
    queue = deque([target])
    while queue:
        r, c = queue.popleft()
        for dr, dc in ((-1, 0), (1, 0), (0, -1), (0, 1)):
            n = (r + dr, c + dc)
            inside = 0 <= n[0] < SIZE and 0 <= n[1] < SIZE
            if inside and n not in WALL_CELLS and n not in distances:
                distances[n] = distances[(r, c)] + 1
                queue.append(n)
    return distances


def test_probe_matches_a_direct_computation(watched: WatchedRun) -> None:
    agent = watched.agent
    assert isinstance(agent, HDRePReLAgent)
    maps = 2
    result = probe(agent, make_task("taxi", "1"), maps, EVAL_SEED_BASE, mask_noops=True)
    expected = {"pick/1": [0, 0], "drop/1": [0, 0]}
    read = [0, 0]
    moves = ((-1, 0), (1, 0), (0, -1), (0, 1))  # up, down, left, right
    for m in range(maps):
        env = make_task("taxi", "1")
        _, info = env.reset(seed=EVAL_SEED_BASE + m)
        (at,) = [f for f in info["facts"] if f.startswith("at(")]
        (dest,) = [f for f in info["facts"] if f.startswith("dest(")]
        pickup, goal = at[-2], dest[-2]
        for lifted, start, target, finish in (
            ("pick/1", pickup, pickup, PICK),
            ("drop/1", "taxi", goal, DROP),
        ):
            depot = DEPOT_CELLS[DEPOT_NAMES.index(target)]
            distances = _grid_distances(depot)
            for cell in distances:
                obs, info = env.reset(options={"taxi": cell, "passengers": [(start, goal)]})
                controller = agent.greedy()
                controller.reset(obs, info)
                dqn, image, vector = controller.policy_input(obs)
                (action,) = greedy_actions(dqn, [image], [vector], [info["action_mask"]])
                if cell == depot:
                    right = {finish}
                else:
                    right = set()
                    for a, (dr, dc) in enumerate(moves):
                        n = (cell[0] + dr, cell[1] + dc)
                        if distances.get(n, -1) == distances[cell] - 1:
                            right.add(a)
                expected[lifted][0] += 1
                expected[lifted][1] += int(action) in right
                if lifted == "pick/1":  # the grounding network's reading, once per cell
                    assert agent.grounder is not None
                    classes = agent.grounder.read_classes(obs["image"][None])[0]
                    read[0] += 1
                    read[1] += int(classes[0] == cell[0] * SIZE + cell[1])
    got = {o.option: [o.pairs, o.agree] for o in result.options}
    assert got == expected
    assert [(g.field, g.pairs, g.correct) for g in result.grounding] == [("taxi_at(_)", *read)]


def test_option_graph_walks_round_what_blocks() -> None:
    craft = load_domain("craftworld")
    env = make_task("craftworld", "make_bread")
    objects = {"axe": [(0, 4)], "rock": [(0, 2)], "tree": [(1, 2)], "wheat": [(5, 5)]}
    env.reset(seed=0, options={"agent": (0, 0), "objects": objects})
    graph = option_graph(craft, env.unwrapped, Option("go_to", ("axe",)))  # type: ignore[arg-type]
    assert (0, 2) not in graph.observations and (1, 2) not in graph.observations
    assert graph.distances[(0, 3)] == 1 and graph.best[(0, 3)] == {3}  # right, onto the axe
    # round the rock and the tree below it: right, down twice, right twice, up twice, right
    assert graph.distances[(0, 0)] == 8
    assert graph.best[(0, 1)] == {1} and graph.best[(2, 2)] == {3}
    assert env.unwrapped.agent_cell == (0, 0)  # type: ignore[attr-defined]
    # pick(axe) applies on the axe's cell only, where picking ends it
    pick = option_graph(craft, env.unwrapped, Option("pick", ("axe",)))  # type: ignore[arg-type]
    assert pick.probed_cells() == [(0, 4)] and pick.best[(0, 4)] == {PICK}


def test_place_agent_is_a_reset_with_the_agent_there() -> None:
    env = make_task("taxi", "1")
    env.reset(seed=3, options={"taxi": (4, 4), "passengers": [("r", "b")]})
    placed, info = env.unwrapped.place_agent((6, 6))  # type: ignore[attr-defined]
    fresh, fresh_info = make_task("taxi", "1").reset(
        options={"taxi": (6, 6), "passengers": [("r", "b")]}
    )
    assert all(np.array_equal(placed[k], fresh[k]) for k in placed)
    assert info["facts"] == fresh_info["facts"]
    with pytest.raises(ValueError, match="wall"):
        env.unwrapped.place_agent((0, 3))  # type: ignore[attr-defined]
    craft = make_task("craftworld", "make_bread")
    craft.reset(seed=0, options={"agent": (0, 0), "objects": {"rock": [(0, 2)], "axe": [(5, 5)]}})
    cells = craft.unwrapped.agent_cells()  # type: ignore[attr-defined]
    assert (0, 2) not in cells and (5, 5) in cells and len(cells) == 99
    with pytest.raises(ValueError, match="cannot stand"):
        craft.unwrapped.place_agent((0, 2))  # type: ignore[attr-defined]


def _one_line_error(capsys: pytest.CaptureFixture[str], argv: list[str], status: int) -> str:
    assert main(argv) == status
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Traceback" not in err, err
    return err


def test_bad_input_says_one_line(
    taxi_run: Path, dqn_run: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    err = _one_line_error(capsys, ["explain", str(tmp_path)], EXIT_RUN)
    assert "not a run folder" in err
    err = _one_line_error(capsys, ["explain", str(taxi_run), "--checkpoint", "step_7"], EXIT_RUN)
    assert "no checkpoint 'step_7'" in err and "latest" in err
    err = _one_line_error(capsys, ["explain", str(dqn_run), "--passengers", "5"], EXIT_BAD_INPUT)
    assert "the dqn agent" in err and "27 entries" in err
    gif = tmp_path / "missing" / "x.gif"
    err = _one_line_error(capsys, ["explain", str(taxi_run), "--gif", str(gif)], EXIT_BAD_INPUT)
    assert "does not exist" in err
    err = _one_line_error(
        capsys, ["explain", str(taxi_run), "--gif", str(tmp_path)], EXIT_BAD_INPUT
    )
    assert "is a folder" in err


def _step(option: str, inputs: tuple[InputLiteral, ...]) -> TraceStep:
    """A traced step of ``option`` with ``inputs``, the rest made up."""
    return TraceStep(
        0, "", (), (option,), 0, inputs, (), (0.0,) * 6, None, 4, -1.0, "running", None, None
    )


HEADER = TraceHeader(
    "run", "garden", "water_all", "hdreprel", "latest", 0, 0, {}, False,
    ("up", "down", "left", "right", "fill", "pour"), "Q-values",
)  # fmt: skip


@pytest.mark.parametrize(
    ("option", "inputs", "lines"),
    [
        # the argument's own fields, then the others that hold and how many do not
        ("pour(p1)", (InputLiteral(1, "at(p1,cell(2,3))", True, True),
                      InputLiteral(3, "watered(p1)", False, True),
                      InputLiteral(0, "at(well,cell(0,0))", True, False),
                      InputLiteral(4, "watered(p2)", False, False)),
         ["input of pour(p1): at(p1,cell(2,3))  watered(p1)=0",
          "  and: at(well,cell(0,0))  (1 absent)"]),
        # no argument: the other fields on the first line
        ("fill", (InputLiteral(0, "at(well,cell(0,0))", True, False),),
         ["input of fill: at(well,cell(0,0))"]),
        ("fill", (InputLiteral(0, "at(well,cell(0,0))", True, False),
                  InputLiteral(3, "watered(p1)", False, False)),
         ["input of fill: at(well,cell(0,0))  (1 absent)"]),
        ("fill", (InputLiteral(3, "watered(p1)", False, False),),
         ["input of fill: (1 absent)"]),
        ("fill", (), ["input of fill: (no structured input)"]),
    ],
)  # fmt: skip
def test_the_input_line_of_an_option_with_or_without_arguments(
    option: str, inputs: tuple[InputLiteral, ...], lines: list[str]
) -> None:
    text = format_step(_step(option, inputs), HEADER).splitlines()
    start = text.index(f"plan: [{option}]") + 1
    assert text[start : start + len(lines)] == lines
    assert text[start + len(lines)].startswith("Q-values: ")
    assert text[-1] == "action fill, reward -1.00; " + option + ": running"
