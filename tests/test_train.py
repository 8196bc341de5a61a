"""Training runs: the run folder, determinism, checkpoints, resume after a signal, transfer,
evaluation, and the errors a user meets."""

from __future__ import annotations

import argparse
import json
import signal
import subprocess
import sys
import time
from pathlib import Path
from types import SimpleNamespace

import gymnasium
import numpy as np
import pytest

from hdreprel import config as config_module
from hdreprel.cli import EXIT_BAD_INPUT, EXIT_RUN, main
from hdreprel.config import TrainConfig
from hdreprel.errors import CheckpointError
from hdreprel.runs.build import build_agent, make_env, seed_everything
from hdreprel.runs.evaluate import evaluate
from hdreprel.runs.folder import RunFolder
from hdreprel.runs.log import ProgressLine, ProgressRecord, last_progress, steps_label
from hdreprel.runs.loop import train
from hdreprel.train_flags import (
    add_config_arguments,
    config_arguments,
    config_from_arguments,
    domain_presets,
)

# A tiny run: enough steps for every learner to train, evaluate and checkpoint twice.
TINY = dict(
    steps=1200,
    collect_steps=100,
    learning_starts=128,
    batch_size=32,
    buffer_size=2000,
    eval_every=600,
    eval_episodes=2,
    checkpoint_every=600,
    epsilon_decay_steps=600,
    hidden=(32, 32),
    channels=(4, 8),
)


def tiny(**changes: object) -> TrainConfig:
    return TrainConfig.of(**{**TINY, **changes})


@pytest.fixture(scope="module")
def taxi_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("runs") / "taxi"
    train(tiny(), out, progress=False)
    return out


def test_run_folder_holds_everything(taxi_run: Path) -> None:
    assert TrainConfig.load(taxi_run / "config.json") == tiny()
    rows = RunFolder(taxi_run).metric_rows()
    assert [int(r["step"]) for r in rows] == [0, 600, 1200]
    assert {"eval_return", "eval_success", "loss_pick", "loss_drop"} <= set(rows[0])
    assert (taxi_run / "learning_curve.png").stat().st_size > 1000
    assert any((taxi_run / "tb").iterdir())
    assert (taxi_run / "checkpoints" / "latest.pt").exists()
    assert (taxi_run / "checkpoints" / "step_600.pt").exists()
    summary = json.loads((taxi_run / "summary.json").read_text())
    assert summary["step"] == 1200 and set(summary["final_eval"]) >= {"success_rate"}
    assert float(rows[-1]["updates"]) > 0


def test_same_seed_same_metrics(taxi_run: Path, tmp_path: Path) -> None:
    train(tiny(), tmp_path / "again", progress=False)
    assert (tmp_path / "again" / "metrics.csv").read_text() == (
        taxi_run / "metrics.csv"
    ).read_text()


def test_other_seed_other_metrics(taxi_run: Path, tmp_path: Path) -> None:
    train(tiny(seed=1), tmp_path / "seed1", progress=False)
    assert (tmp_path / "seed1" / "metrics.csv").read_text() != (
        taxi_run / "metrics.csv"
    ).read_text()


def test_checkpoint_round_trip(taxi_run: Path) -> None:
    state = RunFolder(taxi_run).load_checkpoint()
    assert state["step"] == 1200
    # a learner exists for each lifted option the run has executed, networks and all
    assert "pick/1" in state["networks"]
    assert set(state["networks"]) == {*state["agent"]["learners"], "grounding"}
    assert set(state["networks"]) <= {"pick/1", "drop/1", "grounding"}


def test_resume_after_sigterm_matches_uninterrupted_run(taxi_run: Path, tmp_path: Path) -> None:
    out = tmp_path / "interrupted"
    cmd = [sys.executable, "-m", "hdreprel.cli", "train", "--out", str(out), "--quiet"]
    for key, value in TINY.items():
        flag = "--" + key.replace("_", "-")
        cmd += [flag, *map(str, value)] if isinstance(value, tuple) else [flag, str(value)]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.time() + 120
    while time.time() < deadline and not (out / "metrics.csv").exists():
        time.sleep(0.05)
    time.sleep(0.5)
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=120)
    if proc.returncode == 0:
        pytest.skip("the run finished before the signal arrived")
    assert proc.returncode == 128 + signal.SIGTERM, err
    assert "--resume" in err and "Traceback" not in err
    checkpoint = RunFolder(out).load_checkpoint()
    assert 0 < checkpoint["step"] < 1200
    assert main(["train", "--out", str(out), "--resume", "--quiet"]) == 0
    assert (out / "metrics.csv").read_text() == (taxi_run / "metrics.csv").read_text()
    # summary.json's seconds count the run's time before the interruption too
    before, whole = checkpoint["seconds"], json.loads((out / "summary.json").read_text())["seconds"]
    assert before["act"] > 0 and set(before) <= set(whole)
    assert whole["act"] > before["act"] and all(whole[k] >= before[k] for k in before)
    best = [RunFolder(r).load_checkpoint(r / "checkpoints" / "best.pt") for r in (out, taxi_run)]
    assert best[0]["step"] == best[1]["step"]


def test_transfer_and_eval(
    taxi_run: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "plus_t"
    train(tiny(task="2", steps=600), out, transfer=taxi_run, progress=False)
    # the transferred run starts from the source's networks: its evaluation at step 0 is the
    # source's zero-shot evaluation with two passengers, on the same seeds
    assert main(["eval", str(taxi_run), "--passengers", "2", "--episodes", "2", "--json"]) == 0
    zero_shot = json.loads(capsys.readouterr().out)
    first = RunFolder(out).metric_rows()[0]
    assert float(first["eval_return"]) == pytest.approx(zero_shot["mean_return"])
    assert zero_shot["passengers"] == 2


def test_best_checkpoint_holds_the_best_evaluation(
    taxi_run: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    rows = RunFolder(taxi_run).metric_rows()
    ranked = [(float(r["eval_success"]), float(r["eval_return"]), -int(r["step"])) for r in rows]
    best_step = -max(ranked)[2]  # highest success, then return; the earliest of equals
    best = RunFolder(taxi_run).load_checkpoint(taxi_run / "checkpoints" / "best.pt")
    assert best["step"] == best_step
    assert best["eval"]["success_rate"] == pytest.approx(max(ranked)[0])
    # evaluated again on the same seeds, the best networks give that evaluation's figures
    episodes = str(TINY["eval_episodes"])
    assert (
        main(["eval", str(taxi_run), "--checkpoint", "best", "--episodes", episodes, "--json"]) == 0
    )
    report = json.loads(capsys.readouterr().out)
    assert report["checkpoint"] == "best" and report["checkpoint_step"] == best_step
    assert report["mean_return"] == pytest.approx(best["eval"]["mean_return"])
    assert main(["eval", str(taxi_run), "--checkpoint", "step_600", "--episodes", "1"]) == 0
    assert "step_600 networks (step 600)" in capsys.readouterr().out


@pytest.mark.parametrize(
    ("name", "message"),
    [
        (
            "step_7",
            "has no checkpoint 'step_7'; it has latest, best, step_600, step_1000, step_1200",
        ),
        ("final", "unknown checkpoint name 'final'"),
    ],
)
def test_eval_of_a_missing_checkpoint_says_what_there_is(
    taxi_run: Path, capsys: pytest.CaptureFixture[str], name: str, message: str
) -> None:
    assert main(["eval", str(taxi_run), "--checkpoint", name, "--episodes", "1"]) == EXIT_RUN
    assert message in capsys.readouterr().err


def test_eval_with_more_passengers(taxi_run: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["eval", str(taxi_run), "--passengers", "5", "--episodes", "2"]) == 0
    assert "5 passengers" in capsys.readouterr().out


def test_dqn_baseline_runs_deterministically(tmp_path: Path) -> None:
    config = tiny(agent="dqn", steps=600, eval_every=300)
    result = train(config, tmp_path / "a", progress=False)
    train(config, tmp_path / "b", progress=False)
    assert result.episodes == 2
    assert "loss_q" in RunFolder(tmp_path / "a").metric_rows()[0]
    assert (tmp_path / "a" / "metrics.csv").read_text() == (
        tmp_path / "b" / "metrics.csv"
    ).read_text()


def test_craftworld_runs_and_resumes_exactly(tmp_path: Path) -> None:
    """Craftworld's go_to learns from every grounding: what that needs (the statuses of the
    groundings in the current state) must survive a resume too."""
    config = tiny(domain="craftworld", task="make_bread", steps=600, eval_every=300)
    out = tmp_path / "craft"
    train(config, out, progress=False)
    networks = set(RunFolder(out).load_checkpoint()["networks"])
    assert networks <= {"go_to/1", "pick/1", "drop/1", "grounding"}
    halves = tmp_path / "halves"
    train(config.replace(steps=300), halves, progress=False)
    train(config, halves, resume=True, progress=False)
    assert (halves / "metrics.csv").read_text() == (out / "metrics.csv").read_text()


@pytest.mark.parametrize(
    "argv, message",
    [
        (["--domain", "chess"], "unknown domain 'chess'; known domains: craftworld, office, taxi"),
        (["--agent", "ppo"], "agent='ppo' is out of range"),
        (["--task", "9"], "unknown taxi task '9'"),
        (["--gamma", "1.5"], "gamma=1.5 is out of range"),
        (["--steps", "0"], "steps=0 is out of range"),
    ],
)
def test_bad_config(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], argv: list[str], message: str
) -> None:
    assert main(["train", "--out", str(tmp_path / "bad"), *argv]) == EXIT_BAD_INPUT
    assert message in capsys.readouterr().err


def test_transfer_from_another_domain(
    taxi_run: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    argv = [
        "train",
        "--out",
        str(tmp_path / "x"),
        "--domain",
        "craftworld",
        "--task",
        "make_bread",
        "--from",
        str(taxi_run),
    ]
    assert main(argv) == EXIT_RUN
    assert "cannot start a hdreprel run on craftworld" in capsys.readouterr().err
    assert not (tmp_path / "x").exists()


def test_corrupt_checkpoint(
    taxi_run: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "corrupt"
    out.mkdir()
    (out / "config.json").write_text((taxi_run / "config.json").read_text())
    (out / "checkpoints").mkdir()
    (out / "checkpoints" / "latest.pt").write_bytes(b"not a checkpoint")
    assert main(["train", "--out", str(out), "--resume"]) == EXIT_RUN
    assert "is corrupt or unreadable" in capsys.readouterr().err


def test_existing_run_is_not_overwritten(taxi_run: Path) -> None:
    before = (taxi_run / "metrics.csv").read_text()
    with pytest.raises(CheckpointError, match="holds a finished run"):
        train(tiny(), taxi_run, progress=False)
    assert (taxi_run / "metrics.csv").read_text() == before


def test_resume_refuses_config_changes(taxi_run: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["train", "--out", str(taxi_run), "--resume", "--lr", "0.1"]) == EXIT_BAD_INPUT
    assert "only --steps may be given" in capsys.readouterr().err


def test_dqn_cannot_take_more_passengers_than_its_vector(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "dqn"
    train(tiny(agent="dqn", steps=300, eval_every=300), out, progress=False)
    assert main(["eval", str(out), "--passengers", "5", "--episodes", "1"]) == EXIT_RUN
    assert "do not fit this environment" in capsys.readouterr().err


@pytest.mark.parametrize("agent", ["hdreprel", "dqn"])
def test_evaluation_stores_nothing(tmp_path: Path, agent: str) -> None:
    # every transition in the buffers comes from training steps, none from evaluation
    out = tmp_path / agent
    train(tiny(agent=agent, steps=300, eval_every=100, n_step=1), out, progress=False)
    learners = RunFolder(out).load_checkpoint()["agent"]["learners"]
    stored = sum(int(v["buffer"]["size"]) + len(v["window"]) for v in learners.values())
    assert stored == 300


class _MaskedSteps(gymnasium.Wrapper):  # type: ignore[type-arg]
    """Counts the steps whose action the previous info's action mask ruled out."""

    def __init__(self, env: gymnasium.Env) -> None:  # type: ignore[type-arg]
        super().__init__(env)
        self.mask = np.ones(6)
        self.steps = self.masked = 0

    def reset(self, **kwargs):  # type: ignore[no-untyped-def]
        obs, info = self.env.reset(**kwargs)
        self.mask = info["action_mask"]
        return obs, info

    def step(self, action):  # type: ignore[no-untyped-def]
        self.steps += 1
        self.masked += int(self.mask[action] == 0)
        obs, reward, terminated, truncated, info = self.env.step(action)
        self.mask = info["action_mask"]
        return obs, reward, terminated, truncated, info


@pytest.mark.parametrize("agent", ["hdreprel", "dqn"])
def test_masked_greedy_actions_never_leave_the_state_as_it_was(agent: str) -> None:
    """An untrained greedy policy walks into walls; with mask_noops it never does."""
    config = tiny(agent=agent)
    counts = []
    for mask_noops in (False, True):
        seed_everything(0)
        envs = [_MaskedSteps(make_env(config)) for _ in range(3)]
        evaluate(build_agent(config, envs[0]), envs, mask_noops=mask_noops)  # type: ignore[arg-type]
        counts.append((sum(e.masked for e in envs), sum(e.steps for e in envs)))
    (blocked, steps), (masked_blocked, masked_steps) = counts
    assert blocked > 0 and steps > 0
    assert masked_blocked == 0 and masked_steps > 0


def test_progress_writes_the_final_line_once_to_a_log(capsys: pytest.CaptureFixture[str]) -> None:
    progress = ProgressLine(10, enabled=True, every=0.0)
    progress.start(0)
    progress.update(5, 0.5, [])
    progress.update(10, 0.1, [(1.0, True)])
    progress.update(10, 0.1, [(1.0, True)], force=True)  # what the end of a run does
    lines = capsys.readouterr().err.splitlines()
    assert [line.split("|")[0].split() for line in lines] == [["step", "5/10"], ["step", "10/10"]]


def test_progress_records_go_to_their_file_with_or_without_the_line(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    path = tmp_path / "progress.jsonl"
    progress = ProgressLine(10, enabled=False, every=0.0, file=path)
    progress.start(0)
    progress.update(5, 0.5, [])
    progress.update(10, 0.1, [(1.0, True)])
    progress.update(10, 0.1, [(1.0, True)], force=True)  # the end of a run: no second record
    assert capsys.readouterr().err == ""
    records = [json.loads(line) for line in path.read_text().splitlines()]
    assert [(r["step"], r["total"], r["epsilon"]) for r in records] == [(5, 10, 0.5), (10, 10, 0.1)]
    assert set(records[0]) == {"step", "total", "steps_per_second", "epsilon", "time"}
    assert last_progress(path) == ProgressRecord(**records[-1])


def test_a_progress_file_cut_mid_line_still_reads(tmp_path: Path) -> None:
    path = tmp_path / "progress.jsonl"
    assert last_progress(path) is None  # no file yet
    whole = [ProgressRecord(s, 90, 50.0, 0.5, 1e9 + s).to_json() for s in (30, 60)]
    path.write_text("".join(json.dumps(r) + "\n" for r in whole) + '{"step": 90, "to')
    assert last_progress(path) == ProgressRecord(**whole[-1])
    progress = ProgressLine(90, enabled=False, every=0.0, file=path)  # a resumed run's
    progress.update(90, 0.1, [])
    lines = path.read_text().splitlines()
    assert len(lines) == 4 and lines[2] == '{"step": 90, "to'  # ended, not run together
    record = last_progress(path)
    assert record is not None and record.step == 90
    path.write_text('{"step": 5}\n[]\n')
    assert last_progress(path) is None


def test_the_grid_bar_reads_a_run_s_progress_file(taxi_run: Path) -> None:
    from hdreprel.grids.experiment import _Bar

    record = last_progress(taxi_run / "progress.jsonl")  # written with progress=False too
    assert record is not None and (record.step, record.total) == (1200, 1200)
    longer = SimpleNamespace(name=taxi_run.name, config=tiny(steps=2400))  # not finished yet
    bar = _Bar(1, [longer], taxi_run.parent, enabled=False)  # type: ignore[list-item]
    assert bar.initial == 1200


def test_domain_presets_apply_to_new_runs_unless_a_flag_says_otherwise() -> None:
    parser = argparse.ArgumentParser()
    add_config_arguments(parser)

    def config(*argv: str, base: TrainConfig | None = None) -> TrainConfig:
        return config_from_arguments(parser.parse_args(list(argv)), base)

    assert domain_presets("craftworld") == {
        "bound_targets": True,
        "gamma": 0.95,
        "buffer_size": 400_000,
        "mask_targets": True,
        "lr": 3e-4,
    }
    assert domain_presets("taxi") == {}
    assert config("--domain", "craftworld").learner.gamma == 0.95
    assert config("--domain", "craftworld", "--gamma", "0.9").learner.gamma == 0.9
    assert config("--domain", "taxi").learner.gamma == 0.99
    assert config("--domain", "craftworld").learner.bound_targets
    assert TrainConfig.for_domain("craftworld", task="break_rock").learner.bound_targets
    assert not config("--domain", "craftworld", "--no-bound-targets").learner.bound_targets
    assert (
        not config("--domain", "taxi").learner.bound_targets and not config().learner.bound_targets
    )
    assert config("--domain", "craftworld").agent.target_masks
    assert not config("--domain", "craftworld", "--no-mask-targets").agent.target_masks
    assert not config("--domain", "taxi").agent.target_masks
    saved = TrainConfig.of(domain="craftworld", task="make_bread")  # e.g. a run being resumed
    assert not config("--steps", "5", base=saved).learner.bound_targets
    assert not config("--steps", "5", base=saved).agent.mask_targets


@pytest.mark.parametrize(("native", "dtype"), [(True, "bfloat16"), (False, "float32")])
def test_update_dtype_auto_is_resolved_for_the_machine(
    monkeypatch: pytest.MonkeyPatch, native: bool, dtype: str
) -> None:
    """auto becomes bfloat16 on a CPU with AMX units and float32 elsewhere, when the config is
    made, so config.json records the dtype the run trained with; a given dtype is kept."""
    monkeypatch.setattr(config_module, "native_bfloat16", lambda: native)
    assert TrainConfig().learner.update_dtype == dtype
    assert TrainConfig.from_json(TrainConfig().to_json()).learner.update_dtype == dtype
    for given in ("float32", "bfloat16"):
        assert TrainConfig.of(update_dtype=given).learner.update_dtype == given
    with pytest.raises(ValueError, match=r"update_dtype='float16'.*float32, bfloat16 or auto"):
        TrainConfig.of(update_dtype="float16")


def test_learning_curve_labels_steps_in_thousands() -> None:
    assert [steps_label(v) for v in (0, 500, 25_000, 200_000, 1_500_000)] == [
        "0",
        "500",
        "25K",
        "200K",
        "1.5M",
    ]


def test_a_transferred_run_explores_from_where_its_source_ended(
    taxi_run: Path, tmp_path: Path
) -> None:
    source = TrainConfig.load(taxi_run / "config.json")
    argv = ["train", "--from", str(taxi_run), "--quiet", "--task", "2", "--steps", "300"]
    argv += ["--hidden", "32", "32", "--channels", "4", "8", "--eval-every", "300"]
    argv += ["--eval-episodes", "1", "--learning-starts", "128", "--batch-size", "32"]
    assert main([*argv, "--out", str(tmp_path / "continued")]) == 0
    continued = TrainConfig.load(tmp_path / "continued" / "config.json")
    ended = source.agent.epsilon(source.run.steps)
    assert continued.agent.epsilon_start == ended == source.agent.epsilon_end
    assert continued.agent.epsilon(0) == source.agent.epsilon_end
    # a given --epsilon-start wins
    assert main([*argv, "--out", str(tmp_path / "restarted"), "--epsilon-start", "1"]) == 0
    assert TrainConfig.load(tmp_path / "restarted" / "config.json").agent.epsilon_start == 1.0


def test_config_arguments_give_the_same_config_back() -> None:
    config = TrainConfig.for_domain(
        "craftworld", task="break_rock", hidden=(64,), lr=3e-4, all_groundings=False, seed=7
    )
    parser = argparse.ArgumentParser()
    add_config_arguments(parser)
    assert config_from_arguments(parser.parse_args(config_arguments(config))) == config
