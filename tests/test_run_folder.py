"""A run folder is never overwritten, never left at a dead end, and never reports a broken run
as a result: one test per way it used to go wrong, each checking the exit status, the one-line
message, and that no file outside the run's own was touched."""

from __future__ import annotations

import json
import math
import os
import shutil
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
import torch

from hdreprel.agents import HDRePReLAgent
from hdreprel.cli import EXIT_BAD_INPUT, EXIT_FAILED, EXIT_RUN, main
from hdreprel.config import TrainConfig
from hdreprel.runs import session as session_module
from hdreprel.runs.folder import PROGRESS_FILE, RunFolder
from hdreprel.runs.log import last_progress

TINY = [
    "--steps", "600", "--collect-steps", "100", "--learning-starts", "128",
    "--batch-size", "32", "--buffer-size", "2000", "--eval-every", "300",
    "--eval-episodes", "2", "--checkpoint-every", "300", "--epsilon-decay-steps", "600",
    "--hidden", "32", "32", "--channels", "4", "8", "--quiet",
]  # fmt: skip


def train_cli(capsys: pytest.CaptureFixture[str], out: Path, *extra: str) -> tuple[int, str]:
    status = main(["train", "--out", str(out), *TINY, *extra])
    err = capsys.readouterr().err
    return status, err


def snapshot(folder: Path) -> dict[str, bytes]:
    return {
        str(p.relative_to(folder)): p.read_bytes()
        for p in sorted(folder.rglob("*"))
        if p.is_file() and p.name != ".lock"
    }


def one_line(err: str) -> str:
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1 and "Traceback" not in err, err
    return lines[0]


@pytest.fixture(scope="module")
def finished(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("runs") / "finished"
    assert main(["train", "--out", str(out), *TINY]) == 0
    return out


# 1. results are never overwritten


def test_a_folder_with_files_no_run_wrote_is_refused(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "mine"
    (out / "checkpoints").mkdir(parents=True)
    (out / "metrics.csv").write_text("my own numbers\n")
    (out / "checkpoints" / "latest.pt").write_bytes(b"mine")
    before = snapshot(out)
    status, err = train_cli(capsys, out)
    assert status == EXIT_RUN
    assert "holds files that are not a run (checkpoints, metrics.csv)" in one_line(err)
    assert snapshot(out) == before and not (out / ".lock").exists()


def test_a_progress_file_is_no_foreign_file(
    finished: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """progress.jsonl, which a run appends to as it trains (--quiet or not), counts as no
    result: a folder holding only a stale one is new, and a new run there starts afresh."""
    record = last_progress(finished / PROGRESS_FILE)
    assert record is not None and (record.step, record.total) == (600, 600)
    out = tmp_path / "stale"
    out.mkdir()
    (out / PROGRESS_FILE).write_text('{"step": 5, "total": 9, "steps_per_second": 1.0')
    assert RunFolder(out).state() == ("new", "")
    RunFolder(out).create(TrainConfig.load(finished / "config.json"))
    assert not (out / PROGRESS_FILE).exists() and RunFolder(out).state() == ("interrupted", "")


def test_a_finished_run_is_not_trained_over(
    finished: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    before = snapshot(finished)
    status, err = train_cli(capsys, finished)
    assert status == EXIT_RUN and "holds a finished run (at step 600)" in one_line(err)
    assert snapshot(finished) == before


def test_an_empty_out_is_refused(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as caught:
        main(["train", "--out", "", *TINY])
    assert caught.value.code == 2
    assert "a run folder must be named" in capsys.readouterr().err


# 2. --resume of a finished run changes nothing


def test_resume_of_a_finished_run_changes_nothing(
    finished: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    before = snapshot(finished)
    assert main(["train", "--out", str(finished), "--resume"]) == 0
    assert "is finished (at step 600); nothing changed" in one_line(capsys.readouterr().err)
    assert main(["train", "--out", str(finished), "--resume", "--steps", "300"]) == EXIT_RUN
    assert "has trained 600 steps; --steps 300 would be fewer" in one_line(capsys.readouterr().err)
    assert snapshot(finished) == before


def test_resume_with_more_steps_extends_a_finished_run(
    finished: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "extended"
    shutil.copytree(finished, out)
    assert main(["train", "--out", str(out), "--resume", "--steps", "900", "--quiet"]) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["status"] == "finished" and summary["step"] == 900
    assert json.loads((out / "config.json").read_text())["steps"] == 900


# 3. no dead ends


def test_a_run_that_died_before_its_first_checkpoint_resumes_from_step_0(
    finished: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "died"
    out.mkdir()
    shutil.copy(finished / "config.json", out / "config.json")  # what a SIGKILL left
    (out / "metrics.csv").write_text("step\n0\n")
    assert main(["train", "--out", str(out), "--resume", "--quiet"]) == 0
    assert "stopped before its first checkpoint: starting it again from step 0" in (
        capsys.readouterr().err
    )
    # the same config and seed: the same run as one never interrupted
    assert (out / "metrics.csv").read_text() == (finished / "metrics.csv").read_text()


def test_the_first_checkpoint_comes_early(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "early"
    status, _ = train_cli(capsys, out, "--steps", "1100", "--checkpoint-every", "5000")
    assert status == 0
    assert RunFolder(out).checkpoint_names() == ["latest", "best", "step_1000", "step_1100"]


def test_restart_moves_the_old_run_aside(
    finished: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "again"
    shutil.copytree(finished, out)
    before = snapshot(out)
    status, err = train_cli(capsys, out, "--restart", "--seed", "1")
    assert status == 0 and "moved the old" in err
    (aside,) = tmp_path.glob("again.old-*")
    assert snapshot(aside) == before
    assert json.loads((out / "config.json").read_text())["seed"] == 1


def test_from_a_run_of_other_shapes_is_refused_before_any_folder(
    finished: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "plus_t"
    status, err = train_cli(capsys, out, "--from", str(finished), "--hidden", "16", "16")
    assert status == EXIT_RUN
    assert "its networks were trained with hidden=(32, 32)" in one_line(err)
    assert not out.exists()


# 4. broken runs are not reported as results


@pytest.mark.parametrize("flag", ["--lr", "--huber-delta", "--grad-clip", "--subgoal-reward"])
def test_infinite_floats_are_refused(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], flag: str
) -> None:
    status, err = train_cli(capsys, tmp_path / "x", flag, "inf")
    assert status == EXIT_BAD_INPUT and "expected a finite number" in one_line(err)
    assert not (tmp_path / "x").exists()


def test_a_non_finite_loss_stops_the_run_and_records_the_failure(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    real = HDRePReLAgent.train
    calls = []

    def diverging(self: HDRePReLAgent, rng: Any) -> dict[str, list[float]]:
        losses = real(self, rng)
        calls.append(1)
        if len(calls) == 3:  # the third training phase, at step 400
            losses = {name: [*values[:-1], math.nan] for name, values in losses.items()}
        return losses

    monkeypatch.setattr(HDRePReLAgent, "train", diverging)
    out = tmp_path / "nan"
    status, err = train_cli(capsys, out)
    assert status == EXIT_FAILED
    assert "training diverged: the loss of" in one_line(err) and "at step 400" in err
    summary = json.loads((out / "summary.json").read_text())
    assert summary["status"] == "failed" and summary["step"] == 400
    assert RunFolder(out).load_checkpoint()["step"] == 300  # the last good one is kept
    monkeypatch.setattr(HDRePReLAgent, "train", real)
    assert main(["train", "--out", str(out), "--resume"]) == EXIT_RUN
    line = one_line(capsys.readouterr().err)
    assert "holds a failed run (training diverged" in line and "--restart" in line


def test_evaluation_counts_the_episodes_without_a_plan(
    finished: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    from hdreprel.agents.executor import OptionExecutor

    real = OptionExecutor.reset

    def no_plan(self: OptionExecutor, *args: Any, **kwargs: Any) -> Any:
        real(self, *args, **kwargs)
        self.plan, self.index = [], 0  # as when the planner times out at reset
        return None

    monkeypatch.setattr(OptionExecutor, "reset", no_plan)
    assert main(["eval", str(finished), "--episodes", "2"]) == 0
    out = capsys.readouterr().out
    assert "success 0.000" in out and "in 2 of them the planner found no plan" in out


def test_a_checkpoint_missing_a_network_is_an_error(
    finished: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    run = tmp_path / "damaged"
    shutil.copytree(finished, run)
    latest = run / "checkpoints" / "latest.pt"
    state = torch.load(latest, weights_only=False)
    del state["networks"]["pick/1"]
    torch.save(state, latest)
    assert main(["eval", str(run), "--episodes", "1"]) == EXIT_RUN
    assert "lacks the networks of pick/1" in one_line(capsys.readouterr().err)


# 5. one line, not a traceback


@pytest.mark.parametrize(
    ("key", "value", "says"),
    [
        ("batch_size", "x", "batch_size='x' has the wrong type: expected an integer"),
        ("batch_size", None, "batch_size=None has the wrong type"),
        ("steps", "6000", "steps='6000' has the wrong type"),
        ("seed", 1.5, "seed=1.5 has the wrong type: expected an integer"),
    ],
)
def test_a_config_json_of_wrong_types_names_the_file_and_key(
    finished: Path,
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
    key: str,
    value: Any,
    says: str,
) -> None:
    run = tmp_path / "typo"
    shutil.copytree(finished, run)
    config = json.loads((run / "config.json").read_text())
    (run / "config.json").write_text(json.dumps({**config, key: value}))
    for argv in (["train", "--out", str(run), "--resume"], ["eval", str(run), "--episodes", "1"]):
        assert main(argv) == EXIT_BAD_INPUT
        line = one_line(capsys.readouterr().err)
        assert f"{run / 'config.json'}: config {says}" in line


def test_range_errors_in_config_json_name_the_file(
    finished: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    run = tmp_path / "range"
    shutil.copytree(finished, run)
    config = json.loads((run / "config.json").read_text())
    (run / "config.json").write_text(json.dumps({**config, "gamma": 3}))
    assert main(["eval", str(run), "--episodes", "1"]) == EXIT_BAD_INPUT
    assert f"{run / 'config.json'}: config gamma=3 is out of range" in capsys.readouterr().err


@pytest.mark.parametrize("where", ["through a file", "/sys"])
def test_an_out_that_cannot_be_written(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], where: str
) -> None:
    if where == "/sys":
        out = Path("/sys/hdreprel-run")
    else:
        (tmp_path / "file").write_text("x")
        out = tmp_path / "file" / "run"
    status, err = train_cli(capsys, out)
    assert status == EXIT_RUN and "cannot make the run folder" in one_line(err)


def test_updates_per_step_inf(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    status, err = train_cli(capsys, tmp_path / "x", "--updates-per-step", "inf")
    assert status == EXIT_BAD_INPUT and "updates_per_step=inf" in one_line(err)


def test_a_checkpoint_missing_keys(
    finished: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    run = tmp_path / "keys"
    shutil.copytree(finished, run)
    (run / "summary.json").unlink()  # an interrupted run ...
    latest = run / "checkpoints" / "latest.pt"
    state = torch.load(latest, weights_only=False)
    del state["rng"]  # ... whose checkpoint lost a part
    torch.save(state, latest)
    assert main(["train", "--out", str(run), "--resume"]) == EXIT_RUN
    assert "is not a whole checkpoint: it lacks ['rng']" in one_line(capsys.readouterr().err)


def test_ctrl_c_during_start_up(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    def interrupted(*args: Any, **kwargs: Any) -> Any:
        raise KeyboardInterrupt

    monkeypatch.setattr(session_module, "build_agent", interrupted)
    status, err = train_cli(capsys, tmp_path / "x")
    assert status == 130 and "interrupted before training started" in one_line(err)


@pytest.fixture
def small_disk(tmp_path: Path) -> Iterator[Path]:
    disk = tmp_path / "disk"
    disk.mkdir()
    if os.geteuid() != 0:
        pytest.skip("mounting a tmpfs needs root")
    if subprocess.run(["mount", "-t", "tmpfs", "-o", "size=600k", "tmpfs", str(disk)]).returncode:
        pytest.skip("cannot mount a tmpfs here")
    try:
        yield disk
    finally:
        subprocess.run(["umount", "-l", str(disk)], check=False)


def test_a_full_disk_is_one_line_and_resumable_after(
    small_disk: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = small_disk / "run"
    status, err = train_cli(capsys, out)
    line = one_line(err)
    assert status == EXIT_RUN and "No space left on device" in line
    assert line.startswith(f"hdreprel: cannot write {out}/")
    assert not list(out.rglob("*.tmp"))
    subprocess.run(["mount", "-o", "remount,size=64m", str(small_disk)], check=True)
    assert main(["train", "--out", str(out), "--resume", "--quiet"]) == 0
    assert json.loads((out / "summary.json").read_text())["status"] == "finished"


# 6. one process per run folder


def test_a_second_process_on_a_running_folder_is_refused(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "busy"
    argv = [sys.executable, "-m", "hdreprel.cli", "train", "--out", str(out), *TINY]
    argv[argv.index("600")] = "100000"  # long enough to be caught running
    live = subprocess.Popen(argv, stderr=subprocess.PIPE)
    try:
        deadline = time.monotonic() + 120
        while not (out / "metrics.csv").exists() and time.monotonic() < deadline:
            time.sleep(0.1)
        before = (out / "config.json").read_bytes()
        assert main(["train", "--out", str(out), "--resume"]) == EXIT_RUN
        line = one_line(capsys.readouterr().err)
        assert f"is in use: another hdreprel process (pid {live.pid})" in line
        assert (out / "config.json").read_bytes() == before
    finally:
        live.send_signal(signal.SIGTERM)
        live.wait(timeout=120)
    # the lock went with the process: the run resumes
    more = str(RunFolder(out).load_checkpoint()["step"] + 100)
    assert main(["train", "--out", str(out), "--resume", "--steps", more, "--quiet"]) == 0
