"""The README's generated lines: a grid's summary table written between two marker lines, the
rest of the file kept as it is."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

from hdreprel.files import NotUTF8Error, read_text, write_atomic


def readme_markers(grid: str) -> tuple[str, str]:
    """The lines between which ``hdreprel report --readme`` writes a grid's table."""
    return (
        f"<!-- results of the grid {grid}: written by hdreprel report, do not edit -->",
        f"<!-- end of the results of the grid {grid} -->",
    )


def readme_lines(path: Path, grid: str) -> tuple[list[str], int, int]:
    """The lines of the README ``path`` and the indices of ``readme_markers(grid)`` in it; a
    ValueError names the file where it is no readable UTF-8 text file or lacks a marker, or
    they come in the wrong order."""
    begin, end = readme_markers(grid)
    if path.is_dir():
        raise ValueError(f"--readme {path} is a folder, not a file")
    try:
        kept = read_text(path, "a README").splitlines()
    except OSError as e:
        raise ValueError(f"--readme {path}: cannot read it: {e.strerror or e}") from e
    except NotUTF8Error as e:
        raise ValueError(
            f"--readme {path} is not UTF-8 text (byte {e.byte:#04x} at offset {e.offset})"
        ) from e
    for marker in (begin, end):
        if marker not in kept:
            raise ValueError(f"{path}: no line {marker!r} to write the table of {grid} at")
    first, last = kept.index(begin), kept.index(end)
    if last < first:
        raise ValueError(f"{path}: {end!r} comes before {begin!r}")
    return kept, first, last


def update_readme(path: Path, grid: str, lines: Sequence[str]) -> None:
    """Replace what stands between ``readme_markers(grid)`` in ``path`` with ``lines``; a file
    that ``readme_lines`` refuses is a ValueError naming it."""
    kept, first, last = readme_lines(path, grid)
    new = [*kept[: first + 1], *lines, *kept[last:]]
    write_atomic(path, "\n".join(new) + "\n")
