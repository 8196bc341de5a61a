"""The checks every TOML file of the package gets (a grid file, a domain's declaration): read as
UTF-8 TOML, each table's keys known and the required ones there, each value of its kind; every
mistake an error of the caller's kind (a FileKeyError) naming the file and the key.

    toml = TomlFile(path, GridError)
    data = toml.read("the grid file")
    toml.keys("", data, ("grid", "train", "tasks"))
    header = toml.table("grid", data.get("grid", {}))
    toml.expect("grid.name", name, isinstance(name, str), "a string")
"""

from __future__ import annotations

import sys
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any, NoReturn

from hdreprel.errors import FileKeyError
from hdreprel.files import NotUTF8Error, read_text

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - Python 3.10
    import tomli as tomllib


@dataclass(frozen=True)
class TomlFile:
    """A TOML file being checked; ``error`` is the FileKeyError each mistake in it raises."""

    path: Path
    error: type[FileKeyError]

    def fail(self, key: str, message: str) -> NoReturn:
        """Raise the file's error for ``key`` ("" for the file as a whole)."""
        raise self.error(self.path, key, message)

    def read(self, what: str) -> dict[str, Any]:
        """The file's tables; ``what`` the file is in the message of one that cannot be read
        ("the grid file")."""
        try:
            data: dict[str, Any] = tomllib.loads(read_text(self.path, "a TOML file"))
        except NotUTF8Error as e:
            self.fail("", f"not UTF-8 text (byte {e.byte:#04x} at offset {e.offset})")
        except OSError as e:
            self.fail("", f"cannot read {what}: {e.strerror or e}")
        except tomllib.TOMLDecodeError as e:
            self.fail("", f"not valid TOML: {e}")
        return data

    def keys(
        self,
        where: str,
        table: Mapping[str, Any],
        known: tuple[str, ...],
        required: Mapping[str, str] | None = None,
    ) -> None:
        """Each key of the table at ``where`` ("" for the top) is one of ``known``, and each of
        ``required`` is there (its value says what the key gives, for the message)."""
        for key in table:
            if key not in known:
                self.fail(_key(where, key), f"unknown key; expected one of {', '.join(known)}")
        for key, gives in (required or {}).items():
            if key not in table:
                self.fail(_key(where, key), f"missing: {gives}" if gives else "missing")

    def table(self, key: str, value: Any) -> dict[str, Any]:
        """``value``, the table at ``key``; None (the caller's ``get``) is a missing one."""
        if value is None:
            self.fail(key, "missing")
        self.expect(key, value, isinstance(value, dict), "a table")
        table: dict[str, Any] = value
        return table

    def expect(self, key: str, value: Any, ok: bool, expected: str) -> None:
        """Unless ``ok``, the value at ``key`` is not what it should be: ``expected``."""
        if not ok:
            self.fail(key, f"expected {expected}, not {value!r}")

    def count(self, key: str, value: Any, what: str = "a step count") -> int:
        """``value``, an integer of at least 1 (``what`` it counts, for the message)."""
        self.expect(key, value, is_int(value) and value >= 1, f"{what} >= 1")
        return int(value)


def is_int(value: Any) -> bool:
    """Whether a TOML value is an integer (TOML's true is no 1)."""
    return isinstance(value, int) and not isinstance(value, bool)


def _key(where: str, key: str) -> str:
    return f"{where}.{key}" if where else key
