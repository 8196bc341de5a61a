"""The hdreprel envs: API conformance, seeding, rendering, presets, hand-checked dynamics."""

from __future__ import annotations

import pickle
import re
import warnings
from collections.abc import Iterator
from typing import Any

import gymnasium
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from hdreprel.declarations import bundled_presets, load_declaration
from hdreprel.envs import CraftworldEnv, HybridTaxiEnv, make_task, register_envs
from hdreprel.envs.craftworld import OBJECT_TYPES

UP, DOWN, LEFT, RIGHT, PICK, DROP = range(6)
TAXI_ID = "hdreprel/HybridTaxi-v0"
CRAFTWORLD_ID = "hdreprel/Craftworld-v0"
"""The ids the env docstrings give, which the declarations in domains/ derive."""
TASKS = {(p.domain, p.task): p for p in bundled_presets()}

# Every registered hdreprel id (so a new id is covered without editing this file), with the
# constructor arguments that exercise its variants.
OUR_IDS = sorted(env_id for env_id in gymnasium.registry if env_id.startswith("hdreprel/"))
VARIANTS: dict[str, list[dict[str, Any]]] = {
    TAXI_ID: [{"passengers": 1}, {"passengers": 3}, {"passengers": 5}],
    CRAFTWORLD_ID: [
        {"task": "make_bread"},
        {"task": "build_house"},
        {"task": "break_rock", "objects": {"rock": 3, "tree": 3, "wood": 0}},
    ],
    "hdreprel/Office-v0": [{"task": "deliver_coffee"}, {"task": "deliver_both"}],
}
ENV_CASES = [
    pytest.param(env_id, kwargs, id=f"{env_id}-{i}")
    for env_id in OUR_IDS
    for i, kwargs in enumerate(VARIANTS.get(env_id, [{}]))
]
PRESET_CASES = [pytest.param(key, id="-".join(key)) for key in sorted(TASKS)]


def env_cases_and_presets() -> Iterator[Any]:
    """Every env variant and every preset, as factories of fresh envs."""
    for case in ENV_CASES:
        env_id, kwargs = case.values
        yield pytest.param(lambda e=env_id, k=kwargs: gymnasium.make(e, **k), id=case.id)
    for case in PRESET_CASES:
        (key,) = case.values
        yield pytest.param(lambda k=key: make_task(*k), id=f"preset-{case.id}")


MAKERS = list(env_cases_and_presets())


def rollout(env: gymnasium.Env[Any, Any], seed: int, steps: int) -> list[Any]:
    """Everything an env emits over ``steps`` random actions (resetting when an episode ends)."""
    actions = np.random.default_rng(seed).integers(0, 6, size=steps)
    obs, info = env.reset(seed=seed)
    trace: list[Any] = [(obs["image"], obs["objects"], info["facts"], info["action_mask"])]
    for action in actions:
        obs, reward, terminated, truncated, info = env.step(int(action))
        trace.append(
            (
                obs["image"],
                obs["objects"],
                reward,
                terminated,
                truncated,
                info["facts"],
                info["action_mask"],
            )
        )
        if terminated or truncated:
            obs, info = env.reset()
            trace.append((obs["image"], obs["objects"], info["facts"]))
    return trace


def assert_same_trace(first: list[Any], second: list[Any]) -> None:
    assert len(first) == len(second)
    for step, (a, b) in enumerate(zip(first, second, strict=True)):
        for x, y in zip(a, b, strict=True):
            if isinstance(x, np.ndarray):
                np.testing.assert_array_equal(x, y, err_msg=f"step {step}")
            else:
                assert x == y, f"step {step}: {x!r} != {y!r}"


# -- registry, API conformance, seeding ------------------------------------------------------


def test_every_bundled_domain_registers_its_id_with_its_time_limit() -> None:
    declared = {load_declaration(p.domain).env_id for p in TASKS.values()}
    assert {TAXI_ID, CRAFTWORLD_ID} <= declared and sorted(declared) == OUR_IDS
    assert gymnasium.spec(TAXI_ID).max_episode_steps == 1000
    assert gymnasium.spec(CRAFTWORLD_ID).max_episode_steps == 500
    assert gymnasium.spec(TAXI_ID).entry_point == "hdreprel.envs.taxi:HybridTaxiEnv"


def test_register_envs_is_idempotent() -> None:
    specs = {env_id: gymnasium.spec(env_id) for env_id in OUR_IDS}
    register_envs()
    register_envs()
    assert {env_id: gymnasium.spec(env_id) for env_id in OUR_IDS} == specs


@pytest.mark.parametrize("make", MAKERS)
def test_check_env_passes_without_warnings(make: Any) -> None:
    env = make()
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_env(env.unwrapped)
    env.close()


@pytest.mark.parametrize("make", MAKERS)
def test_same_seed_gives_the_same_rollout(make: Any) -> None:
    assert_same_trace(rollout(make(), seed=7, steps=600), rollout(make(), seed=7, steps=600))


@pytest.mark.parametrize("make", MAKERS)
def test_a_pickled_env_goes_on_exactly_as_the_original(make: Any) -> None:
    """A resumed training run continues from a pickled env: its images must keep updating
    (Craftworld once drew into a view of its image, which pickling cut loose)."""
    env = make()
    env.reset(seed=5)
    rng = np.random.default_rng(5)
    for _ in range(40):
        env.step(int(rng.integers(6)))
    copy = pickle.loads(pickle.dumps(env))
    for _ in range(200):
        action = int(rng.integers(6))
        mine, theirs = env.step(action), copy.step(action)
        for key in ("image", "objects"):
            np.testing.assert_array_equal(mine[0][key], theirs[0][key])
        assert mine[1:4] == theirs[1:4] and mine[4]["facts"] == theirs[4]["facts"]
        if mine[2] or mine[3]:
            seed = int(rng.integers(1000))
            env.reset(seed=seed)
            copy.reset(seed=seed)


@pytest.mark.parametrize("make", MAKERS)
def test_different_seeds_give_different_starts(make: Any) -> None:
    env = make()
    starts = {env.reset(seed=seed)[1]["facts"] for seed in range(10)}
    assert len(starts) > 1


@pytest.mark.parametrize("make", MAKERS)
def test_observations_are_in_the_space_and_fresh_every_step(make: Any) -> None:
    env = make()
    obs, _ = env.reset(seed=3)
    kept = {key: value.copy() for key, value in obs.items()}
    for value in obs.values():
        value[:] = 0.25  # a caller scribbling on an observation must not reach the env
    for action in np.random.default_rng(3).integers(0, 6, size=50):
        next_obs, _, terminated, truncated, info = env.step(int(action))
        assert next_obs in env.observation_space
        assert isinstance(info["facts"], frozenset)
        assert all(isinstance(f, str) and " " not in f for f in info["facts"])
        assert info["action_mask"].dtype == np.int8 and info["action_mask"].shape == (6,)
        if terminated or truncated:
            break
    again, _ = env.reset(seed=3)
    for key, value in kept.items():
        np.testing.assert_array_equal(again[key], value)


# -- spaces and presets ----------------------------------------------------------------------


@pytest.mark.parametrize(("passengers", "size"), [(1, 27), (2, 27), (3, 27), (4, 36), (7, 63)])
def test_taxi_vector_has_max_3_n_slots(passengers: int, size: int) -> None:
    env = gymnasium.make(TAXI_ID, passengers=passengers)
    space = env.observation_space
    assert isinstance(space, gymnasium.spaces.Dict)
    assert space["objects"].shape == (size,)
    assert space["image"].shape == (1, 8, 8)
    assert env.reset(seed=0)[0]["objects"].shape == (size,)


def test_craftworld_spaces() -> None:
    space = gymnasium.make(CRAFTWORLD_ID).observation_space
    assert isinstance(space, gymnasium.spaces.Dict)
    objects = space["objects"]
    assert isinstance(objects, gymnasium.spaces.Box)
    assert space["image"].shape == (1, 10, 10)
    assert objects.shape == (48,)
    assert objects.low.min() == -1.0 and objects.high.max() == 1.0


def test_presets_cover_the_six_paper_tasks() -> None:
    """The declarations in domains/ give the paper's tasks as envs/presets.py once did."""
    expected: dict[tuple[str, str], tuple[str, dict[str, Any], int]] = {
        ("taxi", "1"): (TAXI_ID, {"passengers": 1}, 500),
        ("taxi", "2"): (TAXI_ID, {"passengers": 2}, 1000),
        ("taxi", "3"): (TAXI_ID, {"passengers": 3}, 1000),
        ("craftworld", "make_bread"): (CRAFTWORLD_ID, {"task": "make_bread"}, 500),
        ("craftworld", "build_house"): (CRAFTWORLD_ID, {"task": "build_house"}, 500),
        ("craftworld", "break_rock"): (CRAFTWORLD_ID, {"task": "break_rock"}, 500),
    }
    assert {
        key: (p.env_id, dict(p.kwargs), p.max_episode_steps)
        for key, p in TASKS.items()
        if key[0] in ("taxi", "craftworld")
    } == expected
    for (domain, task), (_, kwargs, steps) in expected.items():
        env = make_task(domain, task)
        assert env.spec is not None and env.spec.max_episode_steps == steps
        for name, value in kwargs.items():
            assert getattr(env.unwrapped, name) == value


def test_preset_is_frozen() -> None:
    preset = load_declaration("taxi").task("1")
    with pytest.raises(AttributeError):
        preset.task = "2"  # type: ignore[misc]
    with pytest.raises(TypeError):
        preset.kwargs["passengers"] = 2  # type: ignore[index]


def test_make_task_overrides_arguments_and_time_limit() -> None:
    env = make_task("taxi", 1, passengers=4, max_episode_steps=7, render_mode="ansi")
    assert isinstance(env.unwrapped, HybridTaxiEnv)
    assert env.unwrapped.passengers == 4
    assert env.spec is not None and env.spec.max_episode_steps == 7
    env.reset(seed=0)
    truncated = False
    for _ in range(7):
        _, _, _, truncated, _ = env.step(UP)
    assert truncated
    assert isinstance(env.render(), str)


def test_truncation_at_the_preset_limit() -> None:
    env = make_task("taxi", "1")
    env.reset(seed=0)
    for step in range(1, 501):
        _, _, terminated, truncated, _ = env.step(UP)  # never delivers anyone
        assert not terminated
        assert truncated == (step == 500)


@pytest.mark.parametrize(
    ("domain", "task", "message"),
    [
        ("chess", "1", "unknown domain 'chess'; known domains: craftworld, office, taxi"),
        ("taxi", "4", "unknown taxi task '4'; known tasks: 1, 2, 3"),
        (
            "craftworld",
            "fly",
            "unknown craftworld task 'fly'; known tasks: make_bread, build_house, break_rock",
        ),
    ],
)
def test_unknown_preset_names_list_the_known_ones(domain: str, task: str, message: str) -> None:
    with pytest.raises(ValueError, match=re.escape(message)):
        make_task(domain, task)


# -- rendering -------------------------------------------------------------------------------


@pytest.mark.parametrize(("env_id", "kwargs"), [case.values for case in ENV_CASES])
@pytest.mark.parametrize("mode", HybridTaxiEnv.metadata["render_modes"])
def test_every_render_mode_renders(env_id: str, kwargs: dict[str, Any], mode: str) -> None:
    env = gymnasium.make(env_id, render_mode=mode, **kwargs)
    env.reset(seed=1)
    first = env.render()
    frames = [first]
    for action in (UP, DOWN, LEFT, RIGHT, UP, UP, LEFT, LEFT):
        env.step(action)
        frames.append(env.render())
    cells = env.observation_space["image"].shape[1]
    if mode == "ansi":
        assert isinstance(first, str)
        grid = [line for line in first.splitlines() if line.startswith("|")]
        assert len(grid) == cells
        assert "@" in first
    else:
        assert isinstance(first, np.ndarray) and first.dtype == np.uint8
        assert first.ndim == 3 and first.shape[2] == 3
        assert first.shape[0] >= cells * 16 and first.shape[1] >= cells * 16
        assert len(np.unique(first.reshape(-1, 3), axis=0)) > 5  # a picture, not a blank
    # The agent moved, so some frame differs from the first.
    assert any(not np.array_equal(np.asarray(frame), np.asarray(first)) for frame in frames[1:])


def test_render_without_a_mode_warns_and_returns_none() -> None:
    env = HybridTaxiEnv()
    env.reset(seed=0)
    with pytest.warns(UserWarning, match="render_mode"):
        assert env.render() is None


def test_rgb_picture_shows_what_the_agent_image_hides() -> None:
    env = HybridTaxiEnv(render_mode="rgb_array")
    env.reset(seed=0, options={"taxi": (3, 3), "passengers": [("r", "b")]})
    with_passenger = env.render()
    env.reset(seed=0, options={"taxi": (3, 3), "passengers": [("g", "b")]})
    elsewhere = env.render()
    assert isinstance(with_passenger, np.ndarray) and isinstance(elsewhere, np.ndarray)
    depot_r = (slice(0, 32), slice(0, 32))  # 32 px cells: depot R is the top-left cell
    assert not np.array_equal(with_passenger[depot_r], elsewhere[depot_r])


def test_ansi_names_the_riding_passenger_and_held_object() -> None:
    taxi = HybridTaxiEnv(passengers=2, render_mode="ansi")
    taxi.reset(seed=0, options={"taxi": (0, 0), "passengers": [("taxi", "g"), ("y", "r")]})
    text = taxi.render()
    assert isinstance(text, str)
    assert "carrying p1" in text and "p2: waiting at Y, going to R" in text
    craft = CraftworldEnv(render_mode="ansi")
    craft.reset(seed=0, options={"agent": (2, 2), "objects": {"tree": [(2, 3)]}, "holding": "axe"})
    text = craft.render()
    assert isinstance(text, str)
    assert "holding axe" in text and "@" in text and "tr" in text


def test_bad_render_mode_is_refused() -> None:
    with pytest.raises(ValueError, match="'human'"):
        HybridTaxiEnv(render_mode="human")


# -- taxi: starting states and hand-checked episodes -----------------------------------------

TAXI_WALLS = {(0, 3), (1, 3), (2, 3), (5, 1), (6, 1), (7, 1), (5, 4), (6, 4), (7, 4)}
TAXI_DEPOTS = {"r": (0, 0), "g": (0, 7), "y": (7, 0), "b": (7, 5)}


def taxi_cell(facts: frozenset[str]) -> tuple[int, int]:
    (match,) = [m for f in facts if (m := re.fullmatch(r"taxi_at\(cell\((\d),(\d)\)\)", f))]
    return int(match[1]), int(match[2])


def test_taxi_starts_on_a_free_non_depot_cell_with_distinct_pickup_and_destination() -> None:
    env = HybridTaxiEnv(passengers=3)
    starts = set()
    for seed in range(300):
        facts = env.reset(seed=seed)[1]["facts"]
        cell = taxi_cell(facts)
        assert cell not in TAXI_WALLS and cell not in TAXI_DEPOTS.values()
        starts.add(cell)
        for p in ("p1", "p2", "p3"):
            (at,) = [f for f in facts if f.startswith(f"at({p},")]
            (dest,) = [f for f in facts if f.startswith(f"dest({p},")]
            assert at[-2] != dest[-2]
    assert len(starts) == 64 - len(TAXI_WALLS) - len(TAXI_DEPOTS)  # every start cell occurs


def play(env: gymnasium.Env[Any, Any], actions: list[int]) -> tuple[float, list[bool], Any]:
    total = 0.0
    ends = []
    info: Any = None
    for action in actions:
        _, reward, terminated, truncated, info = env.step(action)
        total += float(reward)
        ends.append(terminated or truncated)
    return total, ends, info


def test_taxi_one_passenger_optimal_return() -> None:
    # Taxi at (2,0), p1 waits at R (0,0) for G (0,7). Best plan: up 2 to R, pick, then around
    # the wall in column 3 (rows 0-2): down 3 to row 3, right 7, up 3 to G (13 moves, the
    # Manhattan distance via (3,3)), drop. 17 steps: 10 + 20 - 17 * 0.1 = 28.3.
    env = HybridTaxiEnv()
    _, info = env.reset(seed=0, options={"taxi": (2, 0), "passengers": [("r", "g")]})
    assert info["facts"] == {"at(p1,r)", "dest(p1,g)", "taxi_at(cell(2,0))"}
    plan = [UP, UP, PICK] + [DOWN] * 3 + [RIGHT] * 7 + [UP] * 3 + [DROP]
    total, ends, info = play(env, plan)
    assert total == pytest.approx(28.3)
    assert ends == [False] * 16 + [True]
    assert info["facts"] == {"taxi_at(cell(0,7))"}


def test_taxi_two_passenger_optimal_return() -> None:
    # Taxi at (6,0); p1 Y->R, p2 R->Y. Column 0 is open, so R and Y are 7 apart. Serving p1
    # first: down 1, pick, up 7, drop, pick p2, down 7, drop = 19 steps, 60 - 1.9 = 58.1.
    # Serving p2 first costs 6 more moves to reach R, so 19 steps is the best.
    env = HybridTaxiEnv(passengers=2)
    env.reset(seed=0, options={"taxi": (6, 0), "passengers": [("y", "r"), ("r", "y")]})
    plan = [DOWN, PICK] + [UP] * 7 + [DROP, PICK] + [DOWN] * 7 + [DROP]
    total, ends, _ = play(env, plan)
    assert total == pytest.approx(58.1)
    assert ends == [False] * 18 + [True]


def test_taxi_wrong_picks_and_drops() -> None:
    env = HybridTaxiEnv(passengers=2)
    env.reset(seed=0, options={"taxi": (0, 1), "passengers": [("r", "g"), ("r", "b")]})
    _, reward, *_ = env.step(PICK)  # not on a depot
    assert reward == pytest.approx(-1.1)
    _, reward, *_ = env.step(DROP)  # empty
    assert reward == pytest.approx(-1.1)
    env.step(LEFT)
    _, reward, _, _, info = env.step(PICK)  # both wait at R: the lowest-numbered boards
    assert reward == pytest.approx(9.9)
    assert info["facts"] == {
        "in_taxi(p1)",
        "dest(p1,g)",
        "at(p2,r)",
        "dest(p2,b)",
        "taxi_at(cell(0,0))",
    }
    _, reward, *_ = env.step(PICK)  # full
    assert reward == pytest.approx(-1.1)
    _, reward, _, _, after = env.step(DROP)  # not p1's destination: p1 stays aboard
    assert reward == pytest.approx(-1.1)
    assert after["facts"] == info["facts"]


def test_taxi_moves_stop_at_walls_and_edges() -> None:
    env = HybridTaxiEnv()
    env.reset(seed=0, options={"taxi": (0, 2), "passengers": [("r", "g")]})
    for action, cell in [(RIGHT, (0, 2)), (UP, (0, 2)), (DOWN, (1, 2)), (RIGHT, (1, 2))]:
        obs, reward, _, _, info = env.step(action)
        assert taxi_cell(info["facts"]) == cell
        assert reward == pytest.approx(-0.1)  # no extra cost for bumping
        assert obs["image"][0][cell] == 0.5


def test_taxi_can_start_with_a_rider() -> None:
    env = HybridTaxiEnv(passengers=1)
    obs, info = env.reset(seed=0, options={"taxi": (0, 6), "passengers": [("taxi", "g")]})
    assert info["facts"] == {"in_taxi(p1)", "dest(p1,g)", "taxi_at(cell(0,6))"}
    np.testing.assert_array_equal(obs["objects"][:9], [0, 0, 0, 0, 1, 0, 1, 0, 0])
    total, ends, _ = play(env, [RIGHT, DROP])
    assert total == pytest.approx(19.8) and ends == [False, True]


# -- craftworld: starting states and hand-checked episodes -----------------------------------


def test_craftworld_random_maps_place_every_object_on_its_own_cell() -> None:
    counts = {"rock": 3, "tree": 2, "wheat": 0, "axe": 2}
    env = CraftworldEnv(task="build_house", objects=counts)
    for seed in range(50):
        facts = env.reset(seed=seed)[1]["facts"]
        at = [re.fullmatch(r"at\((\w+),cell\((\d),(\d)\)\)", f) for f in facts]
        placed = [(m[1], (m[2], m[3])) for m in at if m]
        (agent,) = [f for f in facts if f.startswith("agent_at")]
        assert len({cell for _, cell in placed}) == len(placed)
        assert not any(f"cell({r},{c})" in agent for _, (r, c) in placed)
        expected = {name: counts.get(name, 1) for name in OBJECT_TYPES}
        assert {name: [n for n, _ in placed].count(name) for name in expected} == expected
        assert not any(f.startswith("holding") for f in facts)


CRAFT_EPISODES = [
    # (task, layout, plan, hand-computed return). Each plan is as short as it can be: reach the
    # tool, pick it, reach the target; every step costs 1, success pays 30.
    (
        "make_bread",
        {"agent": (0, 0), "objects": {"axe": [(0, 1)], "wheat": [(0, 3)]}},
        [RIGHT, PICK, RIGHT, RIGHT],
        30 - 4,
    ),
    (
        "build_house",
        {"agent": (5, 5), "objects": {"hammer": [(5, 6)], "wood": [(5, 8)]}},
        [RIGHT, PICK, RIGHT, RIGHT],
        30 - 4,
    ),
    (
        "break_rock",
        {"agent": (5, 5), "objects": {"hammer": [(5, 6)], "rock": [(5, 7)]}},
        [RIGHT, PICK, RIGHT],
        30 - 3,
    ),
    (
        # Chopping a tree makes wood but no house: the house needs a second entry.
        "build_house",
        {"agent": (5, 5), "objects": {"tree": [(5, 6)]}, "holding": "hammer"},
        [RIGHT, LEFT, RIGHT],
        30 - 3,
    ),
    (
        # A blocked move costs 3: off the grid, then into a rock without a hammer.
        "break_rock",
        {"agent": (0, 0), "objects": {"rock": [(1, 0)], "hammer": [(0, 1)]}},
        [UP, DOWN, RIGHT, PICK, LEFT, DOWN],
        -3 - 3 - 1 - 1 - 1 - 1 + 30,
    ),
]


@pytest.mark.parametrize(("task", "layout", "plan", "expected"), CRAFT_EPISODES)
def test_craftworld_hand_checked_returns(
    task: str, layout: dict[str, Any], plan: list[int], expected: float
) -> None:
    env = CraftworldEnv(task=task)
    env.reset(seed=0, options=layout)
    total, ends, _ = play(env, plan)
    assert total == pytest.approx(expected)
    assert ends == [False] * (len(plan) - 1) + [True]


@pytest.mark.parametrize(
    ("holding", "target", "action_result"),
    [
        ("hammer", "tree", {"at(wood,cell(0,1))"}),
        ("axe", "wheat", {"at(bread,cell(0,1))"}),
        ("hammer", "wood", {"at(house,cell(0,1))"}),
        ("hammer", "rock", set()),
        (None, "tree", None),
        (None, "rock", None),
        ("axe", "tree", None),
        ("wood", "rock", None),
        (None, "wheat", {"at(wheat,cell(0,1))"}),
        ("axe", "wood", {"at(wood,cell(0,1))"}),
        ("hammer", "wheat", {"at(wheat,cell(0,1))"}),
    ],
)
def test_craftworld_each_interaction(
    holding: str | None, target: str, action_result: set[str] | None
) -> None:
    # The agent at (0,0) steps right into the target at (0,1). None: the move is blocked.
    env = CraftworldEnv(task="make_bread")
    layout: dict[str, Any] = {"agent": (0, 0), "objects": {target: [(0, 1)]}}
    if holding is not None:
        layout["holding"] = holding
    _, before = env.reset(seed=0, options=layout)
    obs, reward, _, _, info = env.step(RIGHT)
    held = {f"holding({holding})"} if holding else set()
    if action_result is None:
        assert reward == -3
        assert info["facts"] == before["facts"]
        assert before["action_mask"][RIGHT] == 0
    else:
        assert info["facts"] == action_result | held | {"agent_at(cell(0,1))"}
        made_bread = (holding, target) == ("axe", "wheat")  # the env's task is make_bread
        assert reward == (29 if made_bread else -1)
        assert before["action_mask"][RIGHT] == 1
        assert obs["image"][0, 0, 1] == 0.5


def test_craftworld_refuses_a_fourth_object_of_a_type() -> None:
    env = CraftworldEnv(task="break_rock")
    woods = [(9, 9), (9, 8), (9, 7)]
    layout = {"agent": (0, 0), "objects": {"tree": [(0, 1)], "wood": woods}, "holding": "hammer"}
    _, before = env.reset(seed=0, options=layout)
    assert before["action_mask"][RIGHT] == 0
    _, reward, _, _, info = env.step(RIGHT)
    assert reward == -3 and info["facts"] == before["facts"]


def test_craftworld_new_objects_take_the_lowest_free_slot() -> None:
    # Woods in slots 0 and 2 (slot 1 free after one became a house): a chopped tree takes slot 1.
    env = CraftworldEnv(task="make_bread")
    layout = {
        "agent": (0, 0),
        "objects": {"wood": [(0, 1), (5, 5), (9, 9)], "tree": [(1, 1)]},
        "holding": "hammer",
    }
    env.reset(seed=0, options=layout)
    obs, *_ = env.step(RIGHT)  # wood slot 0 becomes a house
    wood = 5 * 3 * 2
    np.testing.assert_allclose(obs["objects"][wood : wood + 6], [0, 0, 0.6, 0.6, 1.0, 1.0])
    obs, *_ = env.step(DOWN)  # the tree at (1,1) becomes wood in slot 0
    np.testing.assert_allclose(obs["objects"][wood : wood + 6], [0.2, 0.2, 0.6, 0.6, 1.0, 1.0])


def test_craftworld_pick_and_drop() -> None:
    env = CraftworldEnv(task="make_bread")
    layout = {"agent": (4, 4), "objects": {"axe": [(4, 4)], "bread": [(4, 5)], "rock": [(3, 4)]}}
    obs, info = env.reset(seed=0, options=layout)
    assert list(info["action_mask"]) == [0, 1, 1, 1, 1, 0]
    axe = 3 * 3 * 2
    obs, reward, _, _, info = env.step(PICK)
    assert reward == -1 and "holding(axe)" in info["facts"]
    assert not any(f.startswith("at(axe") for f in info["facts"])
    np.testing.assert_array_equal(obs["objects"][axe : axe + 2], [-1, -1])
    _, reward, _, _, info = env.step(PICK)  # hands full: nothing happens, no extra cost
    assert reward == -1 and info["action_mask"][PICK] == 0
    env.step(RIGHT)  # onto the bread
    _, _, _, _, info = env.step(DROP)  # the bread is there: refused
    assert "holding(axe)" in info["facts"] and info["action_mask"][DROP] == 0
    env.step(RIGHT)
    obs, _, _, _, info = env.step(DROP)
    assert "at(axe,cell(4,6))" in info["facts"] and "holding(axe)" not in info["facts"]
    np.testing.assert_allclose(obs["objects"][axe : axe + 2], [0.5, 0.7])


def test_craftworld_success_is_judged_on_the_task_transition_only() -> None:
    env = CraftworldEnv(task="build_house")
    env.reset(seed=0, options={"agent": (0, 0), "objects": {"wheat": [(0, 1)]}, "holding": "axe"})
    _, reward, terminated, _, info = env.step(RIGHT)  # bread made, but the task is a house
    assert reward == -1 and not terminated and "at(bread,cell(0,1))" in info["facts"]


# -- argument checks -------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"passengers": 0}, "passengers must be >= 1, got 0"),
        ({"passengers": -2}, "got -2"),
        ({"passengers": 1.5}, "got 1.5"),
        ({"passengers": True}, "got True"),
        ({"step_cost": float("nan")}, "step_cost"),
        ({"delivery_bonus": float("inf")}, "delivery_bonus"),
    ],
)
def test_taxi_bad_arguments(kwargs: dict[str, Any], message: str) -> None:
    with pytest.raises(ValueError, match=re.escape(message)):
        gymnasium.make(TAXI_ID, **kwargs)


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"task": "fly"}, "'fly'"),
        ({"objects": {"rock": 4}}, "objects['rock'] must be an int from 0 to 3, got 4"),
        ({"objects": {"rock": -1}}, "got -1"),
        ({"objects": {"gold": 1}}, "unknown type 'gold'"),
        ({"task": "make_bread", "objects": {"axe": 0}}, "needs an axe"),
        ({"task": "make_bread", "objects": {"bread": 3}}, "fewer than 3 breads"),
        ({"task": "build_house", "objects": {"wood": 0, "tree": 0}}, "a wood or a tree"),
        ({"task": "break_rock", "objects": {"rock": 0}}, "needs a rock"),
        ({"success_reward": float("nan")}, "success_reward"),
    ],
)
def test_craftworld_bad_arguments(kwargs: dict[str, Any], message: str) -> None:
    with pytest.raises(ValueError, match=re.escape(message)):
        gymnasium.make(CRAFTWORLD_ID, **kwargs)


@pytest.mark.parametrize(
    ("options", "message"),
    [
        ({"taxis": (0, 0)}, "unknown reset option 'taxis'"),
        ({"taxi": (0, 3)}, "options['taxi'] (0, 3) is a wall cell"),
        ({"taxi": (8, 0)}, "(8, 0) is off the 8x8 grid"),
        ({"taxi": "a1"}, "must be a (row, col) pair, got 'a1'"),
        ({"taxi": (1.0, 2)}, "pair of ints, got (1.0, 2)"),
        ({"passengers": [("r", "g")]}, "has 1 entries but the env has passengers=2"),
        ({"passengers": [("r", "g"), ("x", "g")]}, "pickup 'x' is not one of"),
        ({"passengers": [("r", "g"), ("y", "taxi")]}, "destination 'taxi' is not one of"),
        ({"passengers": [("r", "g"), ("b", "b")]}, "pickup and destination are both 'b'"),
        ({"passengers": [("taxi", "g"), ("taxi", "b")]}, "at most one passenger"),
        ({"passengers": [("r", "g"), "rb"]}, "[1] must be a (pickup, destination) pair"),
    ],
)
def test_taxi_bad_reset_options(options: dict[str, Any], message: str) -> None:
    env = HybridTaxiEnv(passengers=2)
    with pytest.raises(ValueError, match=re.escape(message)):
        env.reset(seed=0, options=options)


@pytest.mark.parametrize(
    ("options", "message"),
    [
        ({"agents": (0, 0)}, "unknown reset option 'agents'"),
        ({"agent": (10, 0)}, "options['agent'] (10, 0) is off the 10x10 grid"),
        ({"objects": {"gold": [(0, 0)]}}, "unknown type 'gold'"),
        ({"objects": {"rock": (1, 2)}}, "options['objects']['rock'][0] must be a (row, col) pair"),
        ({"objects": {"rock": [(0, 0)] * 4}}, "4 objects of a type"),
        ({"objects": {"axe": [(1, 1), (2, 2), (3, 3)]}, "holding": "axe"}, "4 objects of a type"),
        ({"objects": {"rock": [(2, 2)], "axe": [(2, 2)]}}, "axe and rock are both on (2, 2)"),
        ({"agent": (2, 2), "objects": {"tree": [(2, 2)]}}, "(2, 2) is on a tree"),
        ({"holding": "wheat"}, "options['holding'] 'wheat' is not a holdable type"),
        ({"objects": [(0, 0)]}, "options['objects'] must be a mapping"),
    ],
)
def test_craftworld_bad_reset_options(options: dict[str, Any], message: str) -> None:
    env = CraftworldEnv()
    with pytest.raises(ValueError, match=re.escape(message)):
        env.reset(seed=0, options=options)


def test_an_invalid_action_is_refused() -> None:
    for env in (HybridTaxiEnv(), CraftworldEnv()):
        env.reset(seed=0)
        with pytest.raises(ValueError, match="got 6"):
            env.step(6)
