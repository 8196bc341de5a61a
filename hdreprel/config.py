"""The training configuration: one frozen dataclass, validated, saved with every run.

Every field has a one-line help text (its ``metadata["help"]``) that becomes ``--help`` of
``hdreprel train``; defaults are the paper's where the paper gives a value (Table I) and our
documented choices where it does not.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

from hdreprel.domains import (
    DeclarationError,
    bundled_domains,
    domain_key,
    is_domain_path,
    load_declaration,
)
from hdreprel.dtypes import UPDATE_DTYPES, native_bfloat16

EVAL_SEED_BASE = 1_000_000
"""Evaluation episodes use seeds EVAL_SEED_BASE + i, never seen in training."""
AGENTS = ("hdreprel", "dqn")
LEGACY_DEFAULTS = {
    "ground_latents": False,
    "hindsight": 0,
    "mask_noops": False,
    "argument_marks": False,
    "update_dtype": "float32",
}
"""What a saved config that lacks a field was trained with (the field came later)."""
NOT_PRESETS = ("domain", "task", "agent", "seed")
"""Config fields that say which run it is: no domain declaration may preset them."""


def _f(default: Any, help: str) -> Any:
    return field(default=default, metadata={"help": help})


@dataclass(frozen=True)
class TrainConfig:
    """Hyperparameters and settings of one training run."""

    domain: str = _f(
        "taxi",
        "domain: a bundled one (a file of domains/: taxi, craftworld, ...) or the path of a "
        "domain file, its environment declared beside it (NAME.toml)",
    )
    task: str = _f(
        "1",
        "task preset: taxi 1, 2, 3 (passengers); craftworld make_bread, build_house, break_rock",
    )
    agent: str = _f(
        "hdreprel",
        "agent: hdreprel (planner + one DQN per lifted option) or dqn (one end-to-end double DQN)",
    )
    steps: int = _f(100_000, "environment steps to train for")
    seed: int = _f(0, "seed of python, numpy, torch and the environment")
    # --- learning (paper Table I where it speaks) ---
    lr: float = _f(
        1e-3, "Adam learning rate (the paper's 0.003 learns taxi slower here; see docs/design.md)"
    )
    gamma: float = _f(
        0.99, "discount factor (the paper's; Craftworld's preset differs: see docs/history.md)"
    )
    batch_size: int = _f(128, "minibatch size of an update")
    buffer_size: int = _f(100_000, "replay capacity, per option agent")
    hidden: tuple[int, ...] = _f((256, 256), "hidden layer sizes of the Q-network MLP")
    channels: tuple[int, ...] = _f(
        (16, 32), "output channels of the two CNN layers (kernel 4, stride 1)"
    )
    huber_delta: float = _f(
        10.0,
        "Huber loss threshold: errors beyond it get linear, bounded "
        "gradients (1 starves the rare +40 subgoal rewards)",
    )
    target_tau: float = _f(0.01, "Polyak rate of the target network after each update")
    grad_clip: float = _f(10.0, "gradient norm clip")
    subgoal_reward: float = _f(30.0, "t_R, the intrinsic reward on reaching an option's subgoal")
    n_step: int = _f(
        3,
        "steps of the multi-step return each transition learns from (1: plain one-step double DQN)",
    )
    bound_targets: bool = _f(
        False,
        "clip the TD targets at the largest terminal reward stored while no non-terminal one "
        "exceeds 0 (no return can be larger then; see docs/design.md)",
    )
    update_dtype: str = _f(
        "auto",
        "dtype of the updates' matrix products: float32, bfloat16 (the Q-value head, the loss "
        "and Adam stay float32), or auto: bfloat16 where the CPU has AMX units, else float32; "
        "config.json records which (see docs/benchmarks.md)",
    )
    # --- batch-mode cadence and exploration (the paper gives none) ---
    collect_steps: int = _f(100, "environment steps collected between two training phases")
    updates_per_step: float = _f(
        1.0,
        "updates per collected transition in a training phase "
        "(split among option agents by what each collected)",
    )
    learning_starts: int = _f(
        1_000,
        "environment steps before the first training phase; from then on each option agent "
        "trains once its buffer holds a batch (a rare option, Craftworld's pick, would "
        "otherwise wait for its own 1000 transitions)",
    )
    mask_noops: bool = _f(
        True,
        "greedy actions only among those the environment's info['action_mask'] says change "
        "the state (no walking into walls, no pick with nothing to pick; see docs/design.md)",
    )
    epsilon_start: float = _f(1.0, "initial exploration rate")
    epsilon_end: float = _f(
        0.1, "final exploration rate (0.05 left whole depot pairs unlearned; see docs/design.md)"
    )
    epsilon_decay_steps: int = _f(50_000, "environment steps of linear epsilon decay")
    option_step_limit: int = _f(100, "steps an option may run before the executor replans")
    all_groundings: bool = _f(
        True,
        "also learn each lifted option from every step as its other applicable groundings "
        "would have seen it (one-step transitions; see docs/design.md)",
    )
    argument_marks: bool = _f(
        True,
        "end each option's input with a 0/1 per field its argument-free templates select, 1 "
        "where the field is the argument's (Craftworld's go_to reads every holdable type's "
        "cell: which one is X; taxi has none; observation:option_argument_marks/4, see "
        "docs/design.md)",
    )
    hindsight: int = _f(
        4,
        "hindsight subgoals per step of an option whose domain file allows them (Craftworld's "
        "go_to: each cell the agent reached later in the run, as where its target lay; "
        "observation:option_hindsight/6, see docs/design.md); 0: off",
    )
    ground_latents: bool = _f(
        True,
        "train a grounding network on the latent facts of training steps (where the taxi or "
        "the agent is); options with the img: literal, and the baseline, get its reading of "
        "the image as input (see docs/design.md)",
    )
    grounding_every: int = _f(8, "environment steps per update of the grounding network")
    grounding_lr: float = _f(3e-3, "Adam learning rate of the grounding network")
    # --- evaluation and bookkeeping ---
    eval_every: int = _f(5_000, "environment steps between greedy evaluations")
    eval_episodes: int = _f(20, "episodes per evaluation, on fixed evaluation seeds")
    checkpoint_every: int = _f(10_000, "environment steps between checkpoints")
    threads: int = _f(1, "torch CPU threads (one is fastest for networks this small)")

    def __post_init__(self) -> None:
        for f in fields(self):
            _check_type(f.name, getattr(self, f.name), f.default)
        if is_domain_path(self.domain):  # recorded absolute, to be found from anywhere
            object.__setattr__(self, "domain", domain_key(self.domain))
        if self.update_dtype == "auto":  # resolved here, so that config.json says which
            object.__setattr__(self, "update_dtype", "bfloat16" if native_bfloat16() else "float32")
        checks: list[tuple[str, bool, str]] = [
            (
                "domain",
                is_domain_path(self.domain) or self.domain in bundled_domains(),
                f"one of {', '.join(bundled_domains())} or the path of a domain file",
            ),
            ("agent", self.agent in AGENTS, f"one of {', '.join(AGENTS)}"),
            ("steps", self.steps >= 1, "at least 1"),
            ("lr", self.lr > 0, "positive"),
            ("gamma", 0.0 <= self.gamma <= 1.0, "in [0, 1]"),
            ("batch_size", self.batch_size >= 1, "at least 1"),
            ("buffer_size", self.buffer_size >= self.batch_size, "at least batch_size"),
            ("hidden", all(h >= 1 for h in self.hidden), "positive sizes"),
            (
                "channels",
                len(self.channels) == 2 and all(c >= 1 for c in self.channels),
                "two positive widths (the paper's 2 CNN layers)",
            ),
            ("huber_delta", self.huber_delta > 0, "positive"),
            ("target_tau", 0.0 < self.target_tau <= 1.0, "in (0, 1]"),
            ("grad_clip", self.grad_clip > 0, "positive"),
            (
                "update_dtype",
                self.update_dtype in UPDATE_DTYPES,
                f"one of {', '.join(UPDATE_DTYPES)} or auto",
            ),
            ("subgoal_reward", self.subgoal_reward >= 0, "non-negative"),
            ("n_step", self.n_step >= 1, "at least 1"),
            ("collect_steps", self.collect_steps >= 1, "at least 1"),
            ("updates_per_step", self.updates_per_step >= 0, "non-negative"),
            (
                "learning_starts",
                self.batch_size <= self.learning_starts <= self.buffer_size,
                "between batch_size and buffer_size",
            ),
            ("epsilon_start", 0.0 <= self.epsilon_start <= 1.0, "in [0, 1]"),
            ("epsilon_end", 0.0 <= self.epsilon_end <= self.epsilon_start, "in [0, epsilon_start]"),
            ("epsilon_decay_steps", self.epsilon_decay_steps >= 1, "at least 1"),
            ("option_step_limit", self.option_step_limit >= 1, "at least 1"),
            ("hindsight", self.hindsight >= 0, "at least 0"),
            ("grounding_every", self.grounding_every >= 1, "at least 1"),
            ("grounding_lr", self.grounding_lr > 0, "positive"),
            ("eval_every", self.eval_every >= 1, "at least 1"),
            ("eval_episodes", self.eval_episodes >= 1, "at least 1"),
            ("checkpoint_every", self.checkpoint_every >= 1, "at least 1"),
            ("threads", self.threads >= 1, "at least 1"),
        ]
        for name, ok, expected in checks:
            if not ok:
                raise ValueError(
                    f"config {name}={getattr(self, name)!r} is out of range: expected {expected}"
                )

    @classmethod
    def for_domain(cls, domain: str, **changes: Any) -> TrainConfig:
        """A new run's config on ``domain``: the defaults, then the domain's preset (the
        ``[train]`` table of its declaration: :func:`domain_presets`), then ``changes``."""
        return cls(domain=domain, **{**domain_presets(domain), **changes})

    def epsilon(self, step: int) -> float:
        """The exploration rate after ``step`` environment steps (linear decay)."""
        if step >= self.epsilon_decay_steps:
            return self.epsilon_end  # exactly (1 + 1 * (0.1 - 1) is 0.09999999999999998)
        frac = step / self.epsilon_decay_steps
        return self.epsilon_start + frac * (self.epsilon_end - self.epsilon_start)

    def to_json(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    @classmethod
    def from_json(cls, data: dict[str, Any]) -> TrainConfig:
        if not isinstance(data, dict):
            raise ValueError(f"a config is a JSON object of fields, not {type(data).__name__}")
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(data) - known)
        if unknown:
            raise ValueError(f"unknown config fields {unknown}")
        values: dict[str, Any] = {
            k: tuple(v) if isinstance(v, list) else v
            for k, v in {**LEGACY_DEFAULTS, **data}.items()
        }
        return cls(**values)

    def save(self, path: Path) -> None:
        path.write_text(json.dumps(self.to_json(), indent=2) + "\n")

    @classmethod
    def load(cls, path: Path) -> TrainConfig:
        """The config saved at ``path``, checked as a new one is; errors name the file."""
        try:
            data = json.loads(path.read_text())
        except (OSError, json.JSONDecodeError) as e:
            raise ValueError(f"cannot read the run config {path}: {e}") from e
        try:
            return cls.from_json(data)
        except ValueError as e:
            raise ValueError(f"{path}: {e}") from e


def _check_type(name: str, value: Any, default: Any) -> None:
    """A field's value must have its default's type (an int does for a float); floats must
    be finite (``--lr inf`` trained NaN from the first update)."""
    kind = type(default)
    if kind is bool:
        ok = isinstance(value, bool)
    elif kind is int:
        ok = isinstance(value, int) and not isinstance(value, bool)
    elif kind is float:
        ok = isinstance(value, int | float) and not isinstance(value, bool)
        if ok and not math.isfinite(value):
            raise ValueError(f"config {name}={value!r} is out of range: expected a finite number")
    elif kind is tuple:
        ok = isinstance(value, tuple) and all(
            isinstance(v, int) and not isinstance(v, bool) for v in value
        )
    else:
        ok = isinstance(value, kind)
    if not ok:
        expected = {bool: "true or false", int: "an integer", float: "a number"}.get(
            kind, "a list of integers" if kind is tuple else f"a {kind.__name__}"
        )
        raise ValueError(f"config {name}={value!r} has the wrong type: expected {expected}")


class FlagError(ValueError):
    """A key of a table of training flags (a grid file's, a domain declaration's) that is no
    flag, or a value of the wrong type: ``key`` is the key as written."""

    def __init__(self, key: str, message: str) -> None:
        self.key, self.message = key, message
        super().__init__(f"{key}: {message}")


def table_flags(table: Mapping[str, Any]) -> dict[str, Any]:
    """A TOML table of ``hdreprel train`` flags as config changes: each key a field (``-`` for
    ``_`` allowed), each value of the field's type (an int does for a float, a list of ints
    for a tuple); a FlagError names the key at fault. Ranges are TrainConfig's to check."""
    known = {f.name: f for f in fields(TrainConfig)}
    flags: dict[str, Any] = {}
    for key, value in table.items():
        name = key.replace("-", "_")
        if name not in known:
            raise FlagError(key, "unknown train flag (see hdreprel train --help)")
        flags[name] = _table_value(key, value, known[name].default)
    return flags


def _table_value(key: str, value: Any, default: Any) -> Any:
    kind = type(default)
    ok: bool
    if kind is bool:
        ok = isinstance(value, bool)
    elif kind is int:
        ok = isinstance(value, int) and not isinstance(value, bool)
    elif kind is float:
        ok = isinstance(value, int | float) and not isinstance(value, bool) and math.isfinite(value)
        value = float(value) if ok else value
    elif kind is tuple:
        ok = isinstance(value, list) and all(
            isinstance(v, int) and not isinstance(v, bool) for v in value
        )
        value = tuple(value) if ok else value
    else:
        ok = isinstance(value, kind)
    if not ok:
        expected = {bool: "true or false", int: "an integer", float: "a finite number"}.get(
            kind, "a list of integers" if kind is tuple else f"a {kind.__name__}"
        )
        raise FlagError(key, f"expected {expected}, not {value!r}")
    return value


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
        TrainConfig(**{"update_dtype": "float32", **flags})
    except FlagError as e:
        raise DeclarationError(declaration.file, f"train.{e.key}", e.message) from e
    except ValueError as e:  # "config gamma=2 is out of range: ..."
        name = str(e).split()[1].split("=")[0]
        raise DeclarationError(declaration.file, f"train.{name}", str(e)) from e
    return flags


def add_config_arguments(parser: argparse.ArgumentParser) -> None:
    """One ``--flag`` per TrainConfig field, with its help text and default (and the domain
    presets that change it)."""
    presets_of = {name: domain_presets(name) for name in bundled_domains()}
    for f in fields(TrainConfig):
        flag = "--" + f.name.replace("_", "-")
        kind: Any = type(f.default)
        presets = "".join(
            f"; {domain}: {preset[f.name]}"
            for domain, preset in presets_of.items()
            if f.name in preset
        )
        kwargs: dict[str, Any] = {
            "help": f"{f.metadata['help']} (default {f.default}{presets})",
            "default": None,
            "dest": f.name,
        }
        if kind is tuple:
            kwargs.update(type=int, nargs="+")
        elif kind is bool:
            kwargs.update(action=argparse.BooleanOptionalAction)
        else:
            kwargs.update(type=kind)
        parser.add_argument(flag, **kwargs)


def config_from_arguments(args: argparse.Namespace, base: TrainConfig | None = None) -> TrainConfig:
    """The config of ``base`` (or, for a new run, the defaults and the domain's preset) with
    every flag the user gave applied."""
    changes = {
        f.name: getattr(args, f.name)
        for f in fields(TrainConfig)
        if getattr(args, f.name, None) is not None
    }
    changes = {k: tuple(v) if isinstance(v, list) else v for k, v in changes.items()}
    if base is None:
        return TrainConfig.for_domain(changes.pop("domain", TrainConfig.domain), **changes)
    return dataclasses.replace(base, **changes)


def transfer_config(config: TrainConfig, source: TrainConfig, given: Iterable[str]) -> TrainConfig:
    """The config of a run that starts from the networks of a run trained with ``source``
    (+T): its exploration goes on from where the source's ended (ε starts at the source's
    final value), unless ``given``, the fields the user set, names ``epsilon_start``.

    Restarting at ε = 1 on fresh buffers made a transferred taxi agent that succeeds
    zero-shot fall to 0.05 within 5K steps: the curve then measured the restart, not the
    transfer (docs/design.md, Transfer).
    """
    if "epsilon_start" in given:
        return config
    start = source.epsilon(source.steps)
    return dataclasses.replace(
        config, epsilon_start=start, epsilon_end=min(config.epsilon_end, start)
    )


def config_arguments(config: TrainConfig) -> list[str]:
    """The ``hdreprel train`` flags that give ``config`` exactly (every field spelled out)."""
    argv: list[str] = []
    for f in fields(TrainConfig):
        flag, value = "--" + f.name.replace("_", "-"), getattr(config, f.name)
        if isinstance(value, bool):
            argv.append(flag if value else "--no-" + flag[2:])
        elif isinstance(value, tuple):
            argv += [flag, *map(str, value)]
        else:
            argv += [flag, repr(value) if isinstance(value, float) else str(value)]
    return argv
