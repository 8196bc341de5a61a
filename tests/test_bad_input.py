"""Hostile input (issue 27) is one line on stderr that names the flag, the file or the value,
with the exit status the README gives (2 bad input, 3 a domain file or declaration with
problems, 4 an unusable run folder), never a traceback, and never before a run folder or a
buffer of an impossible size is made."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest
from test_report import write_grid
from test_run_folder import TINY, one_line

from hdreprel.cli import EXIT_BAD_INPUT, EXIT_DOMAIN, EXIT_RUN, LINE_LIMIT, main
from hdreprel.config import MAX_WIDTH, TrainConfig
from hdreprel.config_checks import SEED_LIMIT
from hdreprel.declarations import MAX_OBJECTS
from hdreprel.paths import domains_dir
from hdreprel.runs import memory as memory_module
from hdreprel.runs.memory import format_bytes, machine_memory, memory_estimate

GiB = 2**30
BEYOND = str(2**40)


@pytest.fixture(scope="module")
def run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("runs") / "tiny"
    assert main(["train", "--out", str(out), *TINY]) == 0
    return out


def refused(capsys: pytest.CaptureFixture[str], argv: list[str], status: int) -> str:
    """Run ``argv``; it must exit with ``status`` and one line on stderr, which is returned."""
    capsys.readouterr()
    assert main(argv) == status
    return one_line(capsys.readouterr().err)


# --- seeds -------------------------------------------------------------------------------------


@pytest.mark.parametrize("seed", ["-1", BEYOND])
@pytest.mark.parametrize("command", ["eval", "explain", "explain --probe", "plan", "train"])
def test_a_seed_out_of_range_is_refused(
    run: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str], command: str, seed: str
) -> None:
    argv = {
        "eval": ["eval", str(run), "--episodes", "1"],
        "explain": ["explain", str(run), "--steps", "1"],
        "explain --probe": ["explain", str(run), "--probe", "--maps", "1"],
        "plan": ["plan", "taxi"],
        "train": ["train", "--out", str(tmp_path / "x"), *TINY],
    }[command]
    line = refused(capsys, [*argv, "--seed", seed], EXIT_BAD_INPUT)
    assert seed in line and f"{SEED_LIMIT - 1:,}" in line
    assert ("config seed=" if command == "train" else "--seed") in line
    assert not (tmp_path / "x").exists()


@pytest.mark.parametrize(
    "argv",
    [
        ["eval", "RUN", "--episodes", "2"],
        ["explain", "RUN", "--probe", "--maps", "2"],
    ],
)
def test_the_last_seed_of_many_must_be_in_range_too(
    run: Path, capsys: pytest.CaptureFixture[str], argv: list[str]
) -> None:
    argv = [str(run) if a == "RUN" else a for a in argv]
    line = refused(capsys, [*argv, "--seed", str(SEED_LIMIT - 1)], EXIT_BAD_INPUT)
    assert f"the last of its 2 seeds would be {SEED_LIMIT}" in line


def test_the_check_command_refuses_a_negative_seed(capsys: pytest.CaptureFixture[str]) -> None:
    assert "--seed -1 is out of range" in refused(
        capsys, ["check", "taxi", "--seed", "-1", "--steps", "10"], EXIT_BAD_INPUT
    )


# --- network sizes and memory ------------------------------------------------------------------


@pytest.mark.parametrize(
    ("flags", "says"),
    [
        (["--hidden", "4611686018427387904"], "hidden=(4611686018427387904,)"),
        (["--hidden", "0"], "hidden=(0,)"),
        (["--hidden", *["8"] * 17], "at most 16 layers"),
        (["--channels", "4", str(MAX_WIDTH + 1)], f"channels=(4, {MAX_WIDTH + 1})"),
    ],
)
def test_networks_that_cannot_be_built_are_refused(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], flags: list[str], says: str
) -> None:
    line = refused(capsys, ["train", "--out", str(tmp_path / "x"), *TINY, *flags], 2)
    assert says in line and f"{MAX_WIDTH:,}" in line
    assert not (tmp_path / "x").exists()


@pytest.mark.parametrize("size", ["1000000000000000", "1e15"])
def test_replay_buffers_beyond_the_machine_are_refused_before_any_folder(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], size: str
) -> None:
    out = tmp_path / "x"
    line = refused(capsys, ["train", "--out", str(out), *TINY, "--buffer-size", size], 2)
    assert "replay buffers" in line and "buffer_size=1000000000000000" in line
    assert "PiB" in line and f"this machine's {format_bytes(machine_memory())}" in line
    assert not out.exists()


def test_networks_beyond_the_machine_are_refused(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setattr(memory_module, "machine_memory", lambda: 8 * GiB)  # whatever it has
    flags = ["--hidden", "65536", "65536"]
    line = refused(capsys, ["train", "--out", str(tmp_path / "x"), *TINY, *flags], 2)
    assert "networks" in line and "hidden=(65536, 65536)" in line and "8.0 GiB" in line
    assert not (tmp_path / "x").exists()


def test_the_estimate_counts_what_a_config_makes_without_making_it() -> None:
    small = TrainConfig.for_domain("taxi", update_dtype="float32")
    assert 50 * 2**20 < memory_estimate(small) < GiB  # two options' buffers of 100K
    double = small.replace(buffer_size=200_000, learning_starts=1_000)
    assert memory_estimate(double) > 1.8 * memory_estimate(small)
    # per-option buffers: Craftworld's three options at its preset's 4e5 transitions
    craft = TrainConfig.for_domain("craftworld", task="make_bread", update_dtype="float32")
    assert GiB / 2 < memory_estimate(craft) < 4 * GiB
    assert memory_estimate(small.replace(buffer_size=10**15)) > 2**60  # and returns at once


# --- plan --------------------------------------------------------------------------------------


@pytest.mark.parametrize("limit", ["inf", "nan", "0", "-1"])
def test_the_plan_time_limit_is_finite_positive_seconds(
    capsys: pytest.CaptureFixture[str], limit: str
) -> None:
    line = refused(capsys, ["plan", "taxi", "--time-limit", limit], EXIT_BAD_INPUT)
    assert "--time-limit must be a finite number of seconds above 0" in line and limit in line


@pytest.mark.parametrize("flag", ["--passengers", "--size"])
@pytest.mark.parametrize("command", ["plan taxi", "eval RUN"])
def test_too_many_objects_are_refused(
    run: Path, capsys: pytest.CaptureFixture[str], command: str, flag: str
) -> None:
    argv = [str(run) if a == "RUN" else a for a in command.split()]
    line = refused(capsys, [*argv, flag, "1000000"], EXIT_BAD_INPUT)
    assert f"{flag} must be at most {MAX_OBJECTS:,} objects, not 1000000" in line


def test_an_error_echoing_megabytes_is_cut_to_a_line(
    capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    from hdreprel.knowledge import Domain, PrologError

    message = "request is not JSON: " + "at(p1,y), " * 4_000_000  # 40 MB of facts

    def echoing(*args: object, **kwargs: object) -> None:
        raise PrologError(message)

    monkeypatch.setattr(Domain, "solve", echoing)
    line = refused(capsys, ["plan", "taxi"], EXIT_DOMAIN)
    assert line.startswith("hdreprel: request is not JSON: at(p1,y)")
    assert len(line) < LINE_LIMIT + 100
    assert line.endswith(f"... ({len(message) - LINE_LIMIT:,} more characters)")


# --- domain declarations -----------------------------------------------------------------------


@pytest.fixture
def taxi_copy(tmp_path: Path) -> Path:
    """An editable copy of the taxi domain: its knowledge file and its declaration."""
    for name in ("taxi.pl", "taxi.toml"):
        shutil.copy(domains_dir() / name, tmp_path / name)
    return tmp_path / "taxi.pl"


@pytest.mark.parametrize("command", ["plan", "train", "check"])
def test_a_declaration_that_is_not_utf8(
    taxi_copy: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str], command: str
) -> None:
    toml = taxi_copy.with_suffix(".toml")
    toml.write_bytes(toml.read_bytes() + b"# caf\xe9\n")
    argv = {
        "plan": ["plan", str(taxi_copy)],
        "train": ["train", "--domain", str(taxi_copy), "--out", str(tmp_path / "x"), *TINY],
        "check": ["check", str(taxi_copy), "--steps", "10"],
    }[command]
    line = refused(capsys, argv, EXIT_DOMAIN)
    assert f"{toml}: not UTF-8 text (byte 0xe9 at offset" in line
    assert not (tmp_path / "x").exists()


def test_a_task_of_a_million_passengers_is_refused(
    taxi_copy: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    toml = taxi_copy.with_suffix(".toml")
    text = toml.read_text()
    assert "kwargs = { passengers = 1 }" in text
    toml.write_text(
        text.replace("kwargs = { passengers = 1 }", "kwargs = { passengers = 1000000 }")
    )
    line = refused(capsys, ["plan", str(taxi_copy)], EXIT_DOMAIN)
    assert f"{toml}: tasks.1.kwargs.passengers: expected 1 to {MAX_OBJECTS:,} objects" in line


# --- report ------------------------------------------------------------------------------------

GRID = """
[grid]
agents = ["hdreprel"]
seeds = [0]

[train]
eval_every = 500

[tasks.t1]
domain = "taxi"
task = "1"
steps = 2000
figure = "taxi"
panel = "task 1"
"""


@pytest.fixture
def grid(tmp_path: Path) -> Path:
    return write_grid(tmp_path, GRID, {"t1/hdreprel-s0": [0.0, 0.5, 1.0, 1.0, 1.0]})


def test_report_out_that_is_a_file(
    grid: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "docs"
    out.write_text("mine\n")
    line = refused(capsys, ["report", str(grid), "--out", str(out)], EXIT_BAD_INPUT)
    assert f"--out {out} is a file, not a folder" in line
    assert out.read_text() == "mine\n"


def test_report_readme_that_is_a_folder(
    grid: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    readme, out = tmp_path / "README", tmp_path / "docs"
    readme.mkdir()
    argv = ["report", str(grid), "--out", str(out), "--readme", str(readme)]
    assert f"--readme {readme} is a folder, not a file" in refused(capsys, argv, 2)
    assert not out.exists()  # refused before anything was written


def test_report_readme_that_is_not_utf8(
    grid: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    readme, out = tmp_path / "README.md", tmp_path / "docs"
    readme.write_bytes(b"# caf\xe9\n")
    argv = ["report", str(grid), "--out", str(out), "--readme", str(readme)]
    line = refused(capsys, argv, EXIT_BAD_INPUT)
    assert f"--readme {readme} is not UTF-8 text (byte 0xe9 at offset 5)" in line
    assert readme.read_bytes() == b"# caf\xe9\n" and not out.exists()


def test_a_grid_json_that_is_a_folder(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    (tmp_path / "grid.json").mkdir()
    line = refused(capsys, ["report", str(tmp_path), "--out", str(tmp_path / "d")], 2)
    assert f"{tmp_path / 'grid.json'} is unreadable: Is a directory" in line


# --- a metrics.csv that is a folder ------------------------------------------------------------


@pytest.fixture
def folder_metrics(run: Path, tmp_path: Path) -> Path:
    damaged = tmp_path / "damaged"
    shutil.copytree(run, damaged)
    (damaged / "metrics.csv").unlink()
    (damaged / "metrics.csv").mkdir()
    return damaged


@pytest.mark.parametrize("steps", [[], ["--steps", "900"]])
def test_resume_of_a_run_whose_metrics_is_a_folder(
    folder_metrics: Path, capsys: pytest.CaptureFixture[str], steps: list[str]
) -> None:
    (folder_metrics / "summary.json").unlink(missing_ok=not steps)
    argv = ["train", "--out", str(folder_metrics), "--resume", "--quiet", *steps]
    line = refused(capsys, argv, EXIT_RUN)
    assert f"{folder_metrics / 'metrics.csv'} is unreadable: Is a directory" in line
    assert "--restart" in line


def test_eval_and_explain_need_no_metrics(
    folder_metrics: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """They read the config and a checkpoint only: the networks are as good as ever."""
    for argv in (["eval", "--episodes", "1"], ["explain", "--steps", "1"]):
        assert main([argv[0], str(folder_metrics), *argv[1:]]) == 0
        assert "Traceback" not in capsys.readouterr().err


def test_report_of_a_run_whose_metrics_is_a_folder(
    grid: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    metrics = grid / "t1" / "hdreprel-s0" / "metrics.csv"
    metrics.unlink()
    metrics.mkdir()
    capsys.readouterr()
    assert main(["report", str(grid), "--out", str(tmp_path / "docs")]) == 0
    line = one_line(capsys.readouterr().err)
    assert f"{grid / 't1' / 'hdreprel-s0'}: not counted: metrics.csv is unreadable" in line
    text = (tmp_path / "docs" / "results.md").read_text()
    assert "0 of 1 runs are finished and counted" in text
    assert "- `t1/hdreprel-s0`: metrics.csv is unreadable: Is a directory" in text
    assert json.loads((grid / "grid.json").read_text())["name"]  # the grid itself untouched


# --- Ctrl-C ------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("argv", "says"),
    [
        (["plan", "taxi"], "hdreprel: plan interrupted"),
        (["abstraction", "taxi", "drop(p1)"], "hdreprel: abstraction interrupted"),
        (["train", "--out", "nowhere"], "hdreprel: interrupted before training started"),
    ],
)
def test_ctrl_c_says_which_command_it_stopped(
    argv: list[str], says: str, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    from hdreprel import cli

    def pressed(args: object) -> int:
        raise KeyboardInterrupt

    monkeypatch.setitem(cli.COMMANDS, argv[0], (cli.COMMANDS[argv[0]][0], pressed))
    assert refused(capsys, argv, 130) == says


def test_an_allocation_that_fails_without_words_still_says_so(
    capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    """numpy and torch raise a bare MemoryError at times: the line must not end at the colon."""
    from hdreprel import cli

    def allocating(args: object) -> int:
        raise MemoryError

    monkeypatch.setitem(cli.COMMANDS, "plan", (cli.COMMANDS["plan"][0], allocating))
    line = refused(capsys, ["plan", "taxi"], EXIT_BAD_INPUT)
    assert line == "hdreprel: out of memory: an allocation failed"
