"""Craftworld's two render modes: a text grid (``ansi``) and a labelled picture
(``rgb_array``), drawn from each cell's object type, the agent's cell and what it holds."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

from hdreprel.envs import draw
from hdreprel.envs.base import bordered
from hdreprel.envs.craftworld_maps import EMPTY, OBJECT_TYPES, ROCK, SIZE, TREE

# rgb_array picture: 24 px cells, a status line under the grid.
_CELL_PX = 24
_TYPE_COLOURS: tuple[draw.Colour, ...] = (
    (127, 127, 127),  # rock
    (214, 39, 40),  # hammer
    (34, 120, 50),  # tree
    (31, 119, 180),  # axe
    (222, 160, 80),  # bread
    (140, 86, 45),  # wood
    (148, 103, 189),  # house
    (230, 200, 40),  # wheat
)
_TYPE_CODES = ("RO", "HA", "TR", "AX", "BR", "WO", "HO", "WH")
_GROUND = (238, 238, 228)
_GRID_LINE = (205, 205, 195)
_AGENT = (20, 60, 230)
_STATUS_PX = 16


def render_ansi(kinds: Sequence[int], agent: int, held: int, task: str) -> str:
    """The map as text, 3 characters per cell (``@`` the agent), then the agent's cell, what it
    holds and the task, then the legend: ``kinds`` each cell's object type (:data:`EMPTY`:
    none), ``held`` the held type."""
    rows = []
    for row in range(SIZE):
        cells = []
        for col in range(SIZE):
            cell = row * SIZE + col
            kind = kinds[cell]
            if kind != EMPTY:
                code = _TYPE_CODES[kind].lower()
                cells.append(("@" if cell == agent else " ") + code)
            else:
                cells.append("  @" if cell == agent else "  .")
        rows.append("".join(cells))
    row, col = divmod(agent, SIZE)
    held_name = OBJECT_TYPES[held] if held != EMPTY else "nothing"
    legend = ", ".join(
        f"{code.lower()} {name}" for code, name in zip(_TYPE_CODES, OBJECT_TYPES, strict=True)
    )
    lines = [
        *bordered(rows),
        f"agent (@) at ({row},{col}) holding {held_name}; task {task}",
        legend,
    ]
    return "\n".join(lines) + "\n"


def render_rgb(kinds: Sequence[int], agent: int, held: int) -> NDArray[np.uint8]:
    """The map as a picture: every object coloured and labelled, the agent as a blue frame,
    the held object in a status line under the grid."""
    grid_px = SIZE * _CELL_PX
    picture = draw.canvas(grid_px + _STATUS_PX, grid_px, draw.WHITE)
    for row in range(SIZE):
        for col in range(SIZE):
            top, left = row * _CELL_PX, col * _CELL_PX
            draw.fill_rect(picture, top, left, _CELL_PX, _CELL_PX, _GROUND)
            draw.frame_rect(picture, top, left, _CELL_PX, _CELL_PX, _GRID_LINE)
            kind = kinds[row * SIZE + col]
            if kind != EMPTY:
                _draw_object(picture, kind, top, left)
    row, col = divmod(agent, SIZE)
    draw.frame_rect(picture, row * _CELL_PX, col * _CELL_PX, _CELL_PX, _CELL_PX, _AGENT, 3)
    status_top = grid_px + 3
    if held != EMPTY:
        draw.draw_text(picture, "HOLDING", status_top, 3, draw.BLACK, 2)
        badge_left = 3 + draw.text_width("HOLDING ", 2)
        draw.fill_rect(picture, status_top - 2, badge_left, 14, 18, _TYPE_COLOURS[held])
        draw.draw_text_centred(
            picture,
            _TYPE_CODES[held],
            status_top + 5,
            badge_left + 9,
            draw.ink_for(_TYPE_COLOURS[held]),
        )
        draw.draw_text(picture, OBJECT_TYPES[held], status_top, badge_left + 22, draw.BLACK, 2)
    else:
        draw.draw_text(picture, "HANDS EMPTY", status_top, 3, draw.BLACK, 2)
    return picture


def _draw_object(picture: draw.Canvas, kind: int, top: int, left: int) -> None:
    """An object as a filled square in its type colour with its two-letter code;
    obstacles (rock, tree) fill their cell, carriable things and targets are smaller."""
    inset = 2 if kind in (ROCK, TREE) else 5
    colour = _TYPE_COLOURS[kind]
    size = _CELL_PX - 2 * inset
    draw.fill_rect(picture, top + inset, left + inset, size, size, colour)
    draw.draw_text_centred(
        picture,
        _TYPE_CODES[kind],
        top + _CELL_PX // 2,
        left + _CELL_PX // 2,
        draw.ink_for(colour),
    )
