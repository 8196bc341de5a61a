"""The office world, the third domain: its env against a reference model written from its
rules, its domain file's plans and closures through the bridge, and a real training run of it
as a domain outside the package (``hdreprel train --domain /elsewhere/office.pl``)."""

from __future__ import annotations

import json
import re
from collections import deque
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from hypothesis import HealthCheck, event, given, note, settings
from hypothesis import strategies as st

from hdreprel.cli import EXIT_BAD_INPUT, main
from hdreprel.config import TrainConfig
from hdreprel.declarations import load_declaration
from hdreprel.envs import OfficeEnv, make_task
from hdreprel.knowledge import load_domain
from hdreprel.paths import domains_dir

UP, DOWN, LEFT, RIGHT, PICK, DROP = range(6)
MOVES = {UP: (-1, 0), DOWN: (1, 0), LEFT: (0, -1), RIGHT: (0, 1)}
SIZE = 9
# The map of the class docstring, written out again here rather than imported.
WALLS = {(0, 4), (1, 4), (3, 4), (5, 4), (7, 4), (8, 4), (4, 0), (4, 1), (4, 3), (4, 4), (4, 5)}
WALLS |= {(4, 7), (4, 8)}
DECORATIONS = {(1, 1), (3, 7), (5, 1), (7, 7)}
DOORWAYS = {(2, 4), (4, 2), (4, 6), (6, 4)}
FLOOR = [(r, c) for r in range(SIZE) for c in range(SIZE) if (r, c) not in WALLS]
ITEMS = ("coffee", "mail")
TASK_ITEMS = {"deliver_coffee": {"coffee"}, "deliver_mail": {"mail"}, "deliver_both": set(ITEMS)}
CELL = r"cell\((\d),(\d)\)"

Cell = tuple[int, int]


@dataclass(frozen=True)
class OfficeState:
    """An office state read from facts: the agent's cell, the office's, and each item's
    ``("at", cell)``, ``"held"`` or ``"delivered"``."""

    agent: Cell
    office: Cell
    items: tuple[tuple[str, Any], ...]

    @staticmethod
    def from_facts(facts: frozenset[str]) -> OfficeState:
        agent, office, items = [], [], {}
        for fact in facts:
            if m := re.fullmatch(rf"agent_at\({CELL}\)", fact):
                agent.append((int(m[1]), int(m[2])))
            elif m := re.fullmatch(rf"at\(office,{CELL}\)", fact):
                office.append((int(m[1]), int(m[2])))
            elif m := re.fullmatch(rf"at\((coffee|mail),{CELL}\)", fact):
                items.setdefault(m[1], []).append(("at", (int(m[2]), int(m[3]))))
            elif m := re.fullmatch(r"holding\((coffee|mail)\)", fact):
                items.setdefault(m[1], []).append("held")
            elif m := re.fullmatch(r"delivered\((coffee|mail)\)", fact):
                items.setdefault(m[1], []).append("delivered")
            else:
                raise AssertionError(f"fact outside the office vocabulary: {fact!r}")
        assert len(agent) == 1 and len(office) == 1, facts
        assert sorted(items) == list(ITEMS) and all(len(v) == 1 for v in items.values()), facts
        return OfficeState(agent[0], office[0], tuple((k, v[0]) for k, v in sorted(items.items())))

    def where(self, item: str) -> Any:
        return dict(self.items)[item]

    def facts(self) -> frozenset[str]:
        out = {f"agent_at(cell({self.agent[0]},{self.agent[1]}))"}
        out.add(f"at(office,cell({self.office[0]},{self.office[1]}))")
        for item, where in self.items:
            if where == "held":
                out.add(f"holding({item})")
            elif where == "delivered":
                out.add(f"delivered({item})")
            else:
                out.add(f"at({item},cell({where[1][0]},{where[1][1]}))")
        return frozenset(out)


def office_model(state: OfficeState, action: int, task: str) -> tuple[OfficeState, float, bool]:
    """The next state, reward and termination by the rules of the class docstring."""
    items = dict(state.items)
    if action in MOVES:
        row, col = state.agent[0] + MOVES[action][0], state.agent[1] + MOVES[action][1]
        if not (0 <= row < SIZE and 0 <= col < SIZE) or (row, col) in WALLS:
            return state, -1.0, False
        reward = -1.0 - (10.0 if (row, col) in DECORATIONS else 0.0)
        if (row, col) == state.office:
            items = {k: "delivered" if v == "held" else v for k, v in items.items()}
        done = all(items[i] == "delivered" for i in TASK_ITEMS[task])
        done = done and items != dict(state.items)  # only a delivery ends the episode
        moved = replace(state, agent=(row, col), items=tuple(sorted(items.items())))
        return moved, reward + (30.0 if done else 0.0), done
    if action == PICK:
        lying = [k for k, v in items.items() if v == ("at", state.agent)]
        if lying:
            items[lying[0]] = "held"
            return replace(state, items=tuple(sorted(items.items()))), -1.0, False
    return state, -1.0, False


def decode_office(obs: dict[str, np.ndarray]) -> frozenset[str]:
    """The facts an observation states: the image's agent cell, the vector's objects."""
    image, vector = obs["image"], obs["objects"]
    assert image.shape == (1, SIZE, SIZE) and vector.shape == (8,)
    (agent,) = [(int(r), int(c)) for r, c in zip(*np.nonzero(image[0] == 0.5), strict=True)]
    drawn = {(int(r), int(c)) for r, c in zip(*np.nonzero(image[0] == 1.0), strict=True)}
    assert drawn == (WALLS | DECORATIONS) - {agent}
    assert np.count_nonzero(image) == len(WALLS | DECORATIONS) + (agent not in DECORATIONS)
    facts = {f"agent_at(cell({agent[0]},{agent[1]}))"}
    for i, name in enumerate(("coffee", "mail", "office")):
        row_code, col_code = vector[2 * i : 2 * i + 2]
        if row_code > 0:
            row, col = round(row_code * SIZE) - 1, round(col_code * SIZE) - 1
            assert row_code == np.float32((row + 1) / SIZE), row_code
            facts.add(f"at({name},cell({row},{col}))")
        elif row_code == -1:
            assert col_code == -1 and name != "office"
            facts.add(f"holding({name})")
        else:
            assert row_code == col_code == 0 and name != "office" and vector[6 + i] == 1
            facts.add(f"delivered({name})")
        if name != "office":
            assert vector[6 + i] == (row_code == 0)
    return frozenset(facts)


def path_to(start: Cell, goal: Cell) -> list[int]:
    """A shortest list of moves from ``start`` to ``goal`` over the floor, decorations last
    resort (a breadth-first search that never enters one)."""
    parents: dict[Cell, tuple[Cell, int] | None] = {start: None}
    queue = deque([start])
    while queue:
        cell = queue.popleft()
        if cell == goal:
            moves = []
            while (step := parents[cell]) is not None:
                cell, move = step
                moves.append(move)
            return moves[::-1]
        for move, (dr, dc) in MOVES.items():
            nxt = (cell[0] + dr, cell[1] + dc)
            ok = 0 <= nxt[0] < SIZE and 0 <= nxt[1] < SIZE and nxt not in WALLS
            if ok and nxt not in parents and (nxt not in DECORATIONS or nxt == goal):
                parents[nxt] = (cell, move)
                queue.append(nxt)
    raise AssertionError(f"no path from {start} to {goal}")


def office_guide(state: OfficeState, task: str) -> int:
    """Fetch the task's items in order, then walk into the office."""
    for item in sorted(TASK_ITEMS[task]):
        where = state.where(item)
        if isinstance(where, tuple):
            return PICK if where[1] == state.agent else path_to(state.agent, where[1])[0]
    if state.agent == state.office:  # step out and back in
        return path_to(state.agent, next(c for c in FLOOR if abs(c[0] - state.office[0]) +
                                         abs(c[1] - state.office[1]) == 1))[0]  # fmt: skip
    return path_to(state.agent, state.office)[0]


@st.composite
def office_layouts(draw: st.DrawFn) -> dict[str, Any] | None:
    """None (a random start) or a fixed layout, often with the agent next to what it needs."""
    if draw(st.booleans()):
        return None
    cells = draw(st.lists(st.sampled_from(FLOOR), min_size=4, max_size=4, unique=True))
    holding = draw(st.lists(st.sampled_from(ITEMS), unique=True, max_size=2))
    objects = {"office": cells[1]}
    for item, cell in zip(ITEMS, cells[2:], strict=True):
        if item not in holding:
            objects[item] = cell
    return {"agent": cells[0], "objects": objects, "holding": holding}


PROPERTY_SETTINGS = settings(
    max_examples=100, deadline=None, suppress_health_check=[HealthCheck.too_slow]
)
GUIDED = 6


@PROPERTY_SETTINGS
@given(
    task=st.sampled_from(sorted(TASK_ITEMS)),
    options=office_layouts(),
    seed=st.integers(0, 2**16),
    choices=st.lists(st.integers(0, 9), min_size=40, max_size=200),
)
def test_office_follows_the_rules(
    task: str, options: dict[str, Any] | None, seed: int, choices: list[int]
) -> None:
    env = OfficeEnv(task=task)
    obs, info = env.reset(seed=seed, options=options)
    state = OfficeState.from_facts(info["facts"])
    assert decode_office(obs) == info["facts"]
    for choice in choices:
        action = office_guide(state, task) if choice >= GUIDED else choice
        # The mask marks exactly the actions after which the facts would differ.
        predicted = [office_model(state, a, task)[0].facts() != info["facts"] for a in range(6)]
        assert info["action_mask"].tolist() == [int(p) for p in predicted]
        expected, expected_reward, expected_end = office_model(state, action, task)
        obs, reward, terminated, truncated, info = env.step(action)
        note(f"action {action}: {sorted(info['facts'])}")
        state = OfficeState.from_facts(info["facts"])
        if "delivered" in (w for _, w in state.items):
            event("office: something delivered")
        assert state == expected
        assert reward == pytest.approx(expected_reward)
        assert terminated == expected_end and not truncated
        assert decode_office(obs) == info["facts"]
        if terminated:
            break


# -- starting states and hand-checked episodes -----------------------------------------------


def test_objects_start_in_the_rooms_and_the_agent_off_them() -> None:
    env = OfficeEnv()
    agents, objects = set(), set()
    for seed in range(1000):
        state = OfficeState.from_facts(env.reset(seed=seed)[1]["facts"])
        cells = [state.office] + [w[1] for _, w in state.items]
        assert len(set(cells)) == 3 and state.agent not in cells
        assert not set(cells) & (WALLS | DECORATIONS | DOORWAYS)
        assert state.agent not in WALLS | DECORATIONS
        agents.add(state.agent)
        objects.update(cells)
    rooms = set(FLOOR) - DECORATIONS - DOORWAYS
    assert objects == rooms and agents == rooms | DOORWAYS  # every start cell occurs


def play(env: OfficeEnv, actions: list[int]) -> tuple[list[float], bool]:
    rewards, terminated = [], False
    for action in actions:
        _, reward, terminated, _, _ = env.step(action)
        rewards.append(reward)
    return rewards, terminated


def test_coffee_is_picked_and_delivered_by_walking_into_the_office() -> None:
    env = OfficeEnv(task="deliver_coffee")
    layout = {"agent": (2, 1), "objects": {"coffee": (2, 2), "office": (2, 3), "mail": (0, 0)}}
    env.reset(seed=0, options=layout)
    rewards, terminated = play(env, [RIGHT, DROP, PICK])
    assert rewards == [-1.0, -1.0, -1.0] and not terminated
    _, reward, terminated, _, info = env.step(RIGHT)
    assert reward == 29.0 and terminated
    assert "delivered(coffee)" in info["facts"] and "at(mail,cell(0,0))" in info["facts"]


def test_mail_alone_does_not_end_deliver_coffee_and_both_end_deliver_both() -> None:
    layout = {"agent": (2, 2), "objects": {"office": (2, 3)}, "holding": ["mail"]}
    env = OfficeEnv(task="deliver_coffee")
    env.reset(seed=0, options=layout)
    rewards, terminated = play(env, [RIGHT])
    assert rewards == [-1.0] and not terminated
    assert "delivered(mail)" in env._info()["facts"]
    both = OfficeEnv(task="deliver_both")
    both.reset(seed=0, options={**layout, "holding": ["coffee", "mail"]})
    rewards, terminated = play(both, [RIGHT])
    assert rewards == [29.0] and terminated


def test_a_decoration_costs_and_a_wall_stops() -> None:
    env = OfficeEnv()
    env.reset(seed=0, options={"agent": (1, 0)})
    rewards, _ = play(env, [RIGHT, RIGHT, UP, RIGHT, RIGHT, RIGHT])
    assert rewards == [-11.0, -1.0, -1.0, -1.0, -1.0, -1.0]
    assert env.agent_cell == (0, 3)  # the wall at (0, 4) stopped the last move


@pytest.mark.parametrize("task", sorted(TASK_ITEMS))
def test_random_maps_are_solved_by_the_guide_in_time(task: str) -> None:
    """The guide never steps on a decoration (nothing lies on one), so a return is 30 less a
    point a step."""
    env = make_task("office", task)
    for seed in range(40):
        _, info = env.reset(seed=seed)
        total, terminated, steps = 0.0, False, 0
        while not terminated:
            action = office_guide(OfficeState.from_facts(info["facts"]), task)
            _, reward, terminated, truncated, info = env.step(action)
            total, steps = total + float(reward), steps + 1
            assert not truncated, seed
        assert total == 30 - steps, (seed, total, steps)


@pytest.mark.parametrize(
    ("options", "says"),
    [
        ({"agent": (0, 4)}, r"options\['agent'\] \(0, 4\) is a wall cell"),
        ({"objects": {"tea": (0, 0)}}, "unknown type 'tea'"),
        ({"objects": {"coffee": (0, 0), "mail": (0, 0)}}, "mail and coffee are both on"),
        ({"objects": {"coffee": (0, 0)}, "holding": ["coffee"]}, "the coffee is carried"),
        ({"holding": ["office"]}, "'office' is not an item"),
        ({"holding": "coffee"}, "must be a list of items"),
        ({"seat": 1}, "unknown reset option"),
    ],
)
def test_bad_layouts_are_refused_by_name(options: dict[str, Any], says: str) -> None:
    with pytest.raises(ValueError, match=says):
        OfficeEnv().reset(seed=0, options=options)


def test_bad_arguments_are_refused() -> None:
    with pytest.raises(ValueError, match="unknown office task 'make_tea'"):
        OfficeEnv(task="make_tea")
    with pytest.raises(ValueError, match="decoration_penalty must be a finite number"):
        OfficeEnv(decoration_penalty=float("nan"))


def test_ansi_shows_the_map_and_what_is_carried() -> None:
    env = OfficeEnv(render_mode="ansi")
    env.reset(seed=0, options={"agent": (2, 1), "objects": {"office": (0, 7)}, "holding": ["mail"]})
    text = env.render()
    assert isinstance(text, str)
    rows = [line[1:-1] for line in text.splitlines() if line.startswith("|")]
    assert rows[2][1] == "@" and rows[0][7] == "O" and rows[1][1] == "*" and rows[4] == "##.###.##"
    assert "carrying mail" in text


# -- the domain file, through the bridge ------------------------------------------------------


def test_plans_from_reset_states_are_the_fetch_and_carry_of_each_task() -> None:
    office = load_domain("office")
    expected = {
        "deliver_coffee": ["go_to(coffee)", "pick(coffee)", "go_to(office)"],
        "deliver_mail": ["go_to(mail)", "pick(mail)", "go_to(office)"],
        "deliver_both": ["go_to(coffee)", "pick(coffee)", "go_to(mail)", "pick(mail)",
                         "go_to(office)"],
    }  # fmt: skip
    for task, plan in expected.items():
        env = make_task("office", task)
        for seed in range(5):
            _, info = env.reset(seed=seed)
            assert [str(o) for o in office.plan(info["facts"], task)] == plan


def test_each_option_reads_its_argument_and_the_agent_only() -> None:
    office = load_domain("office")
    assert office.options == ("go_to/1", "pick/1")
    go_to = office.closure("go_to(mail)")
    assert go_to.texts == {"action", "at(mail,_)", "img:agent_at(_)"}
    assert office.input_fields("go_to(mail)") == (1,) and not office.argument_marks("go_to(mail)")
    assert office.input_fields("go_to(office)") == (2,)
    assert office.latent_fields("go_to(coffee)") == (0,)
    assert office.input_fields("pick(coffee)") == (0,)
    hindsight = office.hindsight("go_to(office)")
    assert hindsight is not None and hindsight.fields == (2,)
    assert set(hindsight.unless) == {frozenset({"holding(coffee)"}), frozenset({"holding(mail)"})}


def test_the_cli_answers_for_the_office(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["plan", "office", "--task", "deliver_coffee", "--json"]) == 0
    plan = json.loads(capsys.readouterr().out)
    assert [o["text"] for o in plan["plan"]] == ["go_to(coffee)", "pick(coffee)", "go_to(office)"]
    assert main(["abstraction", "office", "go_to(coffee)", "--json"]) == 0
    closure = json.loads(capsys.readouterr().out)
    assert closure["latent"] == ["img:agent_at(_)"] and closure["structured"] == ["at(coffee,_)"]
    assert main(["plan", "office", "--passengers", "2"]) == EXIT_BAD_INPUT
    assert "the office environment has no passengers" in capsys.readouterr().err


# -- a domain outside the package, trained end to end -------------------------------------------


def test_an_office_copied_outside_the_package_trains_evaluates_and_resumes(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    elsewhere = tmp_path / "my domains"
    elsewhere.mkdir()
    for suffix in (".pl", ".toml"):
        (elsewhere / f"office{suffix}").write_text((domains_dir() / f"office{suffix}").read_text())
    pl = elsewhere / "office.pl"
    run = tmp_path / "run"
    tiny = ["--steps", "800", "--collect-steps", "100", "--learning-starts", "128",
            "--batch-size", "32", "--buffer-size", "2000", "--eval-every", "400",
            "--eval-episodes", "2", "--checkpoint-every", "400", "--epsilon-decay-steps", "400",
            "--hidden", "32", "32", "--channels", "4", "8", "--seed", "3"]  # fmt: skip
    argv = ["train", "--domain", str(pl), "--task", "deliver_coffee", *tiny]
    assert main([*argv, "--out", str(run), "--quiet"]) == 0
    config = TrainConfig.load(run / "config.json")
    assert config.run.domain == str(pl.resolve()) and config.run.task == "deliver_coffee"
    assert (
        config.learner.bound_targets and config.learner.gamma == 0.95
    )  # the declaration's [train] preset
    rows = (run / "metrics.csv").read_text().splitlines()
    assert [r.split(",")[0] for r in rows[1:]] == ["0", "400", "800"]
    assert "loss_go_to" in rows[0] and "loss_pick" in rows[0]
    summary = json.loads((run / "summary.json").read_text())
    assert summary["status"] == "finished" and summary["step"] == 800
    capsys.readouterr()

    assert main(["eval", str(run), "--episodes", "2", "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["domain"] == str(pl.resolve()) and report["episodes"] == 2
    assert main(["eval", str(run), "--episodes", "2", "--size", "2"]) == EXIT_BAD_INPUT
    assert "declares no size parameter" in capsys.readouterr().err

    assert main(["train", "--out", str(run), "--resume", "--steps", "1200", "--quiet"]) == 0
    assert json.loads((run / "summary.json").read_text())["step"] == 1200

    # the same seed, the same run: the out-of-package file trains as the bundled one does
    bundled = tmp_path / "bundled"
    assert main(["train", "--domain", "office", "--task", "deliver_coffee", *tiny,
                 "--out", str(bundled), "--quiet"]) == 0  # fmt: skip
    mine = (run / "metrics.csv").read_text().splitlines()[:4]  # the rows up to step 800
    assert (bundled / "metrics.csv").read_text().splitlines() == mine
    assert load_declaration(pl).task("deliver_coffee").domain == str(pl.resolve())
