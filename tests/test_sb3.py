"""The Stable-Baselines3 agents (sb3-dqn, sb3-ppo): a run folder like every agent's, resume
after SIGTERM to the same metrics, ``hdreprel eval``, the Table I network, and clear errors
for settings SB3 does not take."""

from __future__ import annotations

import json
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import torch

from hdreprel.agents import Agent
from hdreprel.cli import main
from hdreprel.config import TrainConfig
from hdreprel.errors import ConfigError
from hdreprel.runs.build import build_agent, make_env
from hdreprel.runs.folder import METRIC_COLUMNS

pytest.importorskip("stable_baselines3")

from hdreprel.agents.sb3 import HybridExtractor, SB3Agent, parse_settings, sb3_keywords

STEPS = 2000
# PPO's rollouts are 512 steps here, so a 2K run holds four and checkpoints between them
FLAGS = {
    "sb3-dqn": ["--learning-starts", "200", "--buffer-size", "2000", "--batch-size", "32"],
    "sb3-ppo": ["--sb3", "n_steps=512,batch_size=64,n_epochs=2"],
}
LOSS_COLUMNS = {
    "sb3-dqn": ["loss_q"],
    "sb3-ppo": ["loss_policy", "loss_value", "loss_entropy"],
}


def _train(agent: str, out: Path, *extra: str) -> subprocess.Popen[str]:
    command = [sys.executable, "-m", "hdreprel.cli", "train", "--domain", "taxi", "--task",
               "1", "--agent", agent, "--steps", str(STEPS), "--eval-every", "500",
               "--checkpoint-every", "1000", "--seed", "4", "--out", str(out), "--quiet",
               *FLAGS[agent], *extra]  # fmt: skip
    return subprocess.Popen(command, stderr=subprocess.PIPE, text=True)


@pytest.mark.parametrize("agent", ["sb3-dqn", "sb3-ppo"])
def test_an_sb3_agent_trains_resumes_after_sigterm_and_is_evaluated(
    agent: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    whole, split = tmp_path / "whole", tmp_path / "split"
    assert _train(agent, whole).wait(timeout=600) == 0
    rows = (whole / "metrics.csv").read_text().splitlines()
    assert rows[0].split(",") == [*METRIC_COLUMNS, *LOSS_COLUMNS[agent], "unexplained"]
    assert [int(r.split(",")[0]) for r in rows[1:]] == list(range(0, STEPS + 1, 500))
    losses = [r.split(",")[len(METRIC_COLUMNS)] for r in rows[1:]]
    assert any(losses), "SB3 logged no loss in 2K steps"
    summary = json.loads((whole / "summary.json").read_text())
    assert summary["status"] == "finished" and summary["step"] == STEPS
    assert {"latest", "best", f"step_{STEPS}"} <= {
        p.stem for p in (whole / "checkpoints").glob("*.pt")
    }

    # the same run, stopped by SIGTERM after its first checkpoint, then resumed
    child = _train(agent, split)
    deadline = time.monotonic() + 300
    while not (split / "checkpoints" / "latest.pt").exists():
        assert child.poll() is None and time.monotonic() < deadline
        time.sleep(0.2)
    child.send_signal(signal.SIGTERM)
    _, err = child.communicate(timeout=300)
    assert child.returncode == 128 + signal.SIGTERM, err
    assert not (split / "summary.json").exists()
    resumed = subprocess.run(
        [sys.executable, "-m", "hdreprel.cli", "train", "--out", str(split), "--resume", "--quiet"],
        stderr=subprocess.PIPE, text=True, timeout=600,
    )  # fmt: skip
    assert resumed.returncode == 0, resumed.stderr
    # SB3's state, its replay buffer and its generators came back: the very same curve
    assert (split / "metrics.csv").read_text() == (whole / "metrics.csv").read_text()

    assert main(["eval", str(whole), "--episodes", "3", "--json"]) == 0
    reply = json.loads(capsys.readouterr().out)
    assert reply["episodes"] == 3 and reply["checkpoint_step"] == STEPS
    assert 0.0 <= reply["success_rate"] <= 1.0
    # five passengers need more object slots than its network has: one line that says so
    assert main(["eval", str(whole), "--passengers", "5", "--episodes", "1"]) == 4
    (line,) = capsys.readouterr().err.strip().splitlines()
    assert "do not fit this environment (size mismatch for " in line
    # explain names the scores it shows: a DQN's Q-values, PPO's action logits
    assert main(["explain", str(whole), "--steps", "2"]) == 0
    scores = "Q-values" if agent == "sb3-dqn" else "logits"
    chosen = rf"^{scores}: .*\[(up|down|left|right|pick|drop) -?\d+\.\d\d\]"
    assert re.search(chosen, capsys.readouterr().out, re.M)


@pytest.mark.parametrize("agent", ["sb3-dqn", "sb3-ppo"])
def test_the_sb3_network_is_table_i_on_the_whole_observation(agent: str) -> None:
    config = TrainConfig.of(agent=agent)
    env = make_env(config)
    built: Agent = build_agent(config, env)
    assert isinstance(built, SB3Agent)
    policy = built.model.policy
    extractor = (
        policy.features_extractor if agent == "sb3-ppo" else built.model.q_net.features_extractor
    )  # type: ignore[attr-defined]
    assert isinstance(extractor, HybridExtractor)
    obs, _ = env.reset(seed=0)
    image_shape = obs["image"].shape
    widths = [conv.out_channels for conv in extractor.encoder.convs]
    assert widths == list(config.learner.channels)
    assert extractor.features_dim == extractor.encoder.out_dim + obs["objects"].shape[0]
    linears = [m.out_features for m in policy.modules() if isinstance(m, torch.nn.Linear)]
    assert linears[: len(config.learner.hidden)] == list(config.learner.hidden)
    # its greedy policy scores every action of the whole observation, masks or not
    controller = built.greedy()
    scorer, image, vector = controller.policy_input(obs)
    assert image is not None and image.shape == image_shape
    np.testing.assert_array_equal(vector, obs["objects"])
    scores = scorer.action_scores([image], [vector])
    assert scores.shape == (1, env.action_space.n)  # type: ignore[attr-defined]
    assert not config.masks_actions and TrainConfig.of(agent="dqn").masks_actions


def test_sb3_settings_map_from_the_config_and_override_it() -> None:
    config = TrainConfig.of(agent="sb3-dqn", lr=3e-4, gamma=0.95, collect_steps=50,
                            updates_per_step=0.5, target_tau=0.01)  # fmt: skip
    keywords = sb3_keywords(config)
    assert keywords["learning_rate"] == 3e-4 and keywords["gamma"] == 0.95
    assert keywords["train_freq"] == (50, "step") and keywords["gradient_steps"] == 25
    assert keywords["tau"] == 0.01 and keywords["target_update_interval"] == 1
    ppo = sb3_keywords(config.replace(agent="sb3-ppo", sb3="n_steps=256, ent_coef=0.01"))
    assert ppo == {"learning_rate": 3e-4, "gamma": 0.95, "n_steps": 256, "ent_coef": 0.01}
    assert parse_settings("net=[64, 64],activation=tanh") == {
        "net": [64, 64],
        "activation": "tanh",
    }


@pytest.mark.parametrize(
    ("setting", "message"),
    [
        (
            "n_step=5",
            r"'n_step' is not a setting of PPO \(no such keyword\); its settings: .*n_steps",
        ),
        ("seed=3", r"'seed' is not a setting of PPO \(the adapter sets it\)"),
        ("n_steps", r"'n_steps' is not KEY=VALUE"),
        ("n_steps=0", r"config sb3: "),
    ],
)
def test_bad_sb3_settings_are_refused_before_a_folder_is_made(
    setting: str, message: str, tmp_path: Path
) -> None:
    config = TrainConfig.of(agent="sb3-ppo", sb3=setting)
    with pytest.raises(ConfigError, match=message) as caught:
        build_agent(config, make_env(config))
    assert caught.value.field == "sb3"
    out = tmp_path / "run"
    status = main(["train", "--agent", "sb3-ppo", "--sb3", setting, "--steps", "100",
                   "--out", str(out), "--quiet"])  # fmt: skip
    assert status != 0 and not out.exists()


def test_an_unknown_agent_lists_the_sb3_ones() -> None:
    with pytest.raises(ConfigError, match="one of hdreprel, dqn, sb3-dqn, sb3-ppo"):
        TrainConfig.of(agent="sb3-a2c")
