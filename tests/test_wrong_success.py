"""Runs that are not whole are never reported as results (issue 27): a report leaves out a run
whose metrics.csv was cut or does not reach the step summary.json gives, saying which run and
why, and ``--resume`` refuses a run whose metrics.csv lost evaluations that latest.pt does not
hold (it holds none), instead of finishing it with a curve that starts at the checkpoint."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest
from test_report import write_grid
from test_run_folder import TINY, one_line, snapshot

from hdreprel.cli import EXIT_RUN, main
from hdreprel.grids.report import read_results, results_markdown
from hdreprel.runs.folder import RunFolder
from hdreprel.runs.resume import CHECKPOINT_KEYS

GRID = """
[grid]
agents = ["hdreprel"]
seeds = [0, 1]

[train]
eval_every = 500

[tasks.t1]
domain = "taxi"
task = "1"
steps = 2000
figure = "taxi"
panel = "task 1"
"""

CURVE = [0.0, 0.5, 1.0, 1.0, 1.0]  # steps 0, 500, ..., 2000


def damage(metrics: Path, how: str) -> str:
    """Damage the metrics.csv ``metrics`` ``how``; what the report must say of it."""
    text = metrics.read_text()
    lines = text.splitlines(keepends=True)
    if how == "cut mid-row":
        metrics.write_text(text[:-4])  # "2000,4,5.0,1.0\n" -> "2000,4,5."
        return "metrics.csv: its last line is cut off (no newline at its end)"
    if how == "last row short":
        metrics.write_text("".join(lines[:-1]) + lines[-1].rsplit(",", 2)[0] + "\n")
        return "metrics.csv: line 6 has 2 fields, the header 4: a row cut short"
    if how == "last rows gone":
        metrics.write_text("".join(lines[:-2]))
        return "metrics.csv lacks 2 of the 5 evaluations up to step 2000, the first at step 1500"
    assert how == "a row gone"
    metrics.write_text("".join(lines[:2] + lines[3:]))
    return "metrics.csv lacks 1 of the 5 evaluations up to step 2000, the first at step 500"


@pytest.mark.parametrize("how", ["cut mid-row", "last row short", "last rows gone", "a row gone"])
def test_a_report_never_counts_a_run_whose_metrics_were_cut(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], how: str
) -> None:
    root = write_grid(tmp_path, GRID, {"t1/hdreprel-s0": CURVE, "t1/hdreprel-s1": CURVE})
    says = damage(root / "t1" / "hdreprel-s1" / "metrics.csv", how)
    results = read_results(root)
    assert [r.name for r in results.of("t1", "hdreprel")] == ["t1/hdreprel-s0"]
    ((name, why),) = results.damaged
    assert name == "t1/hdreprel-s1" and why.startswith(says)
    text = results_markdown(results)
    assert "1 of 2 runs are finished and counted" in text
    assert f"- `t1/hdreprel-s1`: {says}" in text
    # and the command says so on stderr, naming the run's folder
    assert main(["report", str(root), "--out", str(tmp_path / "docs")]) == 0
    line = one_line(capsys.readouterr().err)
    assert f"{root / 't1' / 'hdreprel-s1'}: not counted: {says}" in line


def test_a_report_never_counts_a_failed_run(tmp_path: Path) -> None:
    root = write_grid(tmp_path, GRID, {"t1/hdreprel-s0": CURVE, "t1/hdreprel-s1": CURVE})
    reason = "training diverged: the loss of pick is not finite at step 1500"
    summary = {"status": "failed", "reason": reason, "step": 1500}
    (root / "t1" / "hdreprel-s1" / "summary.json").write_text(json.dumps(summary))
    text = results_markdown(read_results(root))
    assert "1 of 2 runs are finished and counted" in text
    assert f"- `t1/hdreprel-s1`: failed ({reason})" in text


@pytest.fixture(scope="module")
def finished(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("runs") / "finished"
    assert main(["train", "--out", str(out), *TINY]) == 0
    return out


@pytest.mark.parametrize(
    ("interrupted", "steps"), [(True, []), (False, ["--steps", "900"])], ids=["stopped", "extended"]
)
def test_resume_refuses_a_run_whose_metrics_were_deleted(
    finished: Path,
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
    interrupted: bool,
    steps: list[str],
) -> None:
    """It used to finish with the rows after the checkpoint only, summary.json saying
    finished. latest.pt holds no metrics rows (it holds ``CHECKPOINT_KEYS``), so the lost
    ones cannot be written again: the run is refused, and left as it was."""
    run = tmp_path / "run"
    shutil.copytree(finished, run)
    (run / "metrics.csv").unlink()
    if interrupted:
        (run / "summary.json").unlink()
    before = snapshot(run)
    capsys.readouterr()
    assert main(["train", "--out", str(run), "--resume", "--quiet", *steps]) == EXIT_RUN
    line = one_line(capsys.readouterr().err)
    assert f"--resume: {run / 'metrics.csv'} is missing" in line
    assert "its checkpoint at step 600" in line and "--restart" in line
    assert snapshot(run) == before
    assert not any("metric" in key or "row" in key for key in CHECKPOINT_KEYS)


def test_resume_refuses_a_run_that_lost_an_evaluation(
    finished: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    run = tmp_path / "run"
    shutil.copytree(finished, run)
    (run / "summary.json").unlink()
    lines = (run / "metrics.csv").read_text().splitlines(keepends=True)
    assert [ln.split(",")[0] for ln in lines] == ["step", "0", "300", "600"]
    (run / "metrics.csv").write_text("".join(lines[:2] + lines[3:]))  # step 300's row gone
    capsys.readouterr()
    assert main(["train", "--out", str(run), "--resume", "--quiet"]) == EXIT_RUN
    line = one_line(capsys.readouterr().err)
    assert "lacks 1 of the 3 evaluations up to step 600, the first at step 300" in line
    assert not (run / "summary.json").exists()


def test_a_whole_run_still_resumes(finished: Path, tmp_path: Path) -> None:
    """What the refusals leave alone: a stopped run whose metrics reach its checkpoint."""
    run = tmp_path / "run"
    shutil.copytree(finished, run)
    (run / "summary.json").unlink()  # stopped after its last checkpoint, before the summary
    assert RunFolder(run).evaluations(600, 300, final=False)
    assert main(["train", "--out", str(run), "--resume", "--quiet"]) == 0
    assert (run / "metrics.csv").read_text() == (finished / "metrics.csv").read_text()
    assert json.loads((run / "summary.json").read_text())["status"] == "finished"
