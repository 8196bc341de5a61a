"""Property tests of the hdreprel envs over random layouts and random action sequences.

Each env is checked against a reference model written here from the domain rules (SPEC §4-5),
working on the facts alone: from the facts before a step and the action, the model predicts
the facts after, the reward and termination. The observation vector and image are decoded
with the layouts of SPEC §4-5 (written out here, not imported from the env) and must give
back exactly the facts.
"""

from __future__ import annotations

import re
from collections import deque
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np
import pytest
from hypothesis import HealthCheck, event, given, note, settings
from hypothesis import strategies as st

from hdreprel.envs import CraftworldEnv, HybridTaxiEnv

UP, DOWN, LEFT, RIGHT, PICK, DROP = range(6)
MOVES = {UP: (-1, 0), DOWN: (1, 0), LEFT: (0, -1), RIGHT: (0, 1)}
PROPERTY_SETTINGS = settings(
    max_examples=100, deadline=None, suppress_health_check=[HealthCheck.too_slow]
)

Cell = tuple[int, int]
CELL = r"cell\((\d+),(\d+)\)"

# -- hybrid taxi -----------------------------------------------------------------------------

TAXI_SIZE = 8
WALLS = {(0, 3), (1, 3), (2, 3), (5, 1), (6, 1), (7, 1), (5, 4), (6, 4), (7, 4)}
DEPOTS = {"r": (0, 0), "g": (0, 7), "y": (7, 0), "b": (7, 5)}
DEPOT_ORDER = "rgyb"
FREE_TAXI_CELLS = [
    (r, c) for r in range(TAXI_SIZE) for c in range(TAXI_SIZE) if (r, c) not in WALLS
]


@dataclass(frozen=True)
class TaxiState:
    """A taxi state read from facts: where each undelivered passenger is and wants to go."""

    taxi: Cell
    waiting: dict[str, str] = field(default_factory=dict)
    riding: str | None = None
    dest: dict[str, str] = field(default_factory=dict)

    @staticmethod
    def from_facts(facts: frozenset[str]) -> TaxiState:
        taxi: list[Cell] = []
        waiting: dict[str, str] = {}
        riding: list[str] = []
        dest: dict[str, str] = {}
        for fact in facts:
            if m := re.fullmatch(rf"taxi_at\({CELL}\)", fact):
                taxi.append((int(m[1]), int(m[2])))
            elif m := re.fullmatch(r"at\((p\d+),([rgyb])\)", fact):
                waiting[m[1]] = m[2]
            elif m := re.fullmatch(r"in_taxi\((p\d+)\)", fact):
                riding.append(m[1])
            elif m := re.fullmatch(r"dest\((p\d+),([rgyb])\)", fact):
                dest[m[1]] = m[2]
            else:
                raise AssertionError(f"fact outside the taxi vocabulary: {fact!r}")
        assert len(taxi) == 1, facts
        assert len(riding) <= 1, facts
        assert set(dest) == set(waiting) | set(riding), facts  # dest for every one left
        assert not set(waiting) & set(riding), facts
        return TaxiState(taxi[0], waiting, riding[0] if riding else None, dest)

    def facts(self) -> frozenset[str]:
        out = {f"taxi_at(cell({self.taxi[0]},{self.taxi[1]}))"}
        out |= {f"at({p},{d})" for p, d in self.waiting.items()}
        out |= {f"dest({p},{d})" for p, d in self.dest.items()}
        if self.riding:
            out.add(f"in_taxi({self.riding})")
        return frozenset(out)


def taxi_model(state: TaxiState, action: int) -> tuple[TaxiState, float]:
    """The next state and reward by the rules of SPEC §4 (default reward constants)."""
    if action in MOVES:
        row, col = state.taxi[0] + MOVES[action][0], state.taxi[1] + MOVES[action][1]
        inside = 0 <= row < TAXI_SIZE and 0 <= col < TAXI_SIZE
        if inside and (row, col) not in WALLS:
            return replace(state, taxi=(row, col)), -0.1
        return state, -0.1
    here = [d for d, cell in DEPOTS.items() if cell == state.taxi]
    if action == PICK:
        candidates = sorted(
            (p for p, d in state.waiting.items() if here and d == here[0]), key=lambda p: int(p[1:])
        )
        if state.riding is None and candidates:
            waiting = {p: d for p, d in state.waiting.items() if p != candidates[0]}
            return replace(state, waiting=waiting, riding=candidates[0]), -0.1 + 10
        return state, -1.1
    rider = state.riding
    if rider is not None and here and state.dest[rider] == here[0]:
        dest = {p: d for p, d in state.dest.items() if p != rider}
        return replace(state, riding=None, dest=dest), -0.1 + 20
    return state, -1.1


def decode_taxi(obs: dict[str, np.ndarray], passengers: int) -> frozenset[str]:
    """The facts an observation states: the vector's passenger facts, the image's taxi cell."""
    image, vector = obs["image"], obs["objects"]
    assert image.shape == (1, 8, 8)
    walls = {(int(r), int(c)) for r, c in zip(*np.nonzero(image[0] == 1.0), strict=True)}
    taxi = [(int(r), int(c)) for r, c in zip(*np.nonzero(image[0] == 0.5), strict=True)]
    assert walls == WALLS and len(taxi) == 1
    assert np.count_nonzero(image) == len(WALLS) + 1  # nothing else is drawn
    facts = {f"taxi_at(cell({taxi[0][0]},{taxi[0][1]}))"}
    slots = max(3, passengers)
    assert vector.shape == (9 * slots,)
    assert set(np.unique(vector)) <= {0.0, 1.0}
    for s in range(slots):
        entry = vector[9 * s : 9 * s + 9]
        if s >= passengers or not entry.any():
            assert not entry.any()
            continue
        waiting, riding, dest = entry[0:4], entry[4], entry[5:9]
        assert waiting.sum() + riding == 1 and dest.sum() == 1
        name = f"p{s + 1}"
        if riding:
            facts.add(f"in_taxi({name})")
        else:
            facts.add(f"at({name},{DEPOT_ORDER[int(np.argmax(waiting))]})")
        facts.add(f"dest({name},{DEPOT_ORDER[int(np.argmax(dest))]})")
    return frozenset(facts)


@st.composite
def taxi_layouts(draw: st.DrawFn) -> tuple[int, dict[str, Any] | None]:
    """A passenger count and either a random-start marker (None) or a fixed layout, often with
    the taxi on a depot so that picks and drops happen."""
    passengers = draw(st.integers(1, 4))
    if draw(st.booleans()):
        return passengers, None
    taxi = draw(st.one_of(st.sampled_from(list(DEPOTS.values())), st.sampled_from(FREE_TAXI_CELLS)))
    layout: list[tuple[str, str]] = []
    for _ in range(passengers):
        pickups = list(DEPOT_ORDER) + ([] if any(p == "taxi" for p, _ in layout) else ["taxi"])
        pickup = draw(st.sampled_from(pickups))
        layout.append((pickup, draw(st.sampled_from([d for d in DEPOT_ORDER if d != pickup]))))
    return passengers, {"taxi": taxi, "passengers": layout}


# A choice 0-5 is that action; 6-9 asks the test's guide for a purposeful action (the next move
# towards the current passenger or tool, or a pick or drop), so episodes reach their picks,
# drops, tool uses and ends far more often than a uniform random walk does.
CHOICES = st.lists(st.integers(0, 9), min_size=40, max_size=250)
GUIDED = 6


def grid_path(start: Cell, is_goal: Any, passable: Any, size: int) -> list[int] | None:
    """Shortest list of moves from ``start`` into a cell where ``is_goal(cell)``, entering only
    cells where ``passable(cell)`` (a goal cell need not be passable), or None."""
    parents: dict[Cell, tuple[Cell, int] | None] = {start: None}
    queue = deque([start])
    while queue:
        cell = queue.popleft()
        if cell != start and is_goal(cell):
            moves = []
            while (step := parents[cell]) is not None:
                cell, move = step
                moves.append(move)
            return moves[::-1]
        if cell != start and not passable(cell):
            continue
        for move, (dr, dc) in MOVES.items():
            nxt = (cell[0] + dr, cell[1] + dc)
            inside = 0 <= nxt[0] < size and 0 <= nxt[1] < size
            if inside and nxt not in parents and (passable(nxt) or is_goal(nxt)):
                parents[nxt] = (cell, move)
                queue.append(nxt)
    return None


def taxi_guide(state: TaxiState) -> int:
    """Serve the rider, else the lowest-numbered waiting passenger, by a shortest path."""
    if state.riding is not None:
        goal, act = DEPOTS[state.dest[state.riding]], DROP
    elif state.waiting:
        first = min(state.waiting, key=lambda p: int(p[1:]))
        goal, act = DEPOTS[state.waiting[first]], PICK
    else:
        return UP
    if state.taxi == goal:
        return act
    moves = grid_path(state.taxi, lambda c: c == goal, lambda c: c not in WALLS, TAXI_SIZE)
    assert moves is not None
    return moves[0]


@PROPERTY_SETTINGS
@given(layout=taxi_layouts(), seed=st.integers(0, 2**16), choices=CHOICES)
def test_taxi_follows_the_rules(
    layout: tuple[int, dict[str, Any] | None], seed: int, choices: list[int]
) -> None:
    passengers, options = layout
    env = HybridTaxiEnv(passengers=passengers)
    obs, info = env.reset(seed=seed, options=options)
    state = TaxiState.from_facts(info["facts"])
    assert decode_taxi(obs, passengers) == info["facts"]
    for choice in choices:
        action = taxi_guide(state) if choice >= GUIDED else choice
        # The mask marks exactly the actions after which the facts would differ.
        predicted = [taxi_model(state, a)[0].facts() != info["facts"] for a in range(6)]
        assert info["action_mask"].tolist() == [int(p) for p in predicted]
        expected, expected_reward = taxi_model(state, action)
        obs, reward, terminated, truncated, info = env.step(action)
        note(f"action {action}: {sorted(info['facts'])}")
        state = TaxiState.from_facts(info["facts"])
        assert state.taxi not in WALLS
        assert 0 <= state.taxi[0] < TAXI_SIZE and 0 <= state.taxi[1] < TAXI_SIZE
        if expected_reward > 0:
            event("taxi: a passenger boarded" if expected_reward < 15 else "taxi: delivered")
        assert state == expected
        assert reward == pytest.approx(expected_reward)
        assert terminated == (not state.dest) and not truncated
        assert decode_taxi(obs, passengers) == info["facts"]
        if terminated:
            break


# -- craftworld ------------------------------------------------------------------------------

CRAFT_SIZE = 10
TYPES = ["rock", "hammer", "tree", "axe", "bread", "wood", "house", "wheat"]
HOLDABLE = {"axe", "hammer", "wood"}
TASK_CHANGE = {
    "make_bread": "wheat->bread",
    "build_house": "wood->house",
    "break_rock": "rock->gone",
}
TASKS = tuple(TASK_CHANGE)
# (object entered, object held) -> what the entered object becomes (None: it is gone).
CHANGES: dict[tuple[str, str], str | None] = {
    ("rock", "hammer"): None,
    ("tree", "hammer"): "wood",
    ("wheat", "axe"): "bread",
    ("wood", "hammer"): "house",
}


@dataclass(frozen=True)
class CraftState:
    """A Craftworld state read from facts."""

    agent: Cell
    objects: dict[Cell, str]
    held: str | None

    @staticmethod
    def from_facts(facts: frozenset[str]) -> CraftState:
        agent: list[Cell] = []
        objects: dict[Cell, str] = {}
        held: list[str] = []
        for fact in facts:
            if m := re.fullmatch(rf"agent_at\({CELL}\)", fact):
                agent.append((int(m[1]), int(m[2])))
            elif m := re.fullmatch(rf"at\((\w+),{CELL}\)", fact):
                cell = (int(m[2]), int(m[3]))
                assert m[1] in TYPES and cell not in objects, facts  # distinct cells
                objects[cell] = m[1]
            elif m := re.fullmatch(r"holding\((\w+)\)", fact):
                held.append(m[1])
            else:
                raise AssertionError(f"fact outside the Craftworld vocabulary: {fact!r}")
        assert len(agent) == 1 and len(held) <= 1, facts
        assert not held or held[0] in HOLDABLE, facts
        assert objects.get(agent[0]) not in ("rock", "tree"), facts
        return CraftState(agent[0], objects, held[0] if held else None)

    def count(self, kind: str) -> int:
        return list(self.objects.values()).count(kind) + (self.held == kind)

    def facts(self) -> frozenset[str]:
        out = {f"agent_at(cell({self.agent[0]},{self.agent[1]}))"}
        out |= {f"at({kind},cell({r},{c}))" for (r, c), kind in self.objects.items()}
        if self.held:
            out.add(f"holding({self.held})")
        return frozenset(out)


@dataclass(frozen=True)
class CraftOutcome:
    state: CraftState
    reward: float
    success: bool
    what: str
    """What happened, for hypothesis' event statistics: "tree->wood", "blocked", ..."""


def craft_model(state: CraftState, action: int, task: str) -> CraftOutcome:
    """Next state, reward and termination by the rules of SPEC §5 (default constants)."""
    objects = dict(state.objects)
    if action == PICK:
        kind = objects.get(state.agent)
        if state.held is None and kind in HOLDABLE:
            del objects[state.agent]
            return CraftOutcome(CraftState(state.agent, objects, kind), -1, False, "pick")
        return CraftOutcome(state, -1, False, "nothing")
    if action == DROP:
        if state.held is not None and state.agent not in objects:
            objects[state.agent] = state.held
            return CraftOutcome(CraftState(state.agent, objects, None), -1, False, "drop")
        return CraftOutcome(state, -1, False, "nothing")
    target = (state.agent[0] + MOVES[action][0], state.agent[1] + MOVES[action][1])
    if not (0 <= target[0] < CRAFT_SIZE and 0 <= target[1] < CRAFT_SIZE):
        return CraftOutcome(state, -3, False, "blocked by the edge")
    kind = objects.get(target)
    what = "move"
    if kind is not None and (kind, state.held or "") in CHANGES:
        made = CHANGES[(kind, state.held or "")]
        if made is not None and state.count(made) >= 3:
            return CraftOutcome(state, -3, False, f"refused a fourth {made}")
        del objects[target]
        if made is not None:
            objects[target] = made
        what = f"{kind}->{made or 'gone'}"
    elif kind in ("rock", "tree"):
        return CraftOutcome(state, -3, False, f"blocked by a {kind}")
    success = what == TASK_CHANGE[task]
    return CraftOutcome(CraftState(target, objects, state.held), -1 + 30 * success, success, what)


def decode_craft(obs: dict[str, np.ndarray]) -> frozenset[str]:
    """The facts an observation states: the vector's objects, the image's agent."""
    image, vector = obs["image"], obs["objects"]
    assert vector.shape == (48,) and image.shape == (1, 10, 10)
    facts = set()
    obstacles = set()
    for t, kind in enumerate(TYPES):
        for k in range(3):
            a, b = vector[2 * (3 * t + k)], vector[2 * (3 * t + k) + 1]
            if (a, b) == (0, 0):
                continue
            if (a, b) == (-1, -1):
                facts.add(f"holding({kind})")
                continue
            row, col = round(a * 10) - 1, round(b * 10) - 1
            assert np.float32((row + 1) / 10) == a and np.float32((col + 1) / 10) == b
            assert 0 <= row < 10 and 0 <= col < 10
            facts.add(f"at({kind},cell({row},{col}))")
            if kind in ("rock", "tree"):
                obstacles.add((row, col))
    agent = [(int(r), int(c)) for r, c in zip(*np.nonzero(image[0] == 0.5), strict=True)]
    drawn = {(int(r), int(c)) for r, c in zip(*np.nonzero(image[0] == 1.0), strict=True)}
    assert len(agent) == 1 and drawn == obstacles
    assert np.count_nonzero(image) == len(obstacles) + 1  # tools and targets are not drawn
    facts.add(f"agent_at(cell({agent[0][0]},{agent[0][1]}))")
    return frozenset(facts)


def check_slots_kept(before: np.ndarray, after: np.ndarray, agent: Cell) -> None:
    """An object keeps its slot; a new one takes the lowest free slot of its type."""
    pairs_before, pairs_after = before.reshape(8, 3, 2), after.reshape(8, 3, 2)
    agent_code = [(agent[0] + 1) / 10, (agent[1] + 1) / 10]
    for t in range(8):
        free_before = [k for k in range(3) if not pairs_before[t, k].any()]
        for k in range(3):
            old, new = pairs_before[t, k], pairs_after[t, k]
            if not old.any() and new.any():  # created here, at the agent's new cell
                assert k == free_before[0], (TYPES[t], free_before, k)
                np.testing.assert_allclose(new, agent_code)
            elif old.any() and new.any() and not np.array_equal(old, new):
                held_now = (new == -1).all()
                dropped = (old == -1).all() and np.allclose(new, agent_code)
                assert held_now or dropped, (TYPES[t], k, old, new)


@st.composite
def craft_layouts(draw: st.DrawFn) -> dict[str, Any]:
    """A dense layout in a 4x4 corner of the map (so random walks meet objects), up to 3 of a
    type, often with a tool in hand."""
    top, left = draw(st.integers(0, 6)), draw(st.integers(0, 6))
    cells = [(top + r, left + c) for r in range(4) for c in range(4)]
    chosen = draw(st.permutations(cells))
    agent = chosen[0]
    objects: dict[str, list[Cell]] = {}
    for cell in chosen[1 : 1 + draw(st.integers(0, 14))]:
        kind = draw(st.sampled_from(TYPES))
        if len(objects.get(kind, [])) < 3:
            objects.setdefault(kind, []).append(cell)
    layout: dict[str, Any] = {"agent": agent, "objects": objects}
    holding = draw(st.sampled_from([None, "hammer", "hammer", "axe", "wood"]))
    if holding is not None and len(objects.get(holding, [])) < 3:
        layout["holding"] = holding
    return layout


@PROPERTY_SETTINGS
@given(
    task=st.sampled_from(list(TASKS)),
    layout=st.one_of(st.none(), craft_layouts()),
    seed=st.integers(0, 2**16),
    choices=CHOICES,
)
def test_craftworld_follows_the_rules(
    task: str, layout: dict[str, Any] | None, seed: int, choices: list[int]
) -> None:
    env = CraftworldEnv(task=task)
    obs, info = env.reset(seed=seed, options=layout)
    state = CraftState.from_facts(info["facts"])
    assert decode_craft(obs) == info["facts"]
    for choice in choices:
        action = craft_guide(state, task) if choice >= GUIDED else choice
        predicted = [craft_model(state, a, task).state.facts() != info["facts"] for a in range(6)]
        assert info["action_mask"].tolist() == [int(p) for p in predicted]
        expected = craft_model(state, action, task)
        event(f"craftworld: {expected.what}{' (success)' if expected.success else ''}")
        before = obs["objects"]
        obs, reward, terminated, truncated, info = env.step(action)
        note(f"action {action}: {sorted(info['facts'])}")
        state = CraftState.from_facts(info["facts"])
        assert state == expected.state
        assert reward == expected.reward
        assert terminated == expected.success and not truncated
        assert decode_craft(obs) == info["facts"]
        check_slots_kept(before, obs["objects"], state.agent)
        if terminated:
            break


# -- random Craftworld maps are solvable -----------------------------------------------------


TOOL = {"make_bread": "axe", "build_house": "hammer", "break_rock": "hammer"}
TARGET = {"make_bread": "wheat", "build_house": "wood", "break_rock": "rock"}
CHANGED_BY = {"axe": {"wheat"}, "hammer": {"rock", "tree", "wood"}}


def craft_path(start: Cell, goal: str, state: CraftState, avoid: set[str]) -> list[int] | None:
    """Shortest moves from ``start`` into a ``goal`` object, entering no ``avoid`` object."""
    return grid_path(
        start,
        lambda cell: state.objects.get(cell) == goal,
        lambda cell: state.objects.get(cell) not in avoid,
        CRAFT_SIZE,
    )


def craft_guide(state: CraftState, task: str) -> int:
    """Fetch the task's tool around rocks and trees, then walk it into the target."""
    tool = TOOL[task]
    if state.held == tool:
        moves = craft_path(state.agent, TARGET[task], state, {"rock", "tree"} | CHANGED_BY[tool])
    elif state.held is not None:
        return DROP if state.agent not in state.objects else RIGHT
    elif state.objects.get(state.agent) == tool:
        return PICK
    else:
        moves = craft_path(state.agent, tool, state, {"rock", "tree"})
    return moves[0] if moves else UP


@pytest.mark.parametrize("task", list(TASKS))
def test_random_crowded_maps_are_solved_by_a_scripted_agent(task: str) -> None:
    # Walk to the tool around every rock and tree, pick it, walk into the target without
    # touching anything else the tool would change. Success must come on the last move.
    env = CraftworldEnv(task=task, objects={"rock": 3, "tree": 3})
    tool = TOOL[task]
    for seed in range(40):
        _, info = env.reset(seed=seed)
        state = CraftState.from_facts(info["facts"])
        to_tool = craft_path(state.agent, tool, state, {"rock", "tree"})
        assert to_tool is not None, (seed, state)
        tool_cell = state.agent
        for move in to_tool:
            tool_cell = (tool_cell[0] + MOVES[move][0], tool_cell[1] + MOVES[move][1])
        avoid = {"rock", "tree"} | CHANGED_BY[tool]
        to_target = craft_path(tool_cell, TARGET[task], state, avoid)
        assert to_target is not None, (seed, state)
        plan = [*to_tool, PICK, *to_target]
        rewards = [env.step(action)[1] for action in plan]
        assert rewards[-1] == 29 and all(r == -1 for r in rewards[:-1]), (seed, plan, rewards)
