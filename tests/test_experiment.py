"""Experiment grids: every bad grid file, and the smoke grid through a real local Ray cluster,
killed, interrupted and resumed."""

from __future__ import annotations

import csv
import json
import os
import signal
import subprocess
import sys
import time
from collections.abc import Callable, Collection
from pathlib import Path
from typing import TypeVar

import pytest

from hdreprel.cli import EXIT_BAD_INPUT, main
from hdreprel.config import TrainConfig
from hdreprel.grids.experiment import check_address, copy_results
from hdreprel.grids.grid import GridError, load_grid

T = TypeVar("T")

ROOT = Path(__file__).resolve().parents[1]

GOOD = """
[grid]
agents = ["hdreprel", "dqn"]
seeds = [0, 1]

[train]
eval_every = 500

[tasks.t1]
domain = "taxi"
task = "1"
steps = 2000
zero_shot = { passengers = [2, 3], episodes = 5 }

[tasks.t2]
from = "t1"
domain = "taxi"
task = "2"
steps = 1000
[tasks.t2.train]
lr = 0.0005
"""


def write(tmp_path: Path, text: str) -> Path:
    path = tmp_path / "grid.toml"
    path.write_text(text)
    return path


def test_a_grid_file_gives_one_run_per_task_agent_and_seed(tmp_path: Path) -> None:
    grid = load_grid(write(tmp_path, GOOD))
    assert [r.name for r in grid.runs] == [
        "t1/hdreprel-s0", "t1/hdreprel-s1", "t1/dqn-s0", "t1/dqn-s1",
        "t2/hdreprel-s0", "t2/hdreprel-s1", "t2/dqn-s0", "t2/dqn-s1",
    ]  # fmt: skip
    first, transfer = grid.run("t1/dqn-s1"), grid.run("t2/dqn-s1")
    assert first.config == TrainConfig.of(
        domain="taxi", task="1", agent="dqn", seed=1, steps=2000, eval_every=500
    )
    assert transfer.source == "t1/dqn-s1"
    # the task's own flags on top of the grid's, and exploration goes on from the source's end
    assert transfer.config.learner.lr == 0.0005 and transfer.config.run.eval_every == 500
    assert transfer.config.agent.epsilon_start == pytest.approx(first.config.agent.epsilon(2000))
    assert grid.tasks[0].zero_shot is not None and grid.tasks[0].zero_shot.sizes == (2, 3)


def test_a_task_subset_brings_its_sources_and_an_unknown_name_is_refused(tmp_path: Path) -> None:
    grid = load_grid(write(tmp_path, GOOD))
    assert [r.name for r in grid.select(["t2"])] == [r.name for r in grid.runs]
    assert {r.task.name for r in grid.select(["t1"])} == {"t1"}
    with pytest.raises(GridError, match=r"grid.toml: --tasks: no task 't3' \(the tasks: t1, t2\)"):
        grid.select(["t3"])


def test_ready_transfer_runs_go_first_then_the_others_seed_by_seed(tmp_path: Path) -> None:
    from hdreprel.grids.experiment import GridResult, _runs_to_do

    grid = load_grid(write(tmp_path, GOOD))
    results = tmp_path / "results"
    source = grid.run("t1/dqn-s0")
    folder = results / source.name
    folder.mkdir(parents=True)
    (folder / "config.json").write_text(json.dumps(source.config.to_json()))
    (folder / "summary.json").write_text(json.dumps({"step": 2000, "status": "finished"}))
    (folder / "zero_shot.json").write_text("{}")
    out = tmp_path / "runs"
    (out / source.name / "checkpoints").mkdir(parents=True)
    (out / source.name / "checkpoints" / "latest.pt").write_bytes(b"")
    todo = [r.name for r in _runs_to_do(grid.runs, out, results, GridResult())]
    assert todo[0] == "t2/dqn-s0" and "t1/dqn-s0" not in todo
    # then seed by seed, a +T run after the source it waits on
    assert todo[1:] == [
        "t1/hdreprel-s0", "t2/hdreprel-s0",
        "t1/hdreprel-s1", "t1/dqn-s1", "t2/hdreprel-s1", "t2/dqn-s1",
    ]  # fmt: skip


def test_the_progress_bar_counts_a_run_finished_earlier_once(tmp_path: Path) -> None:
    from hdreprel.grids.experiment import GridResult, Outcome, _Bar

    grid = load_grid(write(tmp_path, GOOD))
    earlier, todo = grid.runs[0], list(grid.runs[1:3])
    result = GridResult()
    result.outcomes[earlier.name] = Outcome(earlier.name, "finished", "finished earlier")
    result.outcomes[todo[0].name] = Outcome(todo[0].name, "finished", "done")
    bar = _Bar(3, todo, tmp_path, enabled=False)
    bar.refresh(result, {todo[1].name})
    assert "runs done 2/3" in bar.bar.postfix


def test_a_task_named_before_its_source_runs_after_it(tmp_path: Path) -> None:
    text = GOOD.replace(
        "[tasks.t1]",
        "[tasks.t0]\nfrom = 't1'\ndomain = 'taxi'\ntask = '3'\nsteps = 5\n\n[tasks.t1]",
    )
    assert [t.name for t in load_grid(write(tmp_path, text)).tasks] == ["t1", "t0", "t2"]


@pytest.mark.parametrize(
    ("change", "key", "says"),
    [
        (('task = "1"', 'task = "9"'), "tasks.t1.task", "unknown taxi task '9'"),
        (
            ('domain = "taxi"\ntask = "1"', 'domain = "tax"\ntask = "1"'),
            "tasks.t1.domain",
            "unknown domain",
        ),
        (('"hdreprel", "dqn"', '"hdreprel", "ppo"'), "grid.agents[1]", "unknown agent 'ppo'"),
        (("eval_every = 500", "eval_evry = 500"), "train.eval_evry", "unknown train flag"),
        (("lr = 0.0005", 'batch_size = "x"'), "tasks.t2.train.batch_size", "expected an integer"),
        (("lr = 0.0005", "lr = inf"), "tasks.t2.train.lr", "expected a finite number"),
        (("lr = 0.0005", "lr = -1"), "tasks.t2.train.lr", "out of range"),
        (("eval_every = 500", "gamma = 2"), "train.gamma", "out of range"),
        (("eval_every = 500", "seed = 3"), "train.seed", "set by the grid"),
        (('from = "t1"', 'from = "t9"'), "tasks.t2.from", "'t9' is not a task of this grid"),
        (("seeds = [0, 1]", "seeds = [0, 1, 0]"), "grid.seeds", "two runs would share a name"),
        (("steps = 1000", "steps = 0"), "tasks.t2.steps", "expected a step count >= 1"),
        (("steps = 1000", "stepz = 1000"), "tasks.t2.stepz", "unknown key"),
        (
            ("episodes = 5", "episodes = 5, passengerz = 1"),
            "tasks.t1.zero_shot.passengerz",
            "unknown key",
        ),
    ],
)
def test_every_mistake_names_the_file_and_the_key(
    tmp_path: Path, change: tuple[str, str], key: str, says: str
) -> None:
    assert change[0] in GOOD
    path = write(tmp_path, GOOD.replace(change[0], change[1], 1))
    with pytest.raises(GridError) as caught:
        load_grid(path)
    assert caught.value.key == key
    assert str(caught.value).startswith(f"{path}: {key}: ") and says in str(caught.value)


def test_a_duplicate_task_and_broken_toml_name_the_line(tmp_path: Path) -> None:
    path = write(tmp_path, GOOD + "\n[tasks.t1]\ndomain = 'taxi'\n")
    with pytest.raises(GridError, match=r"grid.toml: not valid TOML: .*line 2[0-9]"):
        load_grid(path)


def test_zero_shot_needs_an_environment_with_passengers(tmp_path: Path) -> None:
    text = GOOD.replace('domain = "taxi"\ntask = "1"', 'domain = "craftworld"\ntask = "make_bread"')
    text = text.replace('from = "t1"\n', "")
    with pytest.raises(GridError, match=r"tasks\.t1\.zero_shot: only tasks whose environment"):
        load_grid(write(tmp_path, text))


def test_the_shipped_grids_are_valid() -> None:
    paper = load_grid(ROOT / "experiments" / "paper.toml")
    assert len(paper.runs) == 80 and {r.seed for r in paper.runs} == {0, 1, 2, 3, 4}
    assert paper.run("taxi-2to3/dqn-s4").source == "taxi-1to2/dqn-s4"
    assert all(t.why for t in paper.tasks)  # every budget says why
    smoke = load_grid(ROOT / "experiments" / "smoke.toml")
    assert {r.task.domain for r in smoke.runs} == {"taxi"} and len(smoke.runs) == 8
    office = load_grid(ROOT / "experiments" / "office.toml")
    assert len(office.runs) == 20 and all(t.why for t in office.tasks)
    slower = load_grid(ROOT / "experiments" / "craftworld-lr.toml")
    assert len(slower.runs) == 15 and {r.config.learner.lr for r in slower.runs} == {0.0003}


def test_an_unreachable_cluster_is_one_clear_error(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    t0 = time.monotonic()
    with pytest.raises(ConnectionError, match=r"cannot reach a Ray cluster at 127\.0\.0\.1:9"):
        check_address("127.0.0.1:9")
    with pytest.raises(ConnectionError, match="not host:port"):
        check_address("nowhere")
    status = main(["experiment", str(write(tmp_path, GOOD)), "--out", str(tmp_path / "runs"),
                   "--address", "ray://127.0.0.1:9", "--quiet"])  # fmt: skip
    assert status == EXIT_BAD_INPUT and "cannot reach a Ray cluster" in capsys.readouterr().err
    assert time.monotonic() - t0 < 20 and not (tmp_path / "runs").exists()


@pytest.mark.parametrize(
    "name", ["../../../escaped-task", "taxi-1/hdreprel-s0", "..", ".", "-x", "a b", ""]
)
def test_a_task_name_must_be_one_plain_folder_name(tmp_path: Path, name: str) -> None:
    path = write(
        tmp_path, GOOD.replace("[tasks.t1]", f'[tasks."{name}"]').replace('"t1"', f'"{name}"')
    )
    with pytest.raises(GridError) as caught:
        load_grid(path)
    assert caught.value.key == f"tasks.{name}" and "cannot name a task" in str(caught.value)


def test_a_grid_name_must_be_one_plain_folder_name(tmp_path: Path) -> None:
    path = write(tmp_path, GOOD.replace("seeds = [0, 1]", 'seeds = [0, 1]\nname = "../up"'))
    with pytest.raises(GridError, match=r"grid\.name: '\.\./up' cannot name the grid"):
        load_grid(path)


@pytest.mark.parametrize("results", ["runs", "runs/results", "."])
def test_out_and_results_may_not_be_one_folder_or_nested(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], results: str
) -> None:
    status = main(["experiment", str(write(tmp_path, GOOD)), "--out", str(tmp_path / "runs"),
                   "--results", str(tmp_path / results), "--check"])  # fmt: skip
    assert status == EXIT_BAD_INPUT
    assert "must be two separate folders, neither inside the other" in capsys.readouterr().err
    assert not (tmp_path / "runs").exists()


@pytest.mark.parametrize(
    ("change", "says"),
    [
        (("seeds = [0, 1]", "seeds = [0, 1099511627776]"), "seed=1099511627776 is out of range"),
        (("lr = 0.0005", "hidden = [4611686018427387904]"), "at most 16 layers of 1 to 65,536"),
        (("passengers = [2, 3]", "passengers = [2, 100000000]"), "at most 10,000 objects"),
        (("eval_every = 500", "eval_every = 500\nbuffer_size = 1000000000000"), "PiB of memory"),
    ],
)
def test_check_refuses_what_training_would_fail_on(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], change: tuple[str, str], says: str
) -> None:
    assert change[0] in GOOD
    grid = write(tmp_path, GOOD.replace(*change, 1))
    status = main(["experiment", str(grid), "--out", str(tmp_path / "runs"), "--check"])
    err = capsys.readouterr().err
    assert status == EXIT_BAD_INPUT and says in err and "Traceback" not in err
    assert len([ln for ln in err.splitlines() if ln.startswith("hdreprel: ")]) == 1
    assert not (tmp_path / "runs").exists()


def test_the_results_copy_deletes_nothing_but_stale_result_files(tmp_path: Path) -> None:
    folder = tmp_path / "results" / "t1" / "hdreprel-s0"
    (folder / "checkpoints").mkdir(parents=True)
    (folder / "checkpoints" / "latest.pt").write_bytes(b"weights")
    (folder / "episode.gif").write_bytes(b"an older copy's episode")
    (folder / "notes.txt").write_text("mine")
    copy_results({"config.json": b"{}", "metrics.csv": b"step\n0\n"}, folder)
    assert sorted(p.name for p in folder.iterdir()) == [
        "checkpoints", "config.json", "metrics.csv", "notes.txt",
    ]  # fmt: skip
    assert (folder / "checkpoints" / "latest.pt").read_bytes() == b"weights"


# --- the smoke grid on a real local Ray cluster ---------------------------------------------


def _children(folder: Path) -> list[int]:
    """The pids of `hdreprel train` processes training into ``folder``."""
    pids = []
    for proc in Path("/proc").iterdir():
        try:
            argv = (proc / "cmdline").read_bytes().split(b"\0")
        except OSError:
            continue
        if b"train" in argv and str(folder).encode() in argv:
            pids.append(int(proc.name))
    return pids


def _wait_for(condition: Callable[[], T | None], timeout: float, what: str) -> T:
    """What ``condition`` gives once it gives something true, polled until ``timeout``."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        found = condition()
        if found:
            return found
        time.sleep(0.2)
    raise AssertionError(f"timed out waiting for {what}")


def _training(out: Path, written: str, other_than: Collection[Path] = ()) -> Path | None:
    """A run folder under ``out`` (not one of ``other_than``) whose trainer is running and
    has written ``written`` (Ray starts the grid's ready runs in an order of its own)."""
    for folder in sorted(out.glob("*/*")):
        alive = folder.is_dir() and not (folder / "summary.json").exists() and _children(folder)
        if alive and folder not in other_than and (folder / written).exists():
            return folder
    return None


def _steps(folder: Path) -> list[int]:
    with open(folder / "metrics.csv", newline="") as f:
        return [int(r["step"]) for r in csv.DictReader(f)]


def test_the_smoke_grid_runs_on_ray_and_resumes_after_a_kill_and_ctrl_c(tmp_path: Path) -> None:
    out, results = tmp_path / "runs", tmp_path / "results"
    command = [sys.executable, "-m", "hdreprel.cli", "experiment",
               str(ROOT / "experiments" / "smoke.toml"), "--out", str(out),
               "--results", str(results), "--quiet"]  # fmt: skip
    env = {**os.environ, "RAY_ADDRESS": ""}
    # started as nohup or a CI runner may start it, with SIGINT ignored: Ctrl-C must still stop it
    ignored = lambda: signal.signal(signal.SIGINT, signal.SIG_IGN)  # noqa: E731
    grid = subprocess.Popen(command, stderr=subprocess.PIPE, text=True, env=env, preexec_fn=ignored)
    try:
        # one run is killed outright once it has a checkpoint (whichever Ray runs first) ...
        killed = _wait_for(lambda: _training(out, "checkpoints/latest.pt"), 240, "a checkpoint")
        started = set(out.glob("*/*"))
        for pid in _children(killed):
            os.kill(pid, signal.SIGKILL)
        # ... and once a run started since is in its training loop (its task came after the
        # killed one's, whose failure the grid has seen by then), the grid gets Ctrl-C
        interrupted = _wait_for(lambda: _training(out, "metrics.csv", started), 240, "a run")
        grid.send_signal(signal.SIGINT)
        _, err = grid.communicate(timeout=240)
    finally:
        grid.kill()
    assert grid.returncode == 130, err
    name = f"{killed.parent.name}/{killed.name}"
    assert f"failed {name}: train exited with status -9" in err
    assert f"log: {out}/{name}.log" in err
    assert "run the same command again to resume" in err
    assert (interrupted / "checkpoints" / "latest.pt").exists()
    assert not (interrupted / "summary.json").exists()
    assert not _children(out)  # nothing left running

    again = subprocess.run(command, stderr=subprocess.PIPE, text=True, env=env, timeout=600)
    assert again.returncode == 0, again.stderr
    grid_file = load_grid(ROOT / "experiments" / "smoke.toml")
    for run in grid_file.runs:
        folder = out / run.name
        assert json.loads((folder / "summary.json").read_text())["step"] == run.config.run.steps
        assert _steps(folder) == list(range(0, run.config.run.steps + 1, 1000))  # none twice
        assert TrainConfig.load(folder / "config.json") == run.config
        kept = sorted(p.name for p in (results / run.name).iterdir())
        expected = ["config.json", "metrics.csv", "summary.json", "dynamics.json"]
        expected += ["zero_shot.json"] if run.task.zero_shot else []
        expected += ["episode.gif", "episode.txt"] if run.seed == 0 else []
        assert kept == sorted(expected)
        assert run.episode == (run.seed == 0)
    assert "--resume" in (out / f"{name}.log").read_text()
    trace = (results / "taxi-1" / "hdreprel-s0" / "episode.txt").read_text()
    assert (
        "plan: " in trace
        and (results / "taxi-1" / "hdreprel-s0" / "episode.gif").read_bytes()[:6] == b"GIF89a"
    )
    zero_shot = json.loads((results / "taxi-1" / "sb3-dqn-s1" / "zero_shot.json").read_text())
    assert [r["passengers"] for r in zero_shot["results"]] == [2, 3]
    assert all(r["episodes"] == 2 for r in zero_shot["results"])

    # a third time, everything is finished: nothing runs
    third = subprocess.run(command, stderr=subprocess.PIPE, text=True, env=env, timeout=120)
    assert third.returncode == 0 and "8 finished of 8 runs" in third.stderr
