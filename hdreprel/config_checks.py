"""How a config field's value is checked: its type against the field's default's, and its
range. ``hdreprel.config``'s sections check their own fields with these (a ConfigError naming
the field), and a TOML table of training flags, a grid file's or a domain declaration's, has
each value checked as it is written there (a FlagError naming the key)."""

from __future__ import annotations

import ast
import math
from collections.abc import Iterable
from dataclasses import fields
from typing import Any

from hdreprel.errors import ConfigError

SEED_LIMIT = 2**32
"""Every seed is in [0, SEED_LIMIT): numpy's global seeding, which a run's seed goes to, takes
no other, and the reset seeds of eval, explain, plan and check keep to the same range."""


class FlagError(ValueError):
    """A key of a table of training flags (a grid file's, a domain declaration's) that is no
    flag, or a value of the wrong type: ``key`` is the key as written."""

    def __init__(self, key: str, message: str) -> None:
        self.key, self.message = key, message
        super().__init__(f"{key}: {message}")


def check_types(section: Any) -> None:
    """Each field of a section (a dataclass) has its default's type (``check_type``), or is
    None where the field's ``metadata["none"]`` allows it."""
    for f in fields(section):
        value = getattr(section, f.name)
        if not (value is None and f.metadata["none"]):
            check_type(f.name, value, f.default)


def check_ranges(owner: Any, checks: Iterable[tuple[str, bool, str]]) -> None:
    """Raise for the first ``(field, ok, expected)`` of ``owner`` that is not ok."""
    for name, ok, expected in checks:
        if not ok:
            raise ConfigError(
                name, f"config {name}={getattr(owner, name)!r} is out of range: expected {expected}"
            )


def check_type(name: str, value: Any, default: Any) -> None:
    """A field's value must have its default's type (an int does for a float); floats must
    be finite (``--lr inf`` trained NaN from the first update)."""
    kind = type(default)
    if not _has_type(value, kind, tuple):
        raise ConfigError(
            name, f"config {name}={value!r} has the wrong type: expected {_expected(kind)}"
        )
    if kind is float and not math.isfinite(value):
        raise ConfigError(
            name, f"config {name}={value!r} is out of range: expected a finite number"
        )


def table_value(key: str, value: Any, default: Any) -> Any:
    """A TOML value of the flag whose default is ``default``, as the config takes it (an int
    for a float made a float, a list of ints for a tuple made a tuple); a FlagError otherwise."""
    kind = type(default)
    if not _has_type(value, kind, list) or (kind is float and not math.isfinite(value)):
        raise FlagError(key, f"expected {_expected(kind, 'a finite number')}, not {value!r}")
    if kind is float:
        return float(value)
    return tuple(value) if kind is tuple else value


def _has_type(value: Any, kind: type, sequence: type[list[Any]] | type[tuple[Any, ...]]) -> bool:
    """Whether ``value`` is of a field whose default is a ``kind`` (a tuple field's value: a
    ``sequence`` of ints); a bool is no number."""
    if kind is bool:
        return isinstance(value, bool)
    if kind is int:
        return _is_int(value)
    if kind is float:
        return _is_int(value) or isinstance(value, float)
    if kind is tuple:
        return isinstance(value, sequence) and all(_is_int(v) for v in value)
    return isinstance(value, kind)


def _expected(kind: type, number: str = "a number") -> str:
    if kind is tuple:
        return "a list of integers"
    return {bool: "true or false", int: "an integer", float: number}.get(kind, f"a {kind.__name__}")


def _is_int(value: Any) -> bool:
    return isinstance(value, int) and not isinstance(value, bool)


def check_seeds(flag: str, first: int, count: int = 1) -> None:
    """Refuse, naming ``flag``, seeds ``first`` to ``first + count - 1`` (the reset seeds a
    command uses) that leave [0, SEED_LIMIT)."""
    last = first + count - 1
    if first >= 0 and last < SEED_LIMIT:
        return
    more = f": the last of its {count:,} seeds would be {last}" if 0 <= first < SEED_LIMIT else ""
    raise ValueError(
        f"{flag} {first} is out of range{more}; seeds are integers in [0, {SEED_LIMIT - 1:,}]"
    )


def sb3_settings(text: str) -> dict[str, Any]:
    """The ``sb3`` setting's ``KEY=VALUE,...`` pairs, each value a Python literal (a number,
    a string, True, None, a list) or a bare word (a string: an activation's name); a
    ConfigError names the pair at fault, or the key given twice (which SB3 would take only
    once). Torch-free: whether SB3's class takes each key and value is
    ``hdreprel.agents.sb3.sb3_keywords``'s to check."""
    settings: dict[str, Any] = {}
    for pair in filter(None, (p.strip() for p in _split_pairs(text))):
        key, sep, value = (part.strip() for part in pair.partition("="))
        if not sep or not key.isidentifier():
            raise ConfigError("sb3", f"config sb3: {pair!r} is not KEY=VALUE")
        if key in settings:
            raise ConfigError(
                "sb3", f"config sb3: {key} is given twice ({key}={settings[key]!r}, then {pair})"
            )
        try:
            settings[key] = ast.literal_eval(value)
        except (ValueError, SyntaxError):
            settings[key] = value  # a bare word: a string (e.g. an activation)
    return settings


def _split_pairs(text: str) -> list[str]:
    """``text`` cut at the commas outside brackets (a list value keeps its commas)."""
    pairs, depth, current = [], 0, ""
    for char in text:
        depth += char in "([{"
        depth -= char in ")]}"
        if char == "," and depth == 0:
            pairs.append(current)
            current = ""
        else:
            current += char
    return [*pairs, current]
