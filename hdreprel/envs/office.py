"""The office world: a 9x9 four-room office with coffee, mail and an office to bring them to,
seen through an image (agent, walls, decorations) and an object vector."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
from gymnasium import spaces
from numpy.typing import NDArray

from hdreprel.envs import draw
from hdreprel.envs.base import (
    DROP,
    N_ACTIONS,
    PICK,
    Cell,
    GridEnv,
    Observation,
    action_mask,
    bordered,
    cell_term,
    check_option_keys,
    move_table,
    parse_cell,
    reward_constant,
)

SIZE = 9
MAP = (
    "....#....",
    ".*..#....",
    ".........",
    "....#..*.",
    "##.###.##",
    ".*..#....",
    ".........",
    "....#..*.",
    "....#....",
)
"""The fixed map: ``#`` wall, ``*`` decoration, ``.`` floor. Four rooms of 4x4 cells, joined
by the doorways (2,4), (4,2), (4,6) and (6,4)."""
WALL_CELLS = frozenset((r, c) for r, row in enumerate(MAP) for c, ch in enumerate(row) if ch == "#")
DECORATION_CELLS = frozenset(
    (r, c) for r, row in enumerate(MAP) for c, ch in enumerate(row) if ch == "*"
)
DOORWAY_CELLS = frozenset({(2, 4), (4, 2), (4, 6), (6, 4)})
OBJECT_TYPES = ("coffee", "mail", "office")
"""Object types in vector order; one of each."""
ITEMS = ("coffee", "mail")
"""What the agent picks up and delivers to the office."""
TASK_NAMES = ("deliver_coffee", "deliver_mail", "deliver_both")
VECTOR_SIZE = 2 * len(OBJECT_TYPES) + len(ITEMS)

COFFEE, MAIL, OFFICE = range(len(OBJECT_TYPES))
_TASK_ITEMS = {"deliver_coffee": (COFFEE,), "deliver_mail": (MAIL,), "deliver_both": (COFFEE, MAIL)}
# Where an item is, besides a flat cell index.
_HELD = -1
_DELIVERED = -2

_FLAT_WALLS = frozenset(r * SIZE + c for r, c in WALL_CELLS)
_FLAT_DECORATIONS = frozenset(r * SIZE + c for r, c in DECORATION_CELLS)
_MOVES = move_table(SIZE, SIZE, WALL_CELLS)
_MOVE_BITS = tuple(sum(1 << a for a in range(4) if _MOVES[i][a] != i) for i in range(SIZE * SIZE))
_STAND_CELLS = tuple(i for i in range(SIZE * SIZE) if i not in _FLAT_WALLS)
# Objects lie in the rooms: not on a wall, a decoration or a doorway.
_OBJECT_CELLS = tuple(
    i for i in _STAND_CELLS if i not in _FLAT_DECORATIONS and divmod(i, SIZE) not in DOORWAY_CELLS
)
_AT_FACTS = tuple(
    tuple(f"at({name},{cell_term(i // SIZE, i % SIZE)})" for i in range(SIZE * SIZE))
    for name in OBJECT_TYPES
)
_HOLDING_FACTS = tuple(f"holding({name})" for name in ITEMS)
_DELIVERED_FACTS = tuple(f"delivered({name})" for name in ITEMS)
_AGENT_AT_FACTS = tuple(f"agent_at({cell_term(i // SIZE, i % SIZE)})" for i in range(SIZE * SIZE))
# A cell's vector coordinates, ((row + 1) / 9, (col + 1) / 9): 0 is kept for "absent".
_CELL_CODES = tuple(((i // SIZE + 1) / SIZE, (i % SIZE + 1) / SIZE) for i in range(SIZE * SIZE))


def _background() -> NDArray[np.float32]:
    image = np.zeros((1, SIZE, SIZE), dtype=np.float32)
    for row, col in WALL_CELLS | DECORATION_CELLS:
        image[0, row, col] = 1.0
    return image


_BACKGROUND = _background()

# rgb_array picture: 24 px cells, a status line under the grid.
_CELL_PX = 24
_STATUS_LINE_PX = 14
_FLOOR = (238, 238, 228)
_GRID_LINE = (205, 205, 195)
_WALL = (70, 70, 80)
_DECORATION = (236, 150, 190)
_AGENT = (20, 60, 230)
_TYPE_COLOURS: tuple[draw.Colour, ...] = (
    (140, 86, 45),  # coffee
    (230, 200, 40),  # mail
    (31, 119, 180),  # office
)
_TYPE_CODES = ("C", "M", "O")


class OfficeEnv(GridEnv):
    """The office world (Icarte et al., ICML 2018, "Using reward machines for high-level task
    specification"), made hybrid in the manner of Hybrid Deep RePReL.

    ## Description
    A 9x9 grid of four 4x4 rooms joined by four doorways, with four decorations that the agent
    should not step on. Coffee, mail and the office lie in the rooms. The agent picks up the
    coffee or the mail where it lies and may carry both; walking into the office with them
    delivers them. The observation is *hybrid*: an image shows the agent, the walls and the
    decorations, and a vector tells where the coffee, the mail and the office are and what is
    delivered. Row 0 is the top row; ``#`` wall, ``*`` decoration:

        +---------+
        |....#....|
        |.*..#....|
        |.........|
        |....#..*.|
        |##.###.##|
        |.*..#....|
        |.........|
        |....#..*.|
        |....#....|
        +---------+

    Tasks: ``deliver_coffee``, ``deliver_mail``, ``deliver_both`` (the coffee and the mail, in
    either order).

    ## Action Space
    ``Discrete(6)``: 0 up, 1 down, 2 left, 3 right, 4 pick, 5 drop.

    - A move into a wall or off the grid leaves the agent in place.
    - Pick takes the coffee or the mail lying in the agent's cell.
    - Drop changes nothing: delivery happens on entering the office, and nothing is ever put
      down elsewhere (the action is there because every hybrid world shares the six).

    ## Observation Space
    ``Dict(image=Box(0, 1, (1, 9, 9), float32), objects=Box(-1, 1, (8,), float32))``:

    - ``image``: the agent's cell 0.5, wall and decoration cells 1.0 (the agent on a decoration
      0.5), everything else 0. Coffee, mail and office are not drawn.
    - ``objects``: the coffee, the mail and the office in that order, two entries each:
      ``((row + 1) / 9, (col + 1) / 9)`` where it lies, ``(-1, -1)`` while carried, ``(0, 0)``
      once delivered; then 1 or 0 for "the coffee is delivered" and "the mail is delivered".

    ## Starting State
    Coffee, mail and office lie on distinct uniformly drawn room cells (no wall, decoration or
    doorway), the agent on another floor cell, which may be a doorway, empty-handed. Every
    floor cell is reachable from every other, so every map is solvable.

    ## Rewards
    - ``-step_cost`` (1) every step.
    - ``-decoration_penalty`` (10) more for a step onto a decoration.
    - ``+success_reward`` (30) on the step that completes the task.

    ## Episode End
    - Termination: the task's items are delivered.
    - Truncation: after ``max_episode_steps`` (200 for the registered id).

    ## Information
    ``reset`` and ``step`` return an info dict with:

    - ``"facts"``: ``frozenset[str]`` of ground facts in Prolog syntax, no spaces:
      ``at(T,cell(R,C))`` the coffee, the mail or the office lies on cell (R, C);
      ``holding(T)`` the agent carries the coffee or the mail (no ``at`` fact then);
      ``delivered(T)`` it was brought to the office (no other fact then);
      ``agent_at(cell(R,C))`` the agent's cell, a *latent* fact that only the image shows.
    - ``"action_mask"``: int8 array of 6, 1 where the action can change the state: a move that
      is not into a wall or off the grid, a pick where the coffee or the mail lies (drop never).

    ## Arguments
    ```python
    gymnasium.make("hdreprel/Office-v0", task="deliver_coffee", render_mode=None,
                   step_cost=1.0, decoration_penalty=10.0, success_reward=30.0)
    ```
    - ``task``: ``"deliver_coffee"``, ``"deliver_mail"`` or ``"deliver_both"``.
    - ``render_mode``: ``"ansi"`` (a text grid and a status line, ``@`` for the agent) or
      ``"rgb_array"`` (a (248, 216, 3) uint8 picture: walls, decorations, the coffee, the mail
      and the office lettered, the agent as a blue frame, and below, what it carries and what
      it delivered).
    - the three reward constants above.

    ``reset(seed=..., options=...)`` accepts a fixed layout, each key optional:

    - ``"agent"``: ``(row, col)``, any floor cell (a decoration is allowed).
    - ``"objects"``: ``{type: (row, col)}`` for any of coffee, mail and office, on distinct
      floor cells; types left out are drawn as in the starting state, avoiding what is given.
    - ``"holding"``: a list of the items (``"coffee"``, ``"mail"``) the agent starts carrying;
      a carried item has no cell in ``"objects"``.

    ## Version History
    - v0: initial version (hdreprel 0.1.0).
    """

    def __init__(
        self,
        task: str = "deliver_coffee",
        render_mode: str | None = None,
        step_cost: float = 1.0,
        decoration_penalty: float = 10.0,
        success_reward: float = 30.0,
    ) -> None:
        super().__init__(render_mode)
        if task not in TASK_NAMES:
            raise ValueError(f"unknown office task {task!r}; known tasks: {', '.join(TASK_NAMES)}")
        self.task = task
        self.step_cost = reward_constant("step_cost", step_cost)
        self.decoration_penalty = reward_constant("decoration_penalty", decoration_penalty)
        self.success_reward = reward_constant("success_reward", success_reward)
        self._wanted = _TASK_ITEMS[task]

        self.action_space = spaces.Discrete(N_ACTIONS)
        self.observation_space = spaces.Dict(
            {
                "image": spaces.Box(0.0, 1.0, (1, SIZE, SIZE), np.float32),
                "objects": spaces.Box(-1.0, 1.0, (VECTOR_SIZE,), np.float32),
            }
        )
        self._agent = _STAND_CELLS[0]
        self._where = [_DELIVERED] * len(OBJECT_TYPES)
        """Per object type: its flat cell, ``_HELD`` or ``_DELIVERED`` (the office: a cell)."""
        self._image = _BACKGROUND.copy()
        self._vector = np.zeros(VECTOR_SIZE, dtype=np.float32)
        self._object_facts: tuple[str, ...] = ()
        self._facts: frozenset[str] | None = None

    # -- gymnasium API ----------------------------------------------------------------------

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[Observation, dict[str, Any]]:
        """Start an episode: a random layout, or the fixed one given in ``options``."""
        super().reset(seed=seed)
        agent, placed, holding = self._layout_from_options(options)
        rng = self.np_random
        where = [_HELD if kind in holding else placed.get(kind) for kind in range(3)]
        taken = {cell for cell in where if cell is not None and cell >= 0}
        drawn = []
        for cell in where:
            if cell is None:
                free = [c for c in _OBJECT_CELLS if c not in taken and c != agent]
                cell = free[int(rng.integers(len(free)))]
                taken.add(cell)
            drawn.append(cell)
        if agent is None:
            free = [c for c in _STAND_CELLS if c not in taken and c not in _FLAT_DECORATIONS]
            agent = free[int(rng.integers(len(free)))]
        self._where = drawn
        self._image[:] = _BACKGROUND
        self._agent = agent
        self._move_agent(agent)
        for kind in range(len(OBJECT_TYPES)):
            self._write_object(kind)
        self._objects_changed()
        return self._observation(), self._info()

    def step(self, action: np.int64 | int) -> tuple[Observation, float, bool, bool, dict[str, Any]]:
        """Apply one action; see the class docstring for dynamics and rewards."""
        act = int(action)
        reward = -self.step_cost
        terminated = False
        if 0 <= act < PICK:
            target = _MOVES[self._agent][act]
            if target != self._agent:
                self._move_agent(target)
                if target in _FLAT_DECORATIONS:
                    reward -= self.decoration_penalty
                if target == self._where[OFFICE] and _HELD in self._where[:OFFICE]:
                    terminated = self._deliver()
                    if terminated:
                        reward += self.success_reward
        elif act == PICK:
            kind = self._pickable()
            if kind >= 0:
                self._where[kind] = _HELD
                self._write_object(kind)
                self._objects_changed()
        elif act != DROP:
            raise ValueError(f"action must be in 0..5, got {action!r}")
        return self._observation(), reward, terminated, False, self._info()

    # -- the agent's cell -------------------------------------------------------------------

    @property
    def agent_cell(self) -> Cell:
        row, col = divmod(self._agent, SIZE)
        return row, col

    def agent_cells(self) -> list[Cell]:
        """Every floor cell (decorations included)."""
        return [divmod(i, SIZE) for i in _STAND_CELLS]

    def place_agent(self, cell: Cell) -> tuple[Observation, dict[str, Any]]:
        row, col = parse_cell(cell, "cell", SIZE, SIZE)
        if (row, col) in WALL_CELLS:
            raise ValueError(f"the agent cannot stand on the wall cell {(row, col)}")
        self._move_agent(row * SIZE + col)
        return self._observation(), self._info()

    # -- dynamics and bookkeeping -----------------------------------------------------------

    def _deliver(self) -> bool:
        """Deliver what the agent carries (it stands on the office); True when that completes
        the task."""
        for kind in range(OFFICE):
            if self._where[kind] == _HELD:
                self._where[kind] = _DELIVERED
                self._write_object(kind)
        self._objects_changed()
        return all(self._where[kind] == _DELIVERED for kind in self._wanted)

    def _pickable(self) -> int:
        """The item a pick would take here, or -1."""
        for kind in range(OFFICE):
            if self._where[kind] == self._agent:
                return kind
        return -1

    def _move_agent(self, target: int) -> None:
        old = self._agent
        self._image.flat[old] = _BACKGROUND.flat[old]
        self._agent = target
        self._image.flat[target] = 0.5
        self._facts = None

    def _write_object(self, kind: int) -> None:
        where = self._where[kind]
        if where >= 0:
            row_code, col_code = _CELL_CODES[where]
        elif where == _HELD:
            row_code = col_code = -1.0
        else:
            row_code = col_code = 0.0
        self._vector[2 * kind] = row_code
        self._vector[2 * kind + 1] = col_code
        if kind < OFFICE:
            self._vector[2 * len(OBJECT_TYPES) + kind] = float(where == _DELIVERED)

    def _objects_changed(self) -> None:
        # Object facts change only on a pick or a delivery, so they are rebuilt only then; the
        # agent's fact joins them when the frozenset is next needed.
        facts = []
        for kind, where in enumerate(self._where):
            if where >= 0:
                facts.append(_AT_FACTS[kind][where])
            elif where == _HELD:
                facts.append(_HOLDING_FACTS[kind])
            else:
                facts.append(_DELIVERED_FACTS[kind])
        self._object_facts = tuple(facts)
        self._facts = None

    def _observation(self) -> Observation:
        return {"image": self._image.copy(), "objects": self._vector.copy()}

    def _info(self) -> dict[str, Any]:
        if self._facts is None:
            self._facts = frozenset((*self._object_facts, _AGENT_AT_FACTS[self._agent]))
        bits = _MOVE_BITS[self._agent]
        if self._pickable() >= 0:
            bits |= 1 << PICK
        return {"facts": self._facts, "action_mask": action_mask(bits)}

    # -- layouts ----------------------------------------------------------------------------

    def _layout_from_options(
        self, options: Mapping[str, Any] | None
    ) -> tuple[int | None, dict[int, int], frozenset[int]]:
        """The agent's cell (None where free), the cells of the types ``options`` places, and
        the items the agent starts carrying."""
        if options is None:
            return None, {}, frozenset()
        check_option_keys(options, ("agent", "objects", "holding"))
        holding: set[int] = set()
        given = options.get("holding", ())
        if not isinstance(given, Sequence) or isinstance(given, (str, bytes)):
            raise ValueError(f"options['holding'] must be a list of items, got {given!r}")
        for name in given:
            if name not in ITEMS:
                raise ValueError(
                    f"options['holding']: {name!r} is not an item ({', '.join(ITEMS)})"
                )
            holding.add(OBJECT_TYPES.index(name))
        placed: dict[int, int] = {}
        objects = options.get("objects", {})
        if not isinstance(objects, Mapping):
            raise ValueError(
                f"options['objects'] must be a mapping of type to cell, got {objects!r}"
            )
        seen: dict[int, str] = {}
        for name, value in objects.items():
            if name not in OBJECT_TYPES:
                raise ValueError(
                    f"options['objects']: unknown type {name!r}; known types: "
                    + ", ".join(OBJECT_TYPES)
                )
            kind = OBJECT_TYPES.index(name)
            if kind in holding:
                raise ValueError(f"options['objects']: the {name} is carried, so it has no cell")
            row, col = parse_cell(value, f"options['objects'][{name!r}]", SIZE, SIZE)
            if (row, col) in WALL_CELLS:
                raise ValueError(f"options['objects'][{name!r}] {(row, col)} is a wall cell")
            cell = row * SIZE + col
            if cell in seen:
                raise ValueError(
                    f"options['objects']: {name} and {seen[cell]} are both on {(row, col)}; "
                    "objects need distinct cells"
                )
            seen[cell] = name
            placed[kind] = cell
        agent = None
        if "agent" in options:
            row, col = parse_cell(options["agent"], "options['agent']", SIZE, SIZE)
            if (row, col) in WALL_CELLS:
                raise ValueError(f"options['agent'] {(row, col)} is a wall cell")
            agent = row * SIZE + col
        return agent, placed, frozenset(holding)

    # -- rendering --------------------------------------------------------------------------

    def _render_ansi(self) -> str:
        codes = {where: _TYPE_CODES[kind] for kind, where in enumerate(self._where) if where >= 0}
        rows = []
        for row in range(SIZE):
            chars = []
            for col in range(SIZE):
                cell = row * SIZE + col
                if cell == self._agent:
                    chars.append("@")
                elif cell in codes:
                    chars.append(codes[cell])
                else:
                    chars.append(MAP[row][col])
            rows.append("".join(chars))
        row, col = divmod(self._agent, SIZE)
        lines = [
            *bordered(rows),
            f"agent (@) at ({row},{col}) {self._status()}; task {self.task}",
            "C coffee, M mail, O office, # wall, * decoration",
        ]
        return "\n".join(lines) + "\n"

    def _status(self) -> str:
        carried = [ITEMS[k] for k in range(OFFICE) if self._where[k] == _HELD]
        delivered = [ITEMS[k] for k in range(OFFICE) if self._where[k] == _DELIVERED]
        text = "carrying " + (" and ".join(carried) if carried else "nothing")
        return text + (f", delivered {' and '.join(delivered)}" if delivered else "")

    def _render_rgb(self) -> NDArray[np.uint8]:
        grid_px = SIZE * _CELL_PX
        picture = draw.canvas(grid_px + 2 * _STATUS_LINE_PX + 4, grid_px, draw.WHITE)
        codes = {where: kind for kind, where in enumerate(self._where) if where >= 0}
        for row in range(SIZE):
            for col in range(SIZE):
                top, left = row * _CELL_PX, col * _CELL_PX
                colour = {"#": _WALL, "*": _DECORATION}.get(MAP[row][col], _FLOOR)
                draw.fill_rect(picture, top, left, _CELL_PX, _CELL_PX, colour)
                draw.frame_rect(picture, top, left, _CELL_PX, _CELL_PX, _GRID_LINE)
                kind = codes.get(row * SIZE + col)
                if kind is not None:
                    fill = _TYPE_COLOURS[kind]
                    draw.fill_rect(picture, top + 4, left + 4, _CELL_PX - 8, _CELL_PX - 8, fill)
                    draw.draw_text_centred(
                        picture,
                        _TYPE_CODES[kind],
                        top + _CELL_PX // 2,
                        left + _CELL_PX // 2,
                        draw.ink_for(fill),
                        2,
                    )
        row, col = divmod(self._agent, SIZE)
        draw.frame_rect(picture, row * _CELL_PX, col * _CELL_PX, _CELL_PX, _CELL_PX, _AGENT, 3)
        carried = [ITEMS[k] for k in range(OFFICE) if self._where[k] == _HELD]
        delivered = [ITEMS[k] for k in range(OFFICE) if self._where[k] == _DELIVERED]
        for line, (label, items) in enumerate((("CARRYING", carried), ("DELIVERED", delivered))):
            text = f"{label} {' '.join(items) if items else '-'}"
            draw.draw_text(picture, text, grid_px + 4 + line * _STATUS_LINE_PX, 3, draw.BLACK, 2)
        return picture
