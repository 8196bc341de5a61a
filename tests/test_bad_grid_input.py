"""Hostile grid and SB3 input (issue 39): ``experiment --check`` refuses every grid that would
fail, and ``train --sb3`` every setting SB3 would refuse mid-run, each with one line that names
the file and the key or value at fault, before any run folder is made."""

from __future__ import annotations

from pathlib import Path

import pytest
from test_run_folder import TINY, one_line

from hdreprel.cli import EXIT_BAD_INPUT, main
from hdreprel.runs import memory as memory_module
from hdreprel.runs.memory import network_size

TASK = '[tasks.t1]\ndomain = "taxi"\ntask = "1"\nsteps = 2000\n'


def refused(capsys: pytest.CaptureFixture[str], argv: list[str]) -> str:
    """Run ``argv``: it must exit with EXIT_BAD_INPUT and one line on stderr, returned."""
    capsys.readouterr()
    assert main(argv) == EXIT_BAD_INPUT
    return one_line(capsys.readouterr().err)


def check_grid(tmp_path: Path, capsys: pytest.CaptureFixture[str], text: str, *more: str) -> str:
    """``experiment GRID --check`` of a grid file of ``text``: its one line, no folder made."""
    grid = tmp_path / "grid.toml"
    grid.write_text(text)
    out, results = tmp_path / "runs", tmp_path / "results"
    argv = ["experiment", str(grid), "--check", "--out", str(out), "--results", str(results)]
    capsys.readouterr()
    assert main([*argv, *more]) == EXIT_BAD_INPUT
    err = capsys.readouterr().err  # after the line that counts the runs, where there are any
    line = one_line("\n".join(x for x in err.splitlines() if "environment steps in all" not in x))
    assert line.startswith(f"hdreprel: {grid}: ")
    assert not out.exists() and not results.exists()
    return line


def test_two_alike_named_domains_from_two_folders_are_refused(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    for folder in ("a", "b"):  # two copies of one scaffold: mine_env beside each
        assert main(["new-domain", "mine", "--dir", str(tmp_path / folder)]) == 0
    tasks = "".join(
        f'[tasks.t{x}]\ndomain = "{x}/mine.pl"\ntask = "fetch_key"\nsteps = 2000\n' for x in "ab"
    )
    line = check_grid(tmp_path, capsys, '[grid]\nagents = ["dqn"]\n' + tasks)
    assert "tasks.tb.domain: " in line and "environment module 'mine_env'" in line
    assert f"({tmp_path / 'b' / 'mine.toml'})" in line and "task ta's, from another folder" in line
    assert "rename one (env.entry_point)" in line


@pytest.mark.parametrize(
    ("table", "says"),
    [
        (
            '[agents.ppo-lots]\nagent = "sb3-ppo"\nsb3 = "ent_coef=lots"\n',
            "agents.ppo-lots.sb3: on task t1: config sb3: ent_coef='lots' is not a value PPO "
            "takes: expected a number",
        ),
        (
            '[agents.ppo-lots]\nagent = "sb3-ppo"\nsb3 = "n_epochs=3,n_epochs=4"\n',
            "agents.ppo-lots.sb3: on task t1: config sb3: n_epochs is given twice (n_epochs=3, "
            "then n_epochs=4)",
        ),
        (
            '[agents.ppo-lots]\nagent = "sb3-ppo"\nsb3 = "no_such=1"\n',
            "agents.ppo-lots.sb3: on task t1: config sb3: 'no_such' is not a setting of PPO",
        ),
        (
            '[agents.ppo-lots]\nagent = "hdreprel"\nsb3 = "n_epochs=3"\n',
            "agents.ppo-lots.sb3: a variant of hdreprel takes no Stable-Baselines3 settings",
        ),
    ],
)
def test_a_variants_sb3_settings_are_checked(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], table: str, says: str
) -> None:
    grid = '[grid]\nagents = ["ppo-lots"]\n' + table + TASK
    assert says in check_grid(tmp_path, capsys, grid)


def test_threads_beyond_any_machine_are_refused(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    grid = '[grid]\nagents = ["dqn"]\n[train]\nthreads = 100000\n' + TASK
    line = check_grid(tmp_path, capsys, grid)
    assert "train.threads: config threads=100000 is out of range: expected in [1, 1,024]" in line


def test_threads_beyond_this_machine_are_refused(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setattr(memory_module, "machine_cpus", lambda: 2)
    grid = '[grid]\nagents = ["dqn"]\n' + TASK + "[tasks.t1.train]\nthreads = 64\n"
    line = check_grid(tmp_path, capsys, grid)
    assert line.endswith("task t1, dqn: config threads=64 is more than this machine's 2 CPUs")


def test_a_grid_of_no_seeds_is_refused(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    line = check_grid(tmp_path, capsys, '[grid]\nagents = ["dqn"]\nseeds = []\n' + TASK)
    assert line.endswith("grid.seeds: expected a non-empty list of seeds >= 0, not []")


def test_a_selection_of_no_tasks_is_refused(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    line = check_grid(tmp_path, capsys, '[grid]\nagents = ["dqn"]\n' + TASK, "--tasks", "")
    assert line.endswith("--tasks names no task, so no run (the tasks: t1)")


@pytest.mark.parametrize(
    ("agent", "setting", "says"),
    [
        ("sb3-dqn", "learning_starts=abc", "learning_starts='abc' is not a value DQN takes: "
         "expected an integer"),
        ("sb3-dqn", "exploration_fraction=True", "exploration_fraction=True is not a value DQN "
         "takes: expected a number"),
        ("sb3-ppo", "ent_coef=lots", "ent_coef='lots' is not a value PPO takes: expected a "
         "number"),
        ("sb3-ppo", "n_steps=64,n_steps=128", "n_steps is given twice (n_steps=64, then "
         "n_steps=128)"),
        ("sb3-dqn", "buffer_size=1e9", "replay buffers "),
    ],
)  # fmt: skip
def test_sb3_settings_are_checked_before_any_folder(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], agent: str, setting: str, says: str
) -> None:
    out = tmp_path / "x"
    argv = ["train", "--out", str(out), *TINY, "--agent", agent, "--sb3", setting]
    line = refused(capsys, argv)
    assert says in line, line
    assert not out.exists()


def test_an_sb3_buffer_beyond_the_machine_names_its_size(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "x"
    argv = ["train", "--out", str(out), *TINY, "--agent", "sb3-dqn", "--sb3", "buffer_size=1e9"]
    line = refused(capsys, argv)
    assert "replay buffers" in line and "buffer_size=1000000000" in line
    assert not out.exists()


def test_the_estimate_counts_a_large_images_cnn_as_nets_builds_it() -> None:
    # a 1000x1000 image: the first linear layer reads 32 x 994 x 994 features
    size = network_size((1, 1000, 1000), 10, 6, (256, 256), (16, 32), 4)
    assert size.features == 32 * 994 * 994 + 10
    assert size.parameters > 256 * 32 * 994 * 994
    assert size.helpers > 994 * 994 * 16 * 8  # the second layer's fold index, int64
    assert size.taped > 994 * 994 * 16 * 16  # the second layer's patch rows of one image
