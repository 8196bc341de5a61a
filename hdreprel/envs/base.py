"""What the hybrid grid worlds share: actions, grid tables, fact text, argument checks.

Cells are addressed two ways: ``(row, col)`` pairs at the API (row 0 at the top), and a flat
index ``row * width + col`` inside the step functions, where plain ints keep a step cheap.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from collections.abc import Collection, Mapping
from typing import Any

import gymnasium as gym
import numpy as np
from numpy.typing import NDArray

from hdreprel.text import plural

Cell = tuple[int, int]
Observation = dict[str, NDArray[np.float32]]
"""What every env returns: ``{"image": (C, H, W) float32, "objects": (D,) float32}``."""

IMAGE_SCALE = 2
"""Image values are multiples of ``1 / IMAGE_SCALE`` in ``[0, 255 / IMAGE_SCALE]``: the
replay buffers and the grounding network keep each image as ``uint8`` codes ``value *
IMAGE_SCALE`` (an eighth of float32's memory), exactly or not at all (:func:`image_codes`)."""

UP, DOWN, LEFT, RIGHT, PICK, DROP = range(6)
N_ACTIONS = 6
ACTION_NAMES = ("up", "down", "left", "right", "pick", "drop")
_MOVE_DELTAS: tuple[Cell, ...] = ((-1, 0), (1, 0), (0, -1), (0, 1))

# Every possible action mask, indexed by its bits (bit a set = action a can change something).
# A step hands out a copy of a row, so no mask array is built from Python values per step.
_MASK_TABLE: NDArray[np.int8] = np.array(
    [[(bits >> action) & 1 for action in range(N_ACTIONS)] for bits in range(1 << N_ACTIONS)],
    dtype=np.int8,
)


def image_codes(image: NDArray[np.float32], image_scale: int = IMAGE_SCALE) -> NDArray[np.uint8]:
    """The ``uint8`` codes ``value * image_scale`` of one or more images; a ValueError if
    ``codes / image_scale`` would not give them back bit for bit."""
    scale = np.float32(image_scale)
    with np.errstate(invalid="ignore"):  # NaN or out of range: caught just below
        codes: NDArray[np.uint8] = np.rint(image * scale).astype(np.uint8)
    # Decoding (the same float32 division as the buffers' image_values) must give the image
    # back; a value out of [0, 255 / scale] wraps around in uint8 and fails this too, as NaN.
    if not np.array_equal(codes / scale, image):
        raise ValueError(
            f"image values are not multiples of 1/{image_scale} in [0, {255 / image_scale:g}]: "
            "the replay buffers keep images as uint8 codes value * "
            f"{image_scale}, which would not store them exactly (docs/environments.md)"
        )
    return codes


def action_mask(bits: int) -> NDArray[np.int8]:
    """A fresh int8 mask of the 6 actions from a bit set (bit ``a`` for action ``a``)."""
    mask: NDArray[np.int8] = _MASK_TABLE[bits].copy()
    return mask


def move_table(
    height: int, width: int, blocked: Collection[Cell] = ()
) -> tuple[tuple[int, ...], ...]:
    """For each flat cell index, the cell each of the 4 moves (up, down, left, right) leads to.

    A move off the grid or into a ``blocked`` cell leads back to the same cell.
    """
    table = []
    for row in range(height):
        for col in range(width):
            here = row * width + col
            targets = []
            for d_row, d_col in _MOVE_DELTAS:
                r, c = row + d_row, col + d_col
                inside = 0 <= r < height and 0 <= c < width
                targets.append(r * width + c if inside and (r, c) not in blocked else here)
            table.append(tuple(targets))
    return tuple(table)


def cell_term(row: int, col: int) -> str:
    """The Prolog term naming a cell, as it appears in facts: ``cell(R,C)``."""
    return f"cell({row},{col})"


def reward_constant(name: str, value: float) -> float:
    """``value`` as a float, or a ValueError naming the constructor argument when not finite."""
    number = float(value)
    if not math.isfinite(number):
        raise ValueError(f"{name} must be a finite number, got {value!r}")
    return number


def check_option_keys(options: Mapping[str, Any], allowed: Collection[str]) -> None:
    """Raise a ValueError naming any reset option the env does not know."""
    unknown = sorted(set(options) - set(allowed))
    if unknown:
        raise ValueError(
            f"unknown reset {plural(len(unknown), 'option')} {', '.join(map(repr, unknown))}; "
            f"known options: {', '.join(sorted(allowed))}"
        )


def parse_cell(value: object, what: str, height: int, width: int) -> Cell:
    """Check that ``value`` is a ``(row, col)`` pair of ints on the grid and return it."""
    if isinstance(value, (str, bytes)) or not isinstance(value, (tuple, list)) or len(value) != 2:
        raise ValueError(f"{what} must be a (row, col) pair, got {value!r}")
    row, col = value
    if not all(isinstance(v, (int, np.integer)) and not isinstance(v, bool) for v in (row, col)):
        raise ValueError(f"{what} must be a (row, col) pair of ints, got {value!r}")
    if not (0 <= row < height and 0 <= col < width):
        raise ValueError(f"{what} {(int(row), int(col))} is off the {height}x{width} grid")
    return int(row), int(col)


class GridEnv(gym.Env[dict[str, Any], np.int64], ABC):
    """Base of the hybrid grid worlds: render-mode handling and the ``render`` dispatch.

    Subclasses draw the two render modes: ``ansi`` (a text grid with a legend) and
    ``rgb_array`` (a uint8 picture for people, showing more than the agent's image).
    """

    # Declared as gymnasium.Env declares it (a plain attribute, not a ClassVar).
    metadata: dict[str, Any] = {  # noqa: RUF012
        "render_modes": ["ansi", "rgb_array"],
        "render_fps": 4,
    }

    def __init__(self, render_mode: str | None = None) -> None:
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(
                f"render_mode {render_mode!r} is not one of {self.metadata['render_modes']}"
            )
        self.render_mode = render_mode

    def render(self) -> str | NDArray[np.uint8] | None:
        """The current state as text (``ansi``) or a picture (``rgb_array``)."""
        if self.render_mode is None:
            gym.logger.warn(
                "render() was called without a render_mode; pass render_mode='ansi' or "
                "'rgb_array' when making the env"
            )
            return None
        if self.render_mode == "ansi":
            return self._render_ansi()
        return self._render_rgb()

    # -- the agent's cell, for tools that ask "what would the agent do here?" ---------------

    @property
    @abstractmethod
    def agent_cell(self) -> Cell:
        """The ``(row, col)`` of the agent (the taxi) in the current state."""

    @abstractmethod
    def agent_cells(self) -> list[Cell]:
        """The cells the agent could stand on in the current state, row-major: what
        ``place_agent`` accepts."""

    @abstractmethod
    def place_agent(self, cell: Cell) -> tuple[Observation, dict[str, Any]]:
        """Move the agent to ``cell`` outside the dynamics (no step, no reward, the rest of
        the state kept) and return the observation and info there, as ``step`` would."""

    @abstractmethod
    def _render_ansi(self) -> str: ...

    @abstractmethod
    def _render_rgb(self) -> NDArray[np.uint8]: ...


def bordered(rows: list[str]) -> list[str]:
    """Text grid rows framed with ``+---+`` / ``|`` borders."""
    line = "+" + "-" * len(rows[0]) + "+"
    return [line, *(f"|{row}|" for row in rows), line]
