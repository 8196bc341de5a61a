"""The garden of tests/data/garden/garden.pl: a gardener on a 7x7 lawn, a well and two
plants to water, a watering can that is full or empty.

Actions: 0-3 move (up, down, left, right), 4 fill (at the well, with an empty can), 5 pour
(on an unwatered plant, with a full can). The image shows the gardener alone, 0.5 with an
empty can and 1 with a full one: ``gardener_at`` and ``can_full`` are latent. The vector
holds the well's and each plant's cell, then whether each plant is watered. -1 a step, +30
when the task is done (both plants watered, or p1 for ``water_p1``).
"""

from __future__ import annotations

from typing import Any

import numpy as np
from gymnasium import spaces
from numpy.typing import NDArray

from hdreprel.envs import Cell, GridEnv, Observation, action_mask, bordered, cell_term, draw

SIZE = 7
CELLS = tuple((r, c) for r in range(SIZE) for c in range(SIZE))
PLANTS = ("p1", "p2")
TASKS = {"water_all": PLANTS, "water_p1": ("p1",)}
FILL, POUR = 4, 5
_MOVES: tuple[Cell, ...] = ((-1, 0), (1, 0), (0, -1), (0, 1))


class GardenEnv(GridEnv):
    """Water the plants: fill the can at the well, pour it on a plant, again."""

    def __init__(self, task: str = "water_all", render_mode: str | None = None) -> None:
        super().__init__(render_mode)
        if task not in TASKS:
            raise ValueError(f"unknown task {task!r}; known tasks: {', '.join(TASKS)}")
        self.task = task
        self.action_space = spaces.Discrete(6)
        self.observation_space = spaces.Dict(
            {
                "image": spaces.Box(0.0, 1.0, (1, SIZE, SIZE), np.float32),
                "objects": spaces.Box(0.0, 1.0, (8,), np.float32),
            }
        )
        self._gardener: Cell = (0, 0)
        self._well: Cell = (0, 0)
        self._plants: dict[str, Cell] = {}
        self._watered: set[str] = set()
        self._full = False

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[Observation, dict[str, Any]]:
        super().reset(seed=seed)
        cells = [CELLS[int(i)] for i in self.np_random.choice(len(CELLS), 4, replace=False)]
        self._gardener, self._well = cells[0], cells[1]
        self._plants = dict(zip(PLANTS, cells[2:], strict=True))
        self._watered = set()
        self._full = False
        return self._observation(), self._info()

    def step(self, action: np.int64 | int) -> tuple[Observation, float, bool, bool, dict[str, Any]]:
        act = int(action)
        reward, terminated = -1.0, False
        if 0 <= act < FILL:
            self._gardener = self._moved(act)
        elif act == FILL:
            if self._gardener == self._well:
                self._full = True
        elif act == POUR:
            plant = self._plant_here()
            if plant is not None and self._full and plant not in self._watered:
                self._watered.add(plant)
                self._full = False
                terminated = set(TASKS[self.task]) <= self._watered
                reward += 30.0 * terminated
        else:
            raise ValueError(f"action must be in 0..5, got {action!r}")
        return self._observation(), reward, terminated, False, self._info()

    @property
    def agent_cell(self) -> Cell:
        return self._gardener

    def agent_cells(self) -> list[Cell]:
        return list(CELLS)

    def place_agent(self, cell: Cell) -> tuple[Observation, dict[str, Any]]:
        self._gardener = (int(cell[0]), int(cell[1]))
        return self._observation(), self._info()

    def _moved(self, move: int) -> Cell:
        row, col = self._gardener[0] + _MOVES[move][0], self._gardener[1] + _MOVES[move][1]
        return (row, col) if 0 <= row < SIZE and 0 <= col < SIZE else self._gardener

    def _plant_here(self) -> str | None:
        return next((p for p, c in self._plants.items() if c == self._gardener), None)

    def _observation(self) -> Observation:
        image = np.zeros((1, SIZE, SIZE), dtype=np.float32)
        image[0, self._gardener[0], self._gardener[1]] = 1.0 if self._full else 0.5
        vector = np.zeros(8, dtype=np.float32)
        for i, (row, col) in enumerate((self._well, *self._plants.values())):
            vector[2 * i : 2 * i + 2] = ((row + 1) / SIZE, (col + 1) / SIZE)
        for i, plant in enumerate(PLANTS):
            vector[6 + i] = float(plant in self._watered)
        return {"image": image, "objects": vector}

    def _info(self) -> dict[str, Any]:
        facts = {f"gardener_at({cell_term(*self._gardener)})"}
        facts |= {
            f"at({p},{cell_term(*c)})" for p, c in (("well", self._well), *self._plants.items())
        }
        facts |= {f"watered({p})" for p in self._watered}
        if self._full:
            facts.add("can_full")
        bits = sum(1 << m for m in range(FILL) if self._moved(m) != self._gardener)
        if self._gardener == self._well and not self._full:
            bits |= 1 << FILL
        plant = self._plant_here()
        if plant is not None and self._full and plant not in self._watered:
            bits |= 1 << POUR
        return {"facts": frozenset(facts), "action_mask": action_mask(bits)}

    def _render_ansi(self) -> str:
        rows = [["."] * SIZE for _ in range(SIZE)]
        rows[self._well[0]][self._well[1]] = "W"
        for plant, (r, c) in self._plants.items():
            rows[r][c] = "*" if plant in self._watered else "p"
        rows[self._gardener[0]][self._gardener[1]] = "@"
        can = "full" if self._full else "empty"
        return "\n".join([*bordered(["".join(r) for r in rows]), f"can {can}"]) + "\n"

    def _render_rgb(self) -> NDArray[np.uint8]:
        picture = draw.canvas(SIZE * 8, SIZE * 8, draw.WHITE)
        row, col = self._gardener
        draw.fill_rect(picture, row * 8, col * 8, 8, 8, draw.BLACK)
        return picture
