"""The config's layout: each field has one owner (the run, the agent or the learner), the
composition stays flat to the outside (flags, config.json), and reading it loads no torch."""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
from dataclasses import fields
from pathlib import Path

import pytest

from hdreprel.config import (
    LEGACY_DEFAULTS,
    SECTIONS,
    AgentConfig,
    DQNConfig,
    RunConfig,
    TrainConfig,
    flag_names,
)
from hdreprel.train_flags import add_config_arguments

CONFIG_JSON_KEYS = [
    "domain", "task", "agent", "steps", "seed", "lr", "gamma", "batch_size", "buffer_size",
    "hidden", "channels", "huber_delta", "target_tau", "grad_clip", "subgoal_reward", "n_step",
    "bound_targets", "update_dtype", "collect_steps", "updates_per_step", "learning_starts",
    "mask_noops", "mask_targets", "epsilon_start", "epsilon_end", "epsilon_decay_steps",
    "option_step_limit", "all_groundings", "argument_marks", "hindsight", "ground_latents",
    "grounding_every", "grounding_lr", "eval_every", "eval_episodes", "checkpoint_every", "threads",
]  # fmt: skip
"""The keys of config.json (and the flags of hdreprel train) when the config was one flat
dataclass, in its field order: every run folder written before holds these."""
ADDED_KEYS = ["sb3", "abstraction", "watch_dynamics", "plan_choice"]
"""Keys added since (2026-12-24: the SB3 agents' settings, the planner-only ablation;
2026-12-25: the watch on the dynamics, the plan choice): a config.json without them loads
with LEGACY_DEFAULTS' values."""

OWNERS = {
    "run": {
        "domain", "task", "agent", "steps", "seed", "collect_steps", "updates_per_step",
        "learning_starts", "eval_every", "eval_episodes", "checkpoint_every", "threads",
        "watch_dynamics",
    },
    "agent": {
        "subgoal_reward", "sb3", "abstraction", "mask_noops", "mask_targets", "epsilon_start",
        "epsilon_end",
        "epsilon_decay_steps", "option_step_limit", "plan_choice", "all_groundings",
        "argument_marks",
        "hindsight", "ground_latents", "grounding_every", "grounding_lr",
    },
    "learner": {
        "lr", "gamma", "batch_size", "buffer_size", "hidden", "channels", "huber_delta",
        "target_tau", "grad_clip", "n_step", "bound_targets", "update_dtype",
    },
}  # fmt: skip
FIXED = {"target_update_every", "adam_eps", "kernel"}
"""The learner's fields that are no flag and no key of config.json."""


def test_each_flag_has_exactly_one_owner() -> None:
    assert [f.name for f in fields(TrainConfig)] == ["run", "agent", "learner"]
    assert [(name, kind) for name, kind in SECTIONS] == [
        ("run", RunConfig),
        ("agent", AgentConfig),
        ("learner", DQNConfig),
    ]
    for name in CONFIG_JSON_KEYS:
        owners = [section for section, kind in SECTIONS if name in {f.name for f in fields(kind)}]
        assert len(owners) == 1, (name, owners)
    for section, kind in SECTIONS:
        flags = {f.name for f in fields(kind) if f.metadata["flag"]}
        assert flags == OWNERS[section]
        assert all(f.metadata["help"] for f in fields(kind))
    assert {f.name for f in fields(DQNConfig) if not f.metadata["flag"]} == FIXED
    config = TrainConfig()
    assert not any(hasattr(config, name) for name in CONFIG_JSON_KEYS if name != "agent")
    assert isinstance(config.agent, AgentConfig)  # "agent" is a section; the run's is run.agent


def test_the_flat_keys_are_todays() -> None:
    assert sorted(flag_names()) == sorted(CONFIG_JSON_KEYS + ADDED_KEYS)
    assert len(flag_names()) == len(CONFIG_JSON_KEYS + ADDED_KEYS)
    assert sorted(TrainConfig().to_json()) == sorted(CONFIG_JSON_KEYS + ADDED_KEYS)
    assert set(ADDED_KEYS) <= set(LEGACY_DEFAULTS)
    parser = argparse.ArgumentParser()
    add_config_arguments(parser)
    destinations = [a.dest for g in parser._action_groups for a in g._group_actions]
    assert sorted(d for d in destinations if d != "help") == sorted(CONFIG_JSON_KEYS + ADDED_KEYS)
    titles = {g.title for g in parser._action_groups}
    assert {"run settings (RunConfig)", "agent settings (AgentConfig)"} <= titles
    assert "learner settings (DQNConfig)" in titles


def test_a_config_round_trips_through_config_json(tmp_path: Path) -> None:
    config = TrainConfig.of(
        domain="craftworld",
        task="break_rock",
        seed=7,
        eval_every=300,
        hindsight=2,
        epsilon_end=0.05,
        mask_noops=False,
        lr=3e-4,
        hidden=(64, 32),
        grad_clip=5.0,
        update_dtype="float32",
    )
    path = tmp_path / "config.json"
    config.save(path)
    data = json.loads(path.read_text())
    assert sorted(data) == sorted(CONFIG_JSON_KEYS + ADDED_KEYS)
    assert data["hidden"] == [64, 32] and data["hindsight"] == 2 and data["seed"] == 7
    loaded = TrainConfig.load(path)
    assert loaded == config
    assert (loaded.run.seed, loaded.agent.hindsight, loaded.learner.hidden) == (7, 2, (64, 32))
    assert TrainConfig.from_json(config.to_json()) == config


def test_replace_routes_each_name_to_its_owner() -> None:
    base = TrainConfig.of(update_dtype="float32")
    changed = base.replace(steps=300, hindsight=0, lr=0.002)
    assert (changed.run.steps, changed.agent.hindsight, changed.learner.lr) == (300, 0, 0.002)
    assert changed.replace(steps=base.run.steps, hindsight=4, lr=1e-3) == base
    for name in ("kernel", "run", "no_such_flag"):  # fixed fields and sections are no flags
        with pytest.raises(TypeError, match=f"'{name}' is not a field of a run's config"):
            base.replace(**{name: 1})


def test_the_composition_checks_what_spans_two_sections() -> None:
    with pytest.raises(
        ValueError,
        match=r"^config learning_starts=64 is out of range: expected between batch_size and "
        r"buffer_size$",
    ):
        TrainConfig.of(learning_starts=64, update_dtype="float32")
    # a learner may have any number of conv layers and no clipping; a run has neither
    assert DQNConfig(channels=(8,), grad_clip=None).channels == (8,)
    with pytest.raises(
        ValueError,
        match=r"^config channels=\(8,\) is out of range: expected two positive widths",
    ):
        TrainConfig.of(channels=(8,), update_dtype="float32")
    with pytest.raises(ValueError, match=r"^config grad_clip=None has the wrong type"):
        TrainConfig.from_json({**TrainConfig().to_json(), "grad_clip": None})
    with pytest.raises(ValueError, match=r"^config kernel=3 is out of range: expected 4"):
        TrainConfig(learner=DQNConfig(kernel=3))
    # a range within one section is that section's to check, wherever it is built
    with pytest.raises(ValueError, match=r"^config epsilon_end=0.5 is out of range"):
        AgentConfig(epsilon_start=0.2, epsilon_end=0.5)
    with pytest.raises(ValueError, match=r"^config steps=0 is out of range: expected at least 1"):
        RunConfig(steps=0)


def test_reading_a_config_loads_no_torch() -> None:
    code = (
        "import sys, hdreprel.config as c; c.TrainConfig.of(update_dtype='float32'); "
        "assert 'torch' not in sys.modules, 'torch loaded'"
    )
    subprocess.run([sys.executable, "-c", code], check=True)


def test_a_config_error_carries_its_field() -> None:
    from hdreprel.errors import ConfigError

    for changes, field in (({"lr": -1.0}, "lr"), ({"seed": 1.5}, "seed"), ({"gamma": 2}, "gamma")):
        with pytest.raises(ConfigError) as caught:
            TrainConfig.of(**changes)
        assert caught.value.field == field and str(caught.value).startswith(f"config {field}=")


def test_differences_name_each_field_with_both_values() -> None:
    a = TrainConfig.of(update_dtype="float32")
    b = a.replace(lr=3e-4, steps=500)
    assert a.differences(a) == {}
    assert a.differences(b) == {"steps": (100_000, 500), "lr": (1e-3, 3e-4)}
    assert a.differences(b, ignore=("steps",)) == {"lr": (1e-3, 3e-4)}
    assert not a.differences(a.replace(steps=7), ignore=("steps",))
