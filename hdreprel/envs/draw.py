"""Tiny numpy-only raster helpers for the envs' ``rgb_array`` pictures.

The pictures are drawn into ``(height, width, 3)`` uint8 canvases with filled rectangles, discs
and a 3x5 bitmap font, so rendering needs nothing beyond numpy (no PIL, no OpenCV).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

Colour = tuple[int, int, int]
Canvas = NDArray[np.uint8]

BLACK: Colour = (0, 0, 0)
WHITE: Colour = (255, 255, 255)

# Each glyph is 5 rows of 3 columns; "#" is ink.
_GLYPHS: dict[str, tuple[str, str, str, str, str]] = {
    "A": (".#.", "#.#", "###", "#.#", "#.#"),
    "B": ("##.", "#.#", "##.", "#.#", "##."),
    "C": (".##", "#..", "#..", "#..", ".##"),
    "D": ("##.", "#.#", "#.#", "#.#", "##."),
    "E": ("###", "#..", "##.", "#..", "###"),
    "F": ("###", "#..", "##.", "#..", "#.."),
    "G": (".##", "#..", "#.#", "#.#", ".##"),
    "H": ("#.#", "#.#", "###", "#.#", "#.#"),
    "I": ("###", ".#.", ".#.", ".#.", "###"),
    "J": ("..#", "..#", "..#", "#.#", ".#."),
    "K": ("#.#", "#.#", "##.", "#.#", "#.#"),
    "L": ("#..", "#..", "#..", "#..", "###"),
    "M": ("#.#", "###", "###", "#.#", "#.#"),
    "N": ("##.", "#.#", "#.#", "#.#", "#.#"),
    "O": (".#.", "#.#", "#.#", "#.#", ".#."),
    "P": ("##.", "#.#", "##.", "#..", "#.."),
    "Q": (".#.", "#.#", "#.#", "##.", ".##"),
    "R": ("##.", "#.#", "##.", "#.#", "#.#"),
    "S": (".##", "#..", ".#.", "..#", "##."),
    "T": ("###", ".#.", ".#.", ".#.", ".#."),
    "U": ("#.#", "#.#", "#.#", "#.#", "###"),
    "V": ("#.#", "#.#", "#.#", "#.#", ".#."),
    "W": ("#.#", "#.#", "###", "###", "#.#"),
    "X": ("#.#", "#.#", ".#.", "#.#", "#.#"),
    "Y": ("#.#", "#.#", ".#.", ".#.", ".#."),
    "Z": ("###", "..#", ".#.", "#..", "###"),
    "0": ("###", "#.#", "#.#", "#.#", "###"),
    "1": (".#.", "##.", ".#.", ".#.", "###"),
    "2": ("##.", "..#", ".#.", "#..", "###"),
    "3": ("##.", "..#", ".#.", "..#", "##."),
    "4": ("#.#", "#.#", "###", "..#", "..#"),
    "5": ("###", "#..", "##.", "..#", "##."),
    "6": (".##", "#..", "###", "#.#", "###"),
    "7": ("###", "..#", ".#.", ".#.", ".#."),
    "8": ("###", "#.#", "###", "#.#", "###"),
    "9": ("###", "#.#", "###", "..#", "##."),
    ":": ("...", ".#.", "...", ".#.", "..."),
    ">": ("#..", ".#.", "..#", ".#.", "#.."),
    "-": ("...", "...", "###", "...", "..."),
    " ": ("...", "...", "...", "...", "..."),
}
_GLYPH_MASKS: dict[str, NDArray[np.bool_]] = {
    char: np.array([[c == "#" for c in row] for row in rows], dtype=bool)
    for char, rows in _GLYPHS.items()
}
GLYPH_HEIGHT = 5
GLYPH_WIDTH = 3


def canvas(height: int, width: int, colour: Colour) -> Canvas:
    """A new ``(height, width, 3)`` uint8 picture filled with ``colour``."""
    picture = np.empty((height, width, 3), dtype=np.uint8)
    picture[:, :] = colour
    return picture


def fill_rect(
    picture: Canvas, top: int, left: int, height: int, width: int, colour: Colour
) -> None:
    """Paint an axis-aligned rectangle (clipped to the picture)."""
    picture[max(top, 0) : top + height, max(left, 0) : left + width] = colour


def frame_rect(
    picture: Canvas,
    top: int,
    left: int,
    height: int,
    width: int,
    colour: Colour,
    thickness: int = 1,
) -> None:
    """Paint the border of a rectangle, ``thickness`` pixels wide, inside its bounds."""
    fill_rect(picture, top, left, thickness, width, colour)
    fill_rect(picture, top + height - thickness, left, thickness, width, colour)
    fill_rect(picture, top, left, height, thickness, colour)
    fill_rect(picture, top, left + width - thickness, height, thickness, colour)


def fill_disc(
    picture: Canvas,
    centre_row: int,
    centre_col: int,
    radius: int,
    colour: Colour,
    outline: Colour | None = None,
) -> None:
    """Paint a filled disc, optionally with a one-pixel outline of another colour."""
    rows, cols = np.ogrid[: picture.shape[0], : picture.shape[1]]
    distance2 = (rows - centre_row) ** 2 + (cols - centre_col) ** 2
    if outline is not None:
        picture[distance2 <= radius * radius] = outline
        radius -= 1
    picture[distance2 <= radius * radius] = colour


def text_width(text: str, scale: int = 1) -> int:
    """Width in pixels of ``text`` drawn by :func:`draw_text` (one blank column between glyphs)."""
    return max(len(text) * (GLYPH_WIDTH + 1) - 1, 0) * scale


def draw_text(
    picture: Canvas, text: str, top: int, left: int, colour: Colour, scale: int = 1
) -> None:
    """Draw upper-case ``text`` with the 3x5 font, each font pixel a ``scale``-sized square.

    Characters the font lacks are drawn as blanks, so a label never raises at render time.
    """
    for index, char in enumerate(text.upper()):
        mask = _GLYPH_MASKS.get(char)
        if mask is None:
            continue
        big = np.kron(mask, np.ones((scale, scale), dtype=bool))
        x = left + index * (GLYPH_WIDTH + 1) * scale
        region = picture[top : top + big.shape[0], x : x + big.shape[1]]
        region[big[: region.shape[0], : region.shape[1]]] = colour


def draw_text_centred(
    picture: Canvas, text: str, centre_row: int, centre_col: int, colour: Colour, scale: int = 1
) -> None:
    """Draw ``text`` so that its box is centred on the given pixel."""
    top = centre_row - (GLYPH_HEIGHT * scale) // 2
    left = centre_col - text_width(text, scale) // 2
    draw_text(picture, text, top, left, colour, scale)


def ink_for(background: Colour) -> Colour:
    """Black or white, whichever reads better on ``background`` (by perceived luminance)."""
    red, green, blue = background
    return BLACK if 0.299 * red + 0.587 * green + 0.114 * blue > 140 else WHITE


def tint(colour: Colour, amount: float) -> Colour:
    """``colour`` mixed towards white by ``amount`` in [0, 1] (pastel fills under labels)."""
    red, green, blue = (round(c + (255 - c) * amount) for c in colour)
    return (red, green, blue)
