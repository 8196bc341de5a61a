"""Hybrid taxi: an 8x8 taxi world seen through an image (taxi, walls) and a passenger vector."""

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

SIZE = 8
DEPOT_NAMES = ("r", "g", "y", "b")
"""Depot atoms in fact and vector order."""
DEPOT_CELLS = ((0, 0), (0, 7), (7, 0), (7, 5))
"""``(row, col)`` of depots R, G, Y, B."""
WALL_CELLS = frozenset({(0, 3), (1, 3), (2, 3), (5, 1), (6, 1), (7, 1), (5, 4), (6, 4), (7, 4)})
SLOT_WIDTH = 9
"""Vector entries per passenger slot: waiting-at one-hot (4), in-taxi bit, destination (4)."""
MIN_SLOTS = 3

# Where a passenger is: a depot index 0..3 while waiting, or one of these.
_RIDING = 4
_DELIVERED = 5
_IN_TAXI_BIT = 4
_DEST_OFFSET = 5

_MOVES = move_table(SIZE, SIZE, WALL_CELLS)
_DEPOT_OF_CELL = tuple(
    DEPOT_CELLS.index((i // SIZE, i % SIZE)) if (i // SIZE, i % SIZE) in DEPOT_CELLS else -1
    for i in range(SIZE * SIZE)
)
_START_CELLS = tuple(
    i
    for i in range(SIZE * SIZE)
    if (i // SIZE, i % SIZE) not in WALL_CELLS and _DEPOT_OF_CELL[i] < 0
)
# Bits 0-3 of a cell's action mask: the moves that leave it.
_MOVE_BITS = tuple(sum(1 << a for a in range(4) if _MOVES[i][a] != i) for i in range(SIZE * SIZE))
_TAXI_AT_FACTS = tuple(f"taxi_at({cell_term(i // SIZE, i % SIZE)})" for i in range(SIZE * SIZE))


def _agent_images() -> tuple[NDArray[np.float32], ...]:
    """The agent's image for each taxi cell (walls 1.0, taxi 0.5): 64 small read-only arrays."""
    walls = np.zeros((1, SIZE, SIZE), dtype=np.float32)
    for row, col in WALL_CELLS:
        walls[0, row, col] = 1.0
    images = []
    for i in range(SIZE * SIZE):
        image = walls.copy()
        image[0, i // SIZE, i % SIZE] = 0.5
        image.flags.writeable = False
        images.append(image)
    return tuple(images)


_IMAGES = _agent_images()

# rgb_array picture: 32 px cells, a legend strip of passengers under the grid.
_CELL_PX = 32
_DEPOT_COLOURS: tuple[draw.Colour, ...] = (
    (214, 39, 40),
    (44, 160, 44),
    (200, 150, 0),
    (31, 119, 180),
)
_ROAD = (236, 236, 230)
_GRID_LINE = (200, 200, 194)
_WALL = (70, 70, 80)
_TAXI = (255, 127, 14)
_WAITING_SPOTS = ((7, 15), (7, 26), (15, 15), (15, 26), (15, 7))
_LEGEND_LINE_PX = 16
_LEGEND_ENTRY_PX = 48


class HybridTaxiEnv(GridEnv):
    """The hybrid taxi domain of Hybrid Deep RePReL (Kokel et al., FUSION 2022, §IV).

    ## Description
    An 8x8 grid with four depots R (0,0), G (0,7), Y (7,0) and B (7,5) and nine wall cells
    (0,3) (1,3) (2,3), (5,1) (6,1) (7,1), (5,4) (6,4) (7,4). ``passengers`` passengers p1..pN
    each wait at a depot and want to go to another depot. The taxi carries one passenger at a
    time. The observation is *hybrid*: an image shows the walls and the taxi (not the depots or
    the passengers), and a vector, "from the passengers' phones", tells where each passenger
    waits and wants to go. Row 0 is the top row.

        +--------+
        |R..#...G|
        |...#....|
        |...#....|
        |........|
        |........|
        |.#..#...|
        |.#..#...|
        |Y#..#B..|
        +--------+

    ## Action Space
    ``Discrete(6)``: 0 up, 1 down, 2 left, 3 right, 4 pick, 5 drop. A move into a wall or off
    the grid leaves the taxi where it is.

    ## Observation Space
    ``Dict(image=Box(0, 1, (1, 8, 8), float32), objects=Box(0, 1, (9 * S,), float32))`` with
    ``S = max(3, passengers)`` slots:

    - ``image``: wall cells 1.0, the taxi's cell 0.5, everything else 0.
    - ``objects``: slot ``s`` (passenger ``p{s+1}``) is entries ``[9s, 9s + 9)``:
      ``9s..9s+3`` a one-hot of the depot where it waits, in the order r, g, y, b (all zero
      while it rides); ``9s+4`` 1 while it rides in the taxi; ``9s+5..9s+8`` a one-hot of its
      destination, in the same order. A delivered passenger's slot, and a slot beyond
      ``passengers``, is all zeros. With the default 3 slots the vector has 27 entries.

    ## Starting State
    The taxi starts on a uniformly drawn free cell that is not a depot. Each passenger's pickup
    depot is uniform over the 4 depots and its destination uniform over the 3 others;
    passengers may share depots.

    ## Rewards
    - ``-step_cost`` (0.1) every step, on top of the following.
    - ``+pick_bonus`` (10) for a pick that boards a passenger: the taxi is empty and stands on a
      depot where a passenger waits; the lowest-numbered one waiting there boards.
    - ``+delivery_bonus`` (20) for a drop at the riding passenger's destination: it is
      delivered and leaves the episode.
    - ``-wrong_action_penalty`` (1) for any other pick (nobody waiting here, or the taxi is
      full) or drop (the taxi is empty, or it is not the rider's destination; the passenger
      stays aboard).

    The best return is about ``30 * passengers`` minus 0.1 per step.

    ## Episode End
    - Termination: every passenger has been delivered.
    - Truncation: after ``max_episode_steps`` (1000 for the registered id; the task presets
      use 500 for one passenger and 1000 for two and three).

    ## Information
    ``reset`` and ``step`` return an info dict with:

    - ``"facts"``: ``frozenset[str]`` of ground facts in Prolog syntax, no spaces:
      ``at(P,D)`` passenger ``P`` waits at depot ``D``; ``in_taxi(P)`` it rides;
      ``dest(P,D)`` its destination (while waiting or riding); ``taxi_at(cell(R,C))`` the taxi's
      cell, a *latent* fact that only the image shows. A delivered passenger has no facts.
    - ``"action_mask"``: int8 array of 6, 1 where the action can change the state: a move that
      changes the taxi's cell, a pick that would board, a drop that would deliver.

    ## Arguments
    ```python
    gymnasium.make("hdreprel/HybridTaxi-v0", passengers=1, render_mode=None, step_cost=0.1,
                   wrong_action_penalty=1.0, pick_bonus=10.0, delivery_bonus=20.0)
    ```
    - ``passengers``: number of passengers, at least 1.
    - ``render_mode``: ``"ansi"`` (a text grid and a passenger legend) or ``"rgb_array"`` (a
      uint8 picture, 32 px per cell, 256 px wide: walls, depots coloured and lettered, the taxi
      with its rider, waiting passengers as numbered discs in their destination's colour, and
      a legend line per 5 passengers below the grid).
    - the four reward constants above.

    ``reset(seed=..., options=...)`` accepts a fixed layout, each key optional:

    - ``"taxi"``: ``(row, col)``, any non-wall cell (a depot is allowed).
    - ``"passengers"``: one ``(pickup, destination)`` pair per passenger, depots named
      ``"r"``, ``"g"``, ``"y"``, ``"b"``; ``pickup`` may be ``"taxi"`` for the (at most one)
      passenger that starts aboard. Pickup and destination must differ.

    What is not given is drawn as in the starting state above.

    ## Version History
    - v0: initial version (hdreprel 0.1.0).
    """

    def __init__(
        self,
        passengers: int = 1,
        render_mode: str | None = None,
        step_cost: float = 0.1,
        wrong_action_penalty: float = 1.0,
        pick_bonus: float = 10.0,
        delivery_bonus: float = 20.0,
    ) -> None:
        super().__init__(render_mode)
        if isinstance(passengers, bool) or not isinstance(passengers, (int, np.integer)):
            raise ValueError(f"passengers must be an int >= 1, got {passengers!r}")
        if passengers < 1:
            raise ValueError(f"passengers must be >= 1, got {passengers}")
        self.passengers = int(passengers)
        self.slots = max(MIN_SLOTS, self.passengers)
        self.step_cost = reward_constant("step_cost", step_cost)
        self.wrong_action_penalty = reward_constant("wrong_action_penalty", wrong_action_penalty)
        self.pick_bonus = reward_constant("pick_bonus", pick_bonus)
        self.delivery_bonus = reward_constant("delivery_bonus", delivery_bonus)

        self.action_space = spaces.Discrete(N_ACTIONS)
        self.observation_space = spaces.Dict(
            {
                "image": spaces.Box(0.0, 1.0, (1, SIZE, SIZE), np.float32),
                "objects": spaces.Box(0.0, 1.0, (SLOT_WIDTH * self.slots,), np.float32),
            }
        )

        names = [f"p{i + 1}" for i in range(self.passengers)]
        self._at_facts = tuple(tuple(f"at({p},{d})" for d in DEPOT_NAMES) for p in names)
        self._dest_facts = tuple(tuple(f"dest({p},{d})" for d in DEPOT_NAMES) for p in names)
        self._in_taxi_facts = tuple(f"in_taxi({p})" for p in names)

        self._taxi = _START_CELLS[0]
        self._where = [_DELIVERED] * self.passengers
        self._dest = [0] * self.passengers
        self._riding = -1
        self._undelivered = 0
        self._vector = np.zeros(SLOT_WIDTH * self.slots, dtype=np.float32)
        self._passenger_facts: tuple[str, ...] = ()
        self._facts: frozenset[str] | None = None

    # -- gymnasium API ----------------------------------------------------------------------

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[Observation, dict[str, Any]]:
        """Start an episode: a random layout, or the fixed one given in ``options``."""
        super().reset(seed=seed)
        taxi, passengers = self._layout_from_options(options)
        rng = self.np_random
        if taxi is None:
            taxi = _START_CELLS[int(rng.integers(len(_START_CELLS)))]
        if passengers is None:
            passengers = []
            for _ in range(self.passengers):
                pickup = int(rng.integers(4))
                passengers.append((pickup, (pickup + int(rng.integers(1, 4))) % 4))
        self._taxi = taxi
        self._where = [pickup for pickup, _ in passengers]
        self._dest = [dest for _, dest in passengers]
        self._riding = self._where.index(_RIDING) if _RIDING in self._where else -1
        self._undelivered = self.passengers
        self._vector[:] = 0.0
        for i in range(self.passengers):
            self._write_slot(i)
        self._passenger_facts_changed()
        return self._observation(), self._info()

    def step(self, action: np.int64 | int) -> tuple[Observation, float, bool, bool, dict[str, Any]]:
        """Apply one action; see the class docstring for dynamics and rewards."""
        act = int(action)
        reward = -self.step_cost
        if 0 <= act < PICK:
            target = _MOVES[self._taxi][act]
            if target != self._taxi:
                self._taxi = target
                self._facts = None
        elif act == PICK:
            boarding = self._boardable()
            if boarding >= 0:
                self._where[boarding] = _RIDING
                self._riding = boarding
                self._write_slot(boarding)
                self._passenger_facts_changed()
                reward += self.pick_bonus
            else:
                reward -= self.wrong_action_penalty
        elif act == DROP:
            rider = self._riding
            if rider >= 0 and _DEPOT_OF_CELL[self._taxi] == self._dest[rider]:
                self._where[rider] = _DELIVERED
                self._riding = -1
                self._undelivered -= 1
                self._write_slot(rider)
                self._passenger_facts_changed()
                reward += self.delivery_bonus
            else:
                reward -= self.wrong_action_penalty
        else:
            raise ValueError(f"action must be in 0..5, got {action!r}")
        return self._observation(), reward, self._undelivered == 0, False, self._info()

    # -- the agent's cell -------------------------------------------------------------------

    @property
    def agent_cell(self) -> Cell:
        row, col = divmod(self._taxi, SIZE)
        return row, col

    def agent_cells(self) -> list[Cell]:
        """Every cell but the walls (depots included)."""
        return [divmod(i, SIZE) for i in range(SIZE * SIZE) if divmod(i, SIZE) not in WALL_CELLS]

    def place_agent(self, cell: Cell) -> tuple[Observation, dict[str, Any]]:
        row, col = parse_cell(cell, "cell", SIZE, SIZE)
        if (row, col) in WALL_CELLS:
            raise ValueError(f"the taxi cannot stand on the wall cell {(row, col)}")
        self._taxi = row * SIZE + col
        self._facts = None
        return self._observation(), self._info()

    # -- state helpers ----------------------------------------------------------------------

    def _boardable(self) -> int:
        """The passenger a pick would board now, or -1."""
        if self._riding >= 0:
            return -1
        depot = _DEPOT_OF_CELL[self._taxi]
        if depot < 0:
            return -1
        for i, where in enumerate(self._where):
            if where == depot:
                return i
        return -1

    def _write_slot(self, i: int) -> None:
        """Rewrite passenger ``i``'s 9 vector entries from its state."""
        base = SLOT_WIDTH * i
        self._vector[base : base + SLOT_WIDTH] = 0.0
        where = self._where[i]
        if where == _DELIVERED:
            return
        if where == _RIDING:
            self._vector[base + _IN_TAXI_BIT] = 1.0
        else:
            self._vector[base + where] = 1.0
        self._vector[base + _DEST_OFFSET + self._dest[i]] = 1.0

    def _passenger_facts_changed(self) -> None:
        # Passenger facts change only on a pick or a drop, so they are rebuilt only then; the
        # taxi's fact joins them when the frozenset is next needed.
        facts: list[str] = []
        for i, where in enumerate(self._where):
            if where == _DELIVERED:
                continue
            facts.append(self._in_taxi_facts[i] if where == _RIDING else self._at_facts[i][where])
            facts.append(self._dest_facts[i][self._dest[i]])
        self._passenger_facts = tuple(facts)
        self._facts = None

    def _observation(self) -> Observation:
        return {"image": _IMAGES[self._taxi].copy(), "objects": self._vector.copy()}

    def _info(self) -> dict[str, Any]:
        if self._facts is None:
            self._facts = frozenset((*self._passenger_facts, _TAXI_AT_FACTS[self._taxi]))
        bits = _MOVE_BITS[self._taxi]
        if self._boardable() >= 0:
            bits |= 1 << PICK
        rider = self._riding
        if rider >= 0 and _DEPOT_OF_CELL[self._taxi] == self._dest[rider]:
            bits |= 1 << DROP
        return {"facts": self._facts, "action_mask": action_mask(bits)}

    def _layout_from_options(
        self, options: Mapping[str, Any] | None
    ) -> tuple[int | None, list[tuple[int, int]] | None]:
        """The taxi cell and ``(where, dest)`` codes that ``options`` fixes (None where free)."""
        if options is None:
            return None, None
        check_option_keys(options, ("taxi", "passengers"))
        taxi = None
        if "taxi" in options:
            row, col = parse_cell(options["taxi"], "options['taxi']", SIZE, SIZE)
            if (row, col) in WALL_CELLS:
                raise ValueError(f"options['taxi'] {(row, col)} is a wall cell")
            taxi = row * SIZE + col
        passengers = None
        if "passengers" in options:
            passengers = self._parse_passengers(options["passengers"])
        return taxi, passengers

    def _parse_passengers(self, given: object) -> list[tuple[int, int]]:
        if not isinstance(given, Sequence) or isinstance(given, (str, bytes)):
            raise ValueError(f"options['passengers'] must be a list of pairs, got {given!r}")
        if len(given) != self.passengers:
            raise ValueError(
                f"options['passengers'] has {len(given)} entries but the env has "
                f"passengers={self.passengers}"
            )
        pickups = {name: i for i, name in enumerate(DEPOT_NAMES)} | {"taxi": _RIDING}
        parsed = []
        for i, entry in enumerate(given):
            what = f"options['passengers'][{i}]"
            if not isinstance(entry, (tuple, list)) or len(entry) != 2:
                raise ValueError(f"{what} must be a (pickup, destination) pair, got {entry!r}")
            pickup, dest = entry
            if not isinstance(pickup, str) or pickup not in pickups:
                raise ValueError(f"{what}: pickup {pickup!r} is not one of {', '.join(pickups)}")
            if not isinstance(dest, str) or dest not in DEPOT_NAMES:
                raise ValueError(
                    f"{what}: destination {dest!r} is not one of {', '.join(DEPOT_NAMES)}"
                )
            if pickup == dest:
                raise ValueError(f"{what}: pickup and destination are both {dest!r}")
            parsed.append((pickups[pickup], DEPOT_NAMES.index(dest)))
        if sum(where == _RIDING for where, _ in parsed) > 1:
            raise ValueError(
                "options['passengers']: at most one passenger can start in the taxi, got "
                f"{[i + 1 for i, (where, _) in enumerate(parsed) if where == _RIDING]}"
            )
        return parsed

    # -- rendering --------------------------------------------------------------------------

    def _render_ansi(self) -> str:
        rows = []
        for row in range(SIZE):
            chars = []
            for col in range(SIZE):
                cell = row * SIZE + col
                if cell == self._taxi:
                    chars.append("@")
                elif (row, col) in WALL_CELLS:
                    chars.append("#")
                elif _DEPOT_OF_CELL[cell] >= 0:
                    chars.append(DEPOT_NAMES[_DEPOT_OF_CELL[cell]].upper())
                else:
                    chars.append(".")
            rows.append("".join(chars))
        row, col = divmod(self._taxi, SIZE)
        rider = f"p{self._riding + 1}" if self._riding >= 0 else "nobody"
        lines = [*bordered(rows), f"taxi (@) at ({row},{col}) carrying {rider}"]
        for i, where in enumerate(self._where):
            if where == _DELIVERED:
                lines.append(f"p{i + 1}: delivered")
                continue
            place = (
                "in the taxi" if where == _RIDING else f"waiting at {DEPOT_NAMES[where].upper()}"
            )
            lines.append(f"p{i + 1}: {place}, going to {DEPOT_NAMES[self._dest[i]].upper()}")
        return "\n".join(lines) + "\n"

    def _render_rgb(self) -> NDArray[np.uint8]:
        per_line = (SIZE * _CELL_PX) // _LEGEND_ENTRY_PX
        legend_lines = -(-self.passengers // per_line)
        grid_px = SIZE * _CELL_PX
        picture = draw.canvas(grid_px + legend_lines * _LEGEND_LINE_PX + 4, grid_px, draw.WHITE)
        for row in range(SIZE):
            for col in range(SIZE):
                top, left = row * _CELL_PX, col * _CELL_PX
                depot = _DEPOT_OF_CELL[row * SIZE + col]
                if (row, col) in WALL_CELLS:
                    colour: draw.Colour = _WALL
                elif depot >= 0:
                    colour = draw.tint(_DEPOT_COLOURS[depot], 0.6)
                else:
                    colour = _ROAD
                draw.fill_rect(picture, top, left, _CELL_PX, _CELL_PX, colour)
                draw.frame_rect(picture, top, left, _CELL_PX, _CELL_PX, _GRID_LINE)
                if depot >= 0:
                    draw.draw_text(
                        picture, DEPOT_NAMES[depot], top + 2, left + 2, _DEPOT_COLOURS[depot], 2
                    )
        taxi_row, taxi_col = divmod(self._taxi, SIZE)
        top, left = taxi_row * _CELL_PX, taxi_col * _CELL_PX
        draw.fill_rect(picture, top + 20, left + 3, 11, _CELL_PX - 6, draw.BLACK)
        draw.fill_rect(picture, top + 21, left + 4, 9, _CELL_PX - 8, _TAXI)
        if self._riding >= 0:
            self._draw_passenger(picture, self._riding, top + 25, left + _CELL_PX // 2)
        waiting_here = [0] * len(DEPOT_CELLS)
        for i, where in enumerate(self._where):
            if where >= _RIDING:
                continue
            spot_row, spot_col = _WAITING_SPOTS[waiting_here[where] % len(_WAITING_SPOTS)]
            waiting_here[where] += 1
            depot_row, depot_col = DEPOT_CELLS[where]
            self._draw_passenger(
                picture, i, depot_row * _CELL_PX + spot_row, depot_col * _CELL_PX + spot_col
            )
        for i, where in enumerate(self._where):
            line, column = divmod(i, per_line)
            top = grid_px + 3 + line * _LEGEND_LINE_PX
            left = 2 + column * _LEGEND_ENTRY_PX
            if where == _DELIVERED:
                label, colour = f"{i + 1}:OK", draw.BLACK
            else:
                origin = "T" if where == _RIDING else DEPOT_NAMES[where]
                label = f"{i + 1}:{origin}>{DEPOT_NAMES[self._dest[i]]}"
                colour = _DEPOT_COLOURS[self._dest[i]]
            draw.draw_text(picture, label, top, left, colour, 2)
        return picture

    def _draw_passenger(self, picture: draw.Canvas, i: int, row: int, col: int) -> None:
        """Passenger ``i`` as a disc in its destination's colour, with its number."""
        colour = _DEPOT_COLOURS[self._dest[i]]
        draw.fill_disc(picture, row, col, 5, colour, outline=draw.BLACK)
        draw.draw_text_centred(picture, str((i + 1) % 10), row, col, draw.ink_for(colour))
