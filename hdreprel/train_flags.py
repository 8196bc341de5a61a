"""The flags of ``hdreprel train``: a TrainConfig as a command line, and a command line as one;
and the TOML tables of flags (a grid's ``[train]``, a domain declaration's preset).

Each flag field of the config (``hdreprel.config``) is one ``--flag`` with the field's help
text and default; ``config_arguments`` spells a config out as the flags that give it exactly,
which is how a grid starts each run's child (``python -m hdreprel.cli train ...``).
"""

from __future__ import annotations

import argparse
import decimal
from collections.abc import Mapping
from typing import Any

from hdreprel.config import (
    NOT_PRESETS,
    SECTIONS,
    RunConfig,
    TrainConfig,
    flag_fields,
    flag_names,
)
from hdreprel.config_checks import FlagError, table_value
from hdreprel.declarations import DeclarationError, bundled_domains, load_declaration
from hdreprel.errors import ConfigError


def add_config_arguments(parser: argparse.ArgumentParser) -> None:
    """One ``--flag`` per flag field, with its help text and default (and the domain presets
    that change it), in one argument group per section of TrainConfig."""
    presets_of = {name: domain_presets(name) for name in bundled_domains()}
    groups = {
        section: parser.add_argument_group(
            f"{section} settings ({kind.__name__})", (kind.__doc__ or "").split("\n\n")[0]
        )
        for section, kind in SECTIONS
    }
    for section, f in flag_fields():
        flag = "--" + f.name.replace("_", "-")
        kind: Any = type(f.default)
        presets = "".join(
            f"; {domain}: {preset[f.name]}"
            for domain, preset in presets_of.items()
            if f.name in preset
        )
        kwargs: dict[str, Any] = {
            "help": f"{f.metadata['help']} (default {f.metadata['shown'] or f.default}{presets})",
            "default": None,
            "dest": f.name,
        }
        if kind is tuple:
            kwargs.update(type=integer, nargs="+")
        elif kind is bool:
            kwargs.update(action=argparse.BooleanOptionalAction)
        else:
            kwargs.update(type=integer if kind is int else kind)
        groups[section].add_argument(flag, **kwargs)


def integer(text: str) -> int:
    """An integer flag's value, also as the docs write large ones: ``100_000``, ``4e5``; a
    ValueError (argparse: "invalid integer value") for one with a fraction."""
    try:
        return int(text)
    except ValueError:
        try:
            value = decimal.Decimal(text.replace("_", ""))
        except decimal.InvalidOperation:
            raise ValueError(text) from None
        # no more digits than int() takes (sys.get_int_max_str_digits), no fraction
        if not value.is_finite() or value.adjusted() >= 4300 or value != int(value):
            raise ValueError(text) from None
        return int(value)


def config_from_arguments(args: argparse.Namespace, base: TrainConfig | None = None) -> TrainConfig:
    """The config of ``base`` (or, for a new run, the defaults and the domain's preset) with
    every flag the user gave applied."""
    changes = {
        name: getattr(args, name) for name in flag_names() if getattr(args, name, None) is not None
    }
    changes = {k: tuple(v) if isinstance(v, list) else v for k, v in changes.items()}
    if base is None:
        return TrainConfig.for_domain(changes.pop("domain", RunConfig.domain), **changes)
    return base.replace(**changes)


def config_arguments(config: TrainConfig) -> list[str]:
    """The ``hdreprel train`` flags that give ``config`` exactly (every field spelled out)."""
    argv: list[str] = []
    for name, value in config.to_json().items():
        flag = "--" + name.replace("_", "-")
        if isinstance(value, bool):
            argv.append(flag if value else "--no-" + flag[2:])
        elif isinstance(value, tuple):
            argv += [flag, *map(str, value)]
        else:
            argv += [flag, repr(value) if isinstance(value, float) else str(value)]
    return argv


def table_flags(table: Mapping[str, Any]) -> dict[str, Any]:
    """A TOML table of ``hdreprel train`` flags as config changes: each key a field (``-`` for
    ``_`` allowed), each value of the field's type (an int does for a float, a list of ints
    for a tuple); a FlagError names the key at fault. Ranges are TrainConfig's to check."""
    known = {f.name: f for _, f in flag_fields()}
    flags: dict[str, Any] = {}
    for key, value in table.items():
        name = key.replace("-", "_")
        if name not in known:
            raise FlagError(key, "unknown train flag (see hdreprel train --help)")
        flags[name] = table_value(key, value, known[name].default)
    return flags


def domain_presets(domain: str) -> dict[str, Any]:
    """The training flags that the declaration of ``domain`` presets for its new runs (its
    ``[train]`` table), checked: a DeclarationError names the file and the key at fault."""
    declaration = load_declaration(domain)
    for key in declaration.train:
        if key.replace("-", "_") in NOT_PRESETS:
            raise DeclarationError(
                declaration.file, f"train.{key}", "says which run it is, not how it learns"
            )
    try:
        flags = table_flags(declaration.train)
        # ranges, with the defaults around them (a dtype given: "auto" would import torch)
        TrainConfig.of(**{"update_dtype": "float32", **flags})
    except FlagError as e:
        raise DeclarationError(declaration.file, f"train.{e.key}", e.message) from e
    except ConfigError as e:
        raise DeclarationError(declaration.file, f"train.{e.field}", str(e)) from e
    return flags
