"""Files written whole or not at all, and text files read as UTF-8 with an error that names them.

Every file the package writes for a user to keep (a run's config, metrics and checkpoints, a
grid's results, a report, the README's generated lines) goes through ``write_atomic`` or
``replacing``: a reader sees the old file or the new one, never half of one, and a full disk
leaves the old file and no temporary behind.
"""

from __future__ import annotations

import os
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path


class FileWriteError(OSError):
    """A file that could not be written; the message names it and says why."""


@contextmanager
def replacing(target: Path, suffix: str = ".tmp") -> Iterator[Path]:
    """A temporary path beside ``target`` (its name and ``suffix``) for the caller to write;
    on leaving, it replaces ``target`` in one step. If the writing raises, the temporary is
    removed and ``target`` is left as it was. ``suffix`` keeps the extension a writer reads
    the format from (``".tmp.png"`` for matplotlib)."""
    tmp = target.with_name(target.name + suffix)
    try:
        yield tmp
        os.replace(tmp, target)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def write_atomic(target: Path, data: bytes | str) -> None:
    """Write ``data`` (``str`` as UTF-8) to ``target`` whole or not at all, synced to disk
    before it replaces the old file; a FileWriteError names the file."""
    payload = data.encode() if isinstance(data, str) else data
    try:
        with replacing(target) as tmp, open(tmp, "wb") as f:
            f.write(payload)
            f.flush()
            os.fsync(f.fileno())
    except OSError as e:
        raise FileWriteError(f"cannot write {target}: {e.strerror or e}") from e


class NotUTF8Error(ValueError):
    """A file read as text that is not UTF-8: ``path``, the ``offset`` of its first byte that
    is not, and that ``byte``."""

    def __init__(self, path: Path, what: str, offset: int, byte: int) -> None:
        self.path, self.offset, self.byte = path, offset, byte
        super().__init__(f"{path} is not {what}: not UTF-8 text at byte {offset}")


def read_text(path: Path, what: str = "text") -> str:
    """The UTF-8 text of ``path``; a NotUTF8Error (a ValueError) names the file and the first
    byte that is not UTF-8 (``what`` the file should have been: "a TOML file", "a metrics
    file"), and an OSError says why it could not be read."""
    data = path.read_bytes()
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as e:
        raise NotUTF8Error(path, what, e.start, e.object[e.start]) from e
