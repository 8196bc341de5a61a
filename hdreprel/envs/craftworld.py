"""Craftworld: a 10x10 Minecraft-like world seen through an image (agent, rocks, trees) and an
object vector.

The environment's state and dynamics; its constants, argument checks and solvability test are
:mod:`hdreprel.envs.craftworld_maps`, its pictures :mod:`hdreprel.envs.craftworld_render`.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np
from gymnasium import spaces
from numpy.typing import NDArray

from hdreprel.envs.base import (
    DROP,
    N_ACTIONS,
    PICK,
    Cell,
    GridEnv,
    Observation,
    action_mask,
    cell_term,
    parse_cell,
    reward_constant,
)
from hdreprel.envs.craftworld_maps import (
    AXE,
    BREAD,
    EMPTY,
    HAMMER,
    HOLDABLE,
    HOUSE,
    MOVES,
    OBJECT_TYPES,
    ROCK,
    SIZE,
    SLOTS_PER_TYPE,
    TASK_NAMES,
    TREE,
    VECTOR_SIZE,
    WHEAT,
    WOOD,
    check_task_possible,
    parse_counts,
    parse_layout_options,
    solvable,
)
from hdreprel.envs.craftworld_render import render_ansi, render_rgb

_HOLDABLE_TYPES = frozenset(OBJECT_TYPES.index(name) for name in HOLDABLE)
_N_SLOTS = len(OBJECT_TYPES) * SLOTS_PER_TYPE
# Where an object slot is, besides a flat cell index.
_HELD = -1
_ABSENT = -2
_NOBODY = -1

# What a move into a cell does.
_BLOCKED, _ENTER, _BREAK, _CHOP, _BAKE, _BUILD = range(6)
# The transition that completes each task (break_rock: a rock removed, ...).
_SUCCESS_OUTCOME = {"make_bread": _BAKE, "build_house": _BUILD, "break_rock": _BREAK}
# The product each transformation creates.
_PRODUCT = {_CHOP: WOOD, _BAKE: BREAD, _BUILD: HOUSE}

_AT_FACTS = tuple(
    tuple(f"at({name},{cell_term(i // SIZE, i % SIZE)})" for i in range(SIZE * SIZE))
    for name in OBJECT_TYPES
)
_HOLDING_FACTS = tuple(f"holding({name})" for name in OBJECT_TYPES)
_AGENT_AT_FACTS = tuple(f"agent_at({cell_term(i // SIZE, i % SIZE)})" for i in range(SIZE * SIZE))
# A cell's vector coordinates, ((row + 1) / 10, (col + 1) / 10): 0 is kept for "absent".
_CELL_CODES = tuple(((i // SIZE + 1) / SIZE, (i % SIZE + 1) / SIZE) for i in range(SIZE * SIZE))
_RESAMPLE_LIMIT = 10_000


class CraftworldEnv(GridEnv):
    """The Craftworld domain of Hybrid Deep RePReL (Kokel et al., FUSION 2022, §IV, eq. 3).

    ## Description
    A 10x10 grid without inner walls holding objects of 8 types: rock, hammer, tree, axe,
    bread, wood, house, wheat. Axes, hammers and wood can be carried, one at a time. Rocks and
    trees block the agent unless it holds a hammer: then it walks in and the tree becomes wood,
    or the rock is broken (gone). Walking into wheat holding an axe turns the wheat into bread;
    walking into wood holding a hammer turns the wood into a house. Changes do not chain: a
    tree chopped into wood becomes a house only when the agent walks into it again. The held
    object moves with the agent. The observation is *hybrid*: an image shows the agent and the
    obstacles (rocks, trees), and a vector tells where every object is. Row 0 is the top row.

    Tasks: ``make_bread`` (bring an axe to the wheat), ``build_house`` (bring a hammer to the
    wood), ``break_rock`` (bring a hammer to the rock).

    ## Action Space
    ``Discrete(6)``: 0 up, 1 down, 2 left, 3 right, 4 pick, 5 drop.

    - A move off the grid, into a rock or tree without a hammer, or whose change would create
      a fourth object of a type (a fourth wood, bread or house) leaves the agent in place
      ("blocked").
    - Pick takes the holdable object in the agent's cell when its hands are empty.
    - Drop puts the held object down in the agent's cell when no other object lies there.

    ## Observation Space
    ``Dict(image=Box(0, 1, (1, 10, 10), float32), objects=Box(-1, 1, (48,), float32))``:

    - ``image``: the agent's cell 0.5, rock and tree cells 1.0, everything else 0 (tools and
      targets are not drawn).
    - ``objects``: 3 instance slots per type, types in the order above; instance ``k`` of type
      index ``t`` is entries ``2(3t + k)`` and ``2(3t + k) + 1``: ``((row + 1) / 10,
      (col + 1) / 10)`` when on the map, ``(-1, -1)`` when held, ``(0, 0)`` when absent. An
      object keeps its slot while it exists; a newly made object (wood, bread, house) takes the
      lowest free slot of its type.

    ## Starting State
    ``objects`` (default one of each type) lie on distinct uniformly drawn cells and the agent
    on another, empty-handed. Maps are redrawn until the task is solvable by a simple check:
    the agent can reach the task's tool, and from it a target, without entering a cell the
    tool's holder could not pass (so a map with extra rocks and trees never walls them off).

    ## Rewards
    - ``-step_cost`` (1) every step.
    - ``-blocked_penalty`` (2) more for a blocked move (so -3 in all).
    - ``+success_reward`` (30) on the step that completes the task: a bread made
      (``make_bread``), a house built (``build_house``), a rock broken (``break_rock``).

    ## Episode End
    - Termination: the task is completed.
    - Truncation: after ``max_episode_steps`` (500 for the registered id).

    ## Information
    ``reset`` and ``step`` return an info dict with:

    - ``"facts"``: ``frozenset[str]`` of ground facts in Prolog syntax, no spaces:
      ``at(T,cell(R,C))`` an object of type ``T`` lies on cell (R, C), one fact per object;
      ``holding(T)`` the agent holds an object of type ``T``; ``agent_at(cell(R,C))`` the
      agent's cell, a *latent* fact that only the image shows.
    - ``"action_mask"``: int8 array of 6, 1 where the action can change the state: a move that
      is not blocked, a pick or a drop that would succeed.

    ## Arguments
    ```python
    gymnasium.make("hdreprel/Craftworld-v0", task="make_bread", objects=None,
                   render_mode=None, step_cost=1.0, blocked_penalty=2.0, success_reward=30.0)
    ```
    - ``task``: ``"make_bread"``, ``"build_house"`` or ``"break_rock"``.
    - ``objects``: objects per type on a random map, e.g. ``{"rock": 3, "tree": 3}``; types
      left out get 1; 0 to 3 of a type, and the task's tool and target must be possible.
    - ``render_mode``: ``"ansi"`` (a text grid, 3 characters per cell, ``@`` for the agent)
      or ``"rgb_array"`` (a (256, 240, 3) uint8 picture: every object coloured and labelled
      with a two-letter code, the agent as a blue frame, the held object in a status line).
    - the three reward constants above.

    ``reset(seed=..., options=...)`` accepts a fixed layout, each key optional:

    - ``"agent"``: ``(row, col)``, not a rock or tree cell.
    - ``"objects"``: ``{type: [(row, col), ...]}``, the whole map (types left out are absent),
      objects on distinct cells, at most 3 per type; listed objects take slots 0, 1, 2 in order.
    - ``"holding"``: a holdable type the agent starts holding, in its type's next free slot
      (on a random map it is one of the ``objects`` count of its type).

    A fixed layout is not checked for solvability. What is not given is drawn as in the
    starting state above, avoiding what is given.

    ## Version History
    - v0: initial version (hdreprel 0.1.0).
    """

    def __init__(
        self,
        task: str = "make_bread",
        objects: Mapping[str, int] | None = None,
        render_mode: str | None = None,
        step_cost: float = 1.0,
        blocked_penalty: float = 2.0,
        success_reward: float = 30.0,
    ) -> None:
        super().__init__(render_mode)
        if task not in TASK_NAMES:
            raise ValueError(
                f"unknown Craftworld task {task!r}; known tasks: {', '.join(TASK_NAMES)}"
            )
        self.task = task
        self.object_counts = parse_counts(objects)
        check_task_possible(task, self.object_counts)
        self.step_cost = reward_constant("step_cost", step_cost)
        self.blocked_penalty = reward_constant("blocked_penalty", blocked_penalty)
        self.success_reward = reward_constant("success_reward", success_reward)
        self._success_outcome = _SUCCESS_OUTCOME[task]

        self.action_space = spaces.Discrete(N_ACTIONS)
        self.observation_space = spaces.Dict(
            {
                "image": spaces.Box(0.0, 1.0, (1, SIZE, SIZE), np.float32),
                "objects": spaces.Box(-1.0, 1.0, (VECTOR_SIZE,), np.float32),
            }
        )

        self._agent = 0
        self._held = _NOBODY
        self._slot_cell = [_ABSENT] * _N_SLOTS
        self._cell_slot = [_NOBODY] * (SIZE * SIZE)
        self._count = [0] * len(OBJECT_TYPES)
        self._image = np.zeros((1, SIZE, SIZE), dtype=np.float32)
        self._vector = np.zeros(VECTOR_SIZE, dtype=np.float32)
        self._object_facts: tuple[str, ...] = ()
        self._facts: frozenset[str] | None = None

    # -- gymnasium API ----------------------------------------------------------------------

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[Observation, dict[str, Any]]:
        """Start an episode: a random solvable map, or the fixed layout given in ``options``."""
        super().reset(seed=seed)
        agent, placed, holding = parse_layout_options(options)
        for _ in range(_RESAMPLE_LIMIT):
            self._set_layout(*self._complete_layout(agent, placed, holding))
            if placed is not None or self._solvable():
                break
        else:  # pragma: no cover - a valid count table makes a solvable map near-certain
            raise RuntimeError(f"no solvable {self.task} map in {_RESAMPLE_LIMIT} draws")
        return self._observation(), self._info()

    def step(self, action: np.int64 | int) -> tuple[Observation, float, bool, bool, dict[str, Any]]:
        """Apply one action; see the class docstring for dynamics and rewards."""
        act = int(action)
        reward = -self.step_cost
        terminated = False
        if 0 <= act < PICK:
            target = MOVES[self._agent][act]
            outcome = self._move_outcome(target)
            if outcome == _BLOCKED:
                reward -= self.blocked_penalty
            else:
                if outcome != _ENTER:
                    self._transform(target, outcome)
                if outcome == self._success_outcome:
                    reward += self.success_reward
                    terminated = True
                self._move_agent(target)
        elif act == PICK:
            if self._can_pick():
                slot = self._cell_slot[self._agent]
                self._cell_slot[self._agent] = _NOBODY
                self._slot_cell[slot] = _HELD
                self._held = slot
                self._write_slot(slot)
                self._objects_changed()
        elif act == DROP:
            if self._can_drop():
                slot = self._held
                self._held = _NOBODY
                self._place(slot, self._agent)
                self._objects_changed()
        else:
            raise ValueError(f"action must be in 0..5, got {action!r}")
        return self._observation(), reward, terminated, False, self._info()

    # -- the agent's cell -------------------------------------------------------------------

    @property
    def agent_cell(self) -> Cell:
        row, col = divmod(self._agent, SIZE)
        return row, col

    def agent_cells(self) -> list[Cell]:
        """The agent's cell, the empty cells, and those whose object it may stand on with what
        it holds (not a rock or a tree, not wheat with an axe nor wood with a hammer)."""
        return [
            divmod(i, SIZE)
            for i in range(SIZE * SIZE)
            if i == self._agent or self._cell_slot[i] == _NOBODY or self._entry_outcome(i) == _ENTER
        ]

    def place_agent(self, cell: Cell) -> tuple[Observation, dict[str, Any]]:
        row, col = parse_cell(cell, "cell", SIZE, SIZE)
        if (row, col) not in self.agent_cells():
            raise ValueError(f"the agent cannot stand on {(row, col)} holding what it holds")
        self._move_agent(row * SIZE + col)
        return self._observation(), self._info()

    # -- dynamics ---------------------------------------------------------------------------

    def _move_outcome(self, target: int) -> int:
        """What moving into ``target`` would do (one of the ``_BLOCKED`` ... codes)."""
        if target == self._agent:  # off the grid
            return _BLOCKED
        return self._entry_outcome(target)

    def _entry_outcome(self, target: int) -> int:
        """What entering the cell ``target`` from a neighbour would do."""
        slot = self._cell_slot[target]
        if slot == _NOBODY:
            return _ENTER
        kind = slot // SLOTS_PER_TYPE
        tool = self._held // SLOTS_PER_TYPE if self._held != _NOBODY else -1
        if kind in (ROCK, TREE) and tool != HAMMER:
            return _BLOCKED
        if kind == ROCK:
            return _BREAK
        if kind == TREE:
            outcome = _CHOP
        elif kind == WHEAT and tool == AXE:
            outcome = _BAKE
        elif kind == WOOD and tool == HAMMER:
            outcome = _BUILD
        else:
            return _ENTER
        # A change that would make a fourth object of a type is refused: the vector has no slot.
        return _BLOCKED if self._count[_PRODUCT[outcome]] >= SLOTS_PER_TYPE else outcome

    def _transform(self, cell: int, outcome: int) -> None:
        """Remove the object on ``cell``; for all but a broken rock, make its product there."""
        self._remove(self._cell_slot[cell])
        if outcome != _BREAK:
            product = _PRODUCT[outcome]
            first = product * SLOTS_PER_TYPE
            slot = self._slot_cell.index(_ABSENT, first, first + SLOTS_PER_TYPE)
            self._place(slot, cell)
        self._objects_changed()

    def _move_agent(self, target: int) -> None:
        old = self._agent
        self._agent = target
        self._redraw(old)
        self._image.flat[target] = 0.5
        self._facts = None

    def _can_pick(self) -> bool:
        slot = self._cell_slot[self._agent]
        return (
            self._held == _NOBODY and slot != _NOBODY and slot // SLOTS_PER_TYPE in _HOLDABLE_TYPES
        )

    def _can_drop(self) -> bool:
        return self._held != _NOBODY and self._cell_slot[self._agent] == _NOBODY

    # -- state bookkeeping ------------------------------------------------------------------

    def _place(self, slot: int, cell: int) -> None:
        if self._slot_cell[slot] == _ABSENT:
            self._count[slot // SLOTS_PER_TYPE] += 1
        self._slot_cell[slot] = cell
        self._cell_slot[cell] = slot
        self._write_slot(slot)
        self._redraw(cell)

    def _remove(self, slot: int) -> None:
        cell = self._slot_cell[slot]
        self._slot_cell[slot] = _ABSENT
        self._cell_slot[cell] = _NOBODY
        self._count[slot // SLOTS_PER_TYPE] -= 1
        self._write_slot(slot)
        self._redraw(cell)

    def _write_slot(self, slot: int) -> None:
        where = self._slot_cell[slot]
        if where >= 0:
            row_code, col_code = _CELL_CODES[where]
        elif where == _HELD:
            row_code = col_code = -1.0
        else:
            row_code = col_code = 0.0
        self._vector[2 * slot] = row_code
        self._vector[2 * slot + 1] = col_code

    def _redraw(self, cell: int) -> None:
        """Recompute one image pixel: agent 0.5 over obstacle 1.0 over empty 0."""
        if cell == self._agent:
            self._image.flat[cell] = 0.5
            return
        slot = self._cell_slot[cell]
        self._image.flat[cell] = (
            1.0 if slot != _NOBODY and slot // SLOTS_PER_TYPE in (ROCK, TREE) else 0.0
        )

    def _objects_changed(self) -> None:
        # Object facts change only on a pick, a drop or a transformation, so they are rebuilt
        # only then; the agent's fact joins them when the frozenset is next needed.
        facts = [
            _AT_FACTS[slot // SLOTS_PER_TYPE][cell]
            for slot, cell in enumerate(self._slot_cell)
            if cell >= 0
        ]
        if self._held != _NOBODY:
            facts.append(_HOLDING_FACTS[self._held // SLOTS_PER_TYPE])
        self._object_facts = tuple(facts)
        self._facts = None

    def _observation(self) -> Observation:
        return {"image": self._image.copy(), "objects": self._vector.copy()}

    def _info(self) -> dict[str, Any]:
        if self._facts is None:
            self._facts = frozenset((*self._object_facts, _AGENT_AT_FACTS[self._agent]))
        bits = 0
        for act in range(PICK):
            if self._move_outcome(MOVES[self._agent][act]) != _BLOCKED:
                bits |= 1 << act
        if self._can_pick():
            bits |= 1 << PICK
        if self._can_drop():
            bits |= 1 << DROP
        return {"facts": self._facts, "action_mask": action_mask(bits)}

    # -- layouts ----------------------------------------------------------------------------

    def _complete_layout(
        self, agent: int | None, placed: list[tuple[int, int]] | None, holding: int
    ) -> tuple[int, list[tuple[int, int]], int]:
        """Draw what ``options`` left free: objects on distinct cells, the agent on an empty one."""
        rng = self.np_random
        if placed is None:
            kinds = [kind for kind, count in enumerate(self.object_counts) for _ in range(count)]
            if holding in kinds:
                kinds.remove(holding)  # the held object is one of the map's count
            free = [cell for cell in range(SIZE * SIZE) if cell != agent]
            cells = rng.choice(len(free), size=len(kinds), replace=False)
            placed = [(kind, free[int(i)]) for kind, i in zip(kinds, cells, strict=True)]
        if agent is None:
            taken = {cell for _, cell in placed}
            free = [cell for cell in range(SIZE * SIZE) if cell not in taken]
            agent = free[int(rng.integers(len(free)))]
        return agent, placed, holding

    def _set_layout(self, agent: int, placed: list[tuple[int, int]], holding: int) -> None:
        self._agent = agent
        self._slot_cell = [_ABSENT] * _N_SLOTS
        self._cell_slot = [_NOBODY] * (SIZE * SIZE)
        self._count = [0] * len(OBJECT_TYPES)
        self._image[:] = 0.0
        self._vector[:] = 0.0
        self._held = _NOBODY
        for kind, cell in placed:
            first = kind * SLOTS_PER_TYPE
            self._place(self._slot_cell.index(_ABSENT, first, first + SLOTS_PER_TYPE), cell)
        if holding >= 0:
            first = holding * SLOTS_PER_TYPE
            slot = self._slot_cell.index(_ABSENT, first, first + SLOTS_PER_TYPE)
            self._slot_cell[slot] = _HELD
            self._count[holding] += 1
            self._held = slot
            self._write_slot(slot)
        self._image.flat[agent] = 0.5
        self._objects_changed()

    def _solvable(self) -> bool:
        """A sufficient test that the task can be done on the current map (see
        :func:`hdreprel.envs.craftworld_maps.solvable`)."""
        return solvable(self.task, self._cell_kinds(), self._count, self._held_kind(), self._agent)

    def _cell_kinds(self) -> list[int]:
        """Each cell's object type, EMPTY where none lies."""
        return [slot // SLOTS_PER_TYPE if slot != _NOBODY else EMPTY for slot in self._cell_slot]

    def _held_kind(self) -> int:
        return self._held // SLOTS_PER_TYPE if self._held != _NOBODY else EMPTY

    # -- rendering --------------------------------------------------------------------------

    def _render_ansi(self) -> str:
        return render_ansi(self._cell_kinds(), self._agent, self._held_kind(), self.task)

    def _render_rgb(self) -> NDArray[np.uint8]:
        return render_rgb(self._cell_kinds(), self._agent, self._held_kind())


__all__ = [
    "HOLDABLE",
    "OBJECT_TYPES",
    "SIZE",
    "SLOTS_PER_TYPE",
    "TASK_NAMES",
    "VECTOR_SIZE",
    "CraftworldEnv",
]
