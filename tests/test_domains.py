"""A domain is data: the declaration beside each domain file, read and checked, and what the
configs, the CLI and the grid take from it."""

from __future__ import annotations

import argparse
import dataclasses
import json
import subprocess
import sys
from pathlib import Path

import gymnasium
import pytest

from hdreprel import declarations
from hdreprel.cli import EXIT_BAD_INPUT, EXIT_DOMAIN, main
from hdreprel.config import LEGACY_DEFAULTS, RECORDING_ONLY, TrainConfig
from hdreprel.declarations import (
    DeclarationError,
    Resize,
    bundled_domains,
    domain_key,
    load_declaration,
)
from hdreprel.grids.grid import load_grid
from hdreprel.paths import domains_dir
from hdreprel.train_flags import add_config_arguments, config_from_arguments

ROOT = Path(__file__).resolve().parents[1]
BEFORE = json.loads(
    (Path(__file__).parent / "data" / "configs_before_declarations.json").read_text()
)
"""Configs that ``hdreprel train`` built before the domains' presets moved into their
declarations (written by the code of commit 6c70963, update dtype given)."""
LATER = {
    "mask_targets": False, "sb3": "", "abstraction": "closure", "plan_choice": "first",
    "watch_dynamics": True,  # a new run watches its dynamics: it learns nothing else for it
}  # fmt: skip
"""Fields that came later, at the values that keep what a run learns as it was."""
SINCE = {
    "taxi": LATER,
    "craftworld": {**LATER, "mask_targets": True, "buffer_size": 400_000, "lr": 3e-4},
}
"""What changed in them since, by domain: the fields that came later, and Craftworld's preset
after make_bread's decline and its learning rate study (docs/notes/)."""


def parsed(*argv: str) -> TrainConfig:
    parser = argparse.ArgumentParser()
    add_config_arguments(parser)
    return config_from_arguments(parser.parse_args(list(argv)))


def copy_domain(name: str, folder: Path, text: str | None = None) -> Path:
    """A copy of a bundled domain's two files in ``folder`` (the declaration's text replaced
    by ``text``); returns the copy's .pl file."""
    folder.mkdir(parents=True, exist_ok=True)
    pl = folder / f"{name}.pl"
    pl.write_text((domains_dir() / f"{name}.pl").read_text())
    toml = (domains_dir() / f"{name}.toml").read_text() if text is None else text
    pl.with_suffix(".toml").write_text(toml)
    return pl


# --- the bundled declarations ------------------------------------------------------------------


def test_the_bundled_domains_are_the_file_pairs_in_domains() -> None:
    names = sorted(p.stem for p in domains_dir().glob("*.pl"))
    assert bundled_domains() == tuple(names) and {"taxi", "craftworld"} <= set(names)
    for name in names:
        declaration = load_declaration(name)
        assert declaration.file == domains_dir() / f"{name}.toml"
        assert declaration.domain == name and declaration.name == name
        assert declaration.tasks, name


def test_the_list_of_domains_follows_the_folder(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    copy_domain("taxi", tmp_path)
    (tmp_path / "craft.pl").write_text((domains_dir() / "craftworld.pl").read_text())
    (tmp_path / "craft.toml").write_text((domains_dir() / "craftworld.toml").read_text())
    monkeypatch.setattr(declarations, "domains_dir", lambda: tmp_path)
    assert bundled_domains() == ("craft", "taxi")
    assert TrainConfig.of(domain="craft").run.domain == "craft"
    with pytest.raises(ValueError, match="config domain='craftworld' is out of range"):
        TrainConfig.of(domain="craftworld")


@pytest.mark.parametrize("argv", list(BEFORE), ids=list(BEFORE))
def test_a_config_built_today_is_the_one_built_before_declarations(argv: str) -> None:
    config = parsed(*argv.split(), "--update-dtype", "float32")
    since = SINCE[config.run.domain]
    assert json.loads(json.dumps(config.to_json())) == {**BEFORE[argv], **since}


def test_the_paper_grid_and_its_finished_runs_are_unchanged() -> None:
    """The grid built from experiments/paper.toml is the one the previous code wrote to
    results/paper/grid.json, and every committed run's config loads and is its grid run's."""
    committed = json.loads((ROOT / "results" / "paper" / "grid.json").read_text())
    grid = load_grid(ROOT / "experiments" / "paper.toml")
    today = json.loads(json.dumps(grid.to_json()))
    for runs in (today["runs"], committed["runs"]):
        for run in runs.values():
            run["config"]["update_dtype"] = "float32"  # "auto" is resolved per machine
            # a field that came later is what the committed run was trained with
            run["config"] = {**LEGACY_DEFAULTS, **run["config"], "update_dtype": "float32"}
            for name in RECORDING_ONLY:  # what a run records, not what it learns
                del run["config"][name]
    assert today["tasks"] == committed["tasks"] and today["runs"] == committed["runs"]
    saved = sorted((ROOT / "results" / "paper").glob("*/*/config.json"))
    assert saved
    for path in saved:
        config = TrainConfig.load(path)
        wanted = grid.run(f"{path.parent.parent.name}/{path.parent.name}").config
        assert not config.differences(wanted.replace(update_dtype=config.learner.update_dtype))


def test_presets_come_from_the_declaration_and_flags_override_them() -> None:
    assert dict(load_declaration("craftworld").train) == {
        "bound_targets": True,
        "gamma": 0.95,
        "buffer_size": 400_000,
        "mask_targets": True,
        "lr": 3e-4,
    }
    assert parsed("--domain", "craftworld").learner.gamma == 0.95
    assert parsed("--domain", "craftworld", "--gamma", "0.9").learner.gamma == 0.9
    assert parsed("--domain", "taxi").learner.gamma == 0.99
    parser = argparse.ArgumentParser()
    add_config_arguments(parser)
    (gamma,) = [a for a in parser._actions if a.dest == "gamma"]
    assert gamma.help is not None and "(default 0.99; craftworld: 0.95" in gamma.help


def test_resizing_goes_through_the_declared_size_parameter() -> None:
    taxi = load_declaration("taxi")
    assert taxi.size == "passengers"
    assert taxi.resized(Resize(1)) == {"passengers": 1, "max_episode_steps": 500}
    assert taxi.resized(Resize(2, "passengers")) == {"passengers": 2, "max_episode_steps": 1000}
    assert taxi.resized(Resize(5)) == {"passengers": 5, "max_episode_steps": 1000}
    with pytest.raises(ValueError, match="--passengers must be at least 1, not 0"):
        taxi.resized(Resize(0, "passengers"))
    with pytest.raises(ValueError, match="has no objects to change: its size parameter is"):
        taxi.resized(Resize(3, "objects"))
    craftworld = load_declaration("craftworld")
    with pytest.raises(ValueError) as caught:
        craftworld.resized(Resize(2, "passengers"))
    assert str(caught.value) == (
        "--passengers: the craftworld environment has no passengers to change: it declares no "
        f"size parameter ([env] size) in {craftworld.file}"
    )
    with pytest.raises(ValueError, match=r"^--size: the craftworld environment has no objects"):
        craftworld.resized(Resize(2))


@pytest.mark.parametrize(
    ("argv", "says"),
    [
        (("plan", "craftworld", "--passengers", "2"), "--passengers: the craftworld environment"),
        (("plan", "taxi", "--size", "2", "--passengers", "2"), "give one"),
        (("plan", "craftworld", "--size", "2"), "--size: the craftworld environment has no"),
    ],
)
def test_a_size_flag_the_domain_has_no_parameter_for_is_refused(
    argv: tuple[str, ...], says: str, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(list(argv)) == EXIT_BAD_INPUT
    assert says in capsys.readouterr().err


def test_size_and_passengers_plan_the_same_taxi(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["plan", "taxi", "--passengers", "3", "--json"]) == 0
    by_passengers = json.loads(capsys.readouterr().out)
    assert main(["plan", "taxi", "--size", "3", "--json"]) == 0
    by_size = json.loads(capsys.readouterr().out)
    assert {**by_size, "seconds": 0} == {**by_passengers, "seconds": 0}
    assert len(by_passengers["plan"]) == 6


def test_reading_declarations_imports_no_torch_and_starts_no_prolog() -> None:
    code = (
        "import sys\n"
        "from hdreprel.declarations import bundled_domains, load_declaration\n"
        "from hdreprel.config import TrainConfig\n"
        "for name in bundled_domains():\n"
        "    load_declaration(name)\n"
        "    TrainConfig.for_domain(name, update_dtype='float32')\n"
        "loaded = [m for m in ('torch', 'pyswip') if m in sys.modules]\n"
        "assert not loaded, loaded\n"
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert done.returncode == 0, done.stderr


# --- domains outside the package ---------------------------------------------------------------


def test_a_domain_path_is_recorded_absolute(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    pl = copy_domain("taxi", tmp_path / "mine")
    monkeypatch.chdir(tmp_path)
    assert domain_key("mine/taxi.pl") == str(pl)
    config = parsed("--domain", "mine/taxi.pl", "--task", "2", "--update-dtype", "float32")
    assert config.run.domain == str(pl)
    assert TrainConfig.from_json(config.to_json()) == config
    assert load_declaration("mine/taxi.pl").task("2").domain == str(pl)
    assert domain_key("taxi") == "taxi"


def test_a_domain_file_without_a_declaration_says_where_it_looked(tmp_path: Path) -> None:
    pl = tmp_path / "lonely.pl"
    pl.write_text((domains_dir() / "taxi.pl").read_text())
    with pytest.raises(DeclarationError) as caught:
        load_declaration(pl)
    assert str(caught.value).startswith(f"{tmp_path / 'lonely.toml'}: no environment declaration")
    with pytest.raises(DeclarationError, match=r"lonely\.toml: no environment declaration"):
        TrainConfig.for_domain(str(pl))


def test_a_grid_finds_a_domain_file_beside_it(tmp_path: Path) -> None:
    pl = copy_domain("craftworld", tmp_path / "mine")
    grid_file = tmp_path / "grid.toml"
    grid_file.write_text(
        '[grid]\nagents = ["hdreprel"]\n\n[tasks.bread]\ndomain = "mine/craftworld.pl"\n'
        'task = "make_bread"\nsteps = 1000\n'
    )
    (run,) = load_grid(grid_file).runs
    assert run.config.run.domain == str(pl) and run.config.learner.gamma == 0.95
    assert run.task.figure == "craftworld"


TAXI = (domains_dir() / "taxi.toml").read_text()
ACTIONS = 'actions = ["up", "down", "left", "right", "pick", "drop"]'
"""taxi.toml's action names."""


@pytest.mark.parametrize(
    ("change", "key", "says"),
    [
        (("[env]", "[envs]"), "envs", "unknown key; expected one of env, tasks, train"),
        (('size = "passengers"', 'size = "passengers"\nseed = 3'), "env.seed", "unknown key"),
        (('entry_point = "hdreprel.envs.taxi:HybridTaxiEnv"', ""), "env.entry_point", "missing"),
        (
            ('"hdreprel.envs.taxi:HybridTaxiEnv"', '"hdreprel.envs.taxi.HybridTaxiEnv"'),
            "env.entry_point",
            "expected module:callable",
        ),
        (("max_episode_steps = 1000", 'max_episode_steps = "long"'), "env.max_episode_steps",
         "expected a step count >= 1, not 'long'"),
        (('size = "passengers"', "size = 3"), "env.size", "expected a constructor argument's"),
        (('goal = "deliver_all"\nmax_episode_steps = 500', "max_episode_steps = 500"),
         "tasks.1.goal", "missing"),
        (('goal = "deliver_all"\nmax_episode_steps = 500', "goal = 1"), "tasks.1.goal",
         "expected a task's name, not 1"),
        (("kwargs = { passengers = 1 }", "kwargs = 1"), "tasks.1.kwargs", "expected a table"),
        (("kwargs = { passengers = 1 }", "kwarg = 1"), "tasks.1.kwarg", "unknown key"),
        (("max_episode_steps = 1000\n", ""), "tasks.2.max_episode_steps",
         "missing, and env.max_episode_steps gives none"),
        (("[tasks.1]", "[tasks.1"), "", "not valid TOML"),
        (("[tasks.3]", "[train]\nlr = 'fast'\n\n[tasks.3]"), "train.lr",
         "expected a finite number, not 'fast'"),
        (("[tasks.3]", "[train]\nlearning_rate = 1\n\n[tasks.3]"), "train.learning_rate",
         "unknown train flag"),
        (("[tasks.3]", "[train]\ngamma = 2\n\n[tasks.3]"), "train.gamma", "out of range"),
        (("[tasks.3]", "[train]\nseed = 2\n\n[tasks.3]"), "train.seed", "says which run it is"),
        ((ACTIONS, 'actions = "up"'), "env.actions",
         "expected a list of action names, one per action, not 'up'"),
        ((ACTIONS, "actions = []"), "env.actions", "expected a list of action names"),
        ((ACTIONS, 'actions = ["up", 2]'), "env.actions", "expected a list of action names"),
        ((ACTIONS, 'actions = ["up", "down", " ", "right", "pick", "drop"]'), "env.actions",
         "action 2 has an empty name (' ')"),
        ((ACTIONS, 'actions = ["up", "up", "left", "left", "pick", "drop"]'), "env.actions",
         "names 'left', 'up' more than once: each action needs a name of its own"),
    ],
)  # fmt: skip
def test_every_mistake_in_a_declaration_names_the_file_and_the_key(
    tmp_path: Path, change: tuple[str, str], key: str, says: str
) -> None:
    assert change[0] in TAXI
    pl = copy_domain("taxi", tmp_path, TAXI.replace(change[0], change[1], 1))
    with pytest.raises(DeclarationError) as caught:
        TrainConfig.for_domain(str(pl))  # reads the declaration and checks its presets
    assert caught.value.key == key and caught.value.file == pl.with_suffix(".toml")
    prefix = f"{pl.with_suffix('.toml')}: {key}: " if key else f"{pl.with_suffix('.toml')}: "
    assert str(caught.value).startswith(prefix) and says in str(caught.value)


def test_a_broken_declaration_is_a_domain_error_at_the_command_line(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    pl = copy_domain("taxi", tmp_path, TAXI.replace("goal = ", "gaol = ", 1))
    status = main(["train", "--domain", str(pl), "--out", str(tmp_path / "run"), "--quiet"])
    err = capsys.readouterr().err
    assert status == EXIT_DOMAIN and "taxi.toml: tasks.1.gaol: unknown key" in err
    assert not (tmp_path / "run").exists()


def test_an_entry_point_that_does_not_import_is_named(tmp_path: Path) -> None:
    from hdreprel.envs import make_task

    text = TAXI.replace("hdreprel.envs.taxi:HybridTaxiEnv", "hdreprel.envs.taxy:HybridTaxiEnv")
    pl = copy_domain("taxi", tmp_path, text)
    with pytest.raises(DeclarationError, match=r"env\.entry_point: cannot import hdreprel\.envs"):
        make_task(str(pl), "1")
    text = TAXI.replace("hdreprel.envs.taxi:HybridTaxiEnv", "hdreprel.envs.taxi:TaxiEnv")
    pl = copy_domain("taxi", tmp_path / "other", text)
    with pytest.raises(DeclarationError, match=r"env\.entry_point: hdreprel\.envs\.taxi has no"):
        make_task(str(pl), "1")


def test_an_id_taken_by_another_environment_is_refused(tmp_path: Path) -> None:
    from hdreprel.envs import make_task

    text = (
        '[env]\nentry_point = "hdreprel.envs.craftworld:CraftworldEnv"\n'
        'id = "hdreprel/HybridTaxi-v0"\nmax_episode_steps = 100\n\n'
        '[tasks.1]\ngoal = "deliver_all"\n'
    )
    pl = copy_domain("taxi", tmp_path, text)
    with pytest.raises(DeclarationError, match=r"env\.id: hdreprel/HybridTaxi-v0 is registered"):
        make_task(str(pl), "1")


def test_the_id_is_derived_from_the_entry_point_unless_declared(tmp_path: Path) -> None:
    assert load_declaration("taxi").env_id == "hdreprel/HybridTaxi-v0"
    assert load_declaration("craftworld").env_id == "hdreprel/Craftworld-v0"
    text = TAXI.replace('size = "passengers"', 'size = "passengers"\nid = "mine/Taxi-v3"')
    assert load_declaration(copy_domain("taxi", tmp_path, text)).env_id == "mine/Taxi-v3"


def test_a_goal_the_domain_file_lacks_is_named_where_it_is_declared(tmp_path: Path) -> None:
    from hdreprel.runs.build import build_agent, make_env

    pl = copy_domain("taxi", tmp_path, TAXI.replace('goal = "deliver_all"', 'goal = "fly"', 1))
    config = TrainConfig.for_domain(str(pl), steps=10, update_dtype="float32")
    with pytest.raises(DeclarationError) as caught:
        build_agent(config, make_env(config))
    assert caught.value.key == "tasks.1.goal"
    assert f"'fly' is not a task of {pl} (its tasks: deliver_all)" in str(caught.value)


# --- the actions' names -------------------------------------------------------------------------


def test_declared_action_names_must_be_as_many_as_the_actions(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from hdreprel.envs import make_task

    five = 'actions = ["north", "south", "west", "east", "board"]'
    pl = copy_domain("taxi", tmp_path, TAXI.replace(ACTIONS, five))
    with pytest.raises(DeclarationError) as caught:
        make_task(str(pl), "1")
    assert caught.value.file == pl.with_suffix(".toml") and caught.value.key == "env.actions"
    assert str(caught.value) == (
        f"{pl.with_suffix('.toml')}: env.actions: names 5 actions (north, south, west, east, "
        "board), but the environment's action space is Discrete(6)"
    )
    assert main(["check", str(pl), "--steps", "1"]) == EXIT_DOMAIN
    assert "env.actions: names 5 actions" in capsys.readouterr().err


def test_action_names_are_declared_or_the_grid_worlds(tmp_path: Path) -> None:
    from hdreprel.envs import action_names, make_task

    names = '["north", "south", "west", "east", "board", "alight"]'
    pl = copy_domain("taxi", tmp_path, TAXI.replace(ACTIONS, f"actions = {names}"))
    env = make_task(str(pl), "1")
    assert action_names(load_declaration(pl), env) == (
        "north", "south", "west", "east", "board", "alight",
    )  # fmt: skip
    undeclared = dataclasses.replace(load_declaration(pl), actions=None)
    assert action_names(undeclared, env) == ("up", "down", "left", "right", "pick", "drop")
    env.close()
    wider = gymnasium.Wrapper(make_task("taxi", "1"))
    wider.action_space = gymnasium.spaces.Discrete(8)  # past the six: the action's number
    assert action_names(undeclared, wider)[5:] == ("drop", "6", "7")
    wider.close()


# --- a new run's task -----------------------------------------------------------------------------


def test_a_new_run_takes_the_domains_first_declared_task() -> None:
    assert TrainConfig.for_domain("taxi", update_dtype="float32").run.task == "1"
    assert TrainConfig.for_domain("craftworld", update_dtype="float32").run.task == "make_bread"
    assert TrainConfig.for_domain("office", update_dtype="float32").run.task == "deliver_coffee"
    given = TrainConfig.for_domain("office", task="deliver_mail", update_dtype="float32")
    assert given.run.task == "deliver_mail"
    assert parsed("--domain", "craftworld", "--update-dtype", "float32").run.task == "make_bread"
    parser = argparse.ArgumentParser()
    add_config_arguments(parser)
    text = " ".join(parser.format_help().split())
    assert (
        "(default the first task the domain's .toml declares: taxi 1, craftworld make_bread)"
        in text
    )
