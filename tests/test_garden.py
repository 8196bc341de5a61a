"""A domain of a user's own, as a new user writes one: the garden of tests/data/garden (a
gardener, a well, two plants to water; the options fill, with no argument, and pour(P); the
gardener's cell and a full watering can latent, the can a flag). It agrees with its
environment, its grounding network reads the flag, a run without --task trains its first
task, and explain speaks of its own actions."""

from __future__ import annotations

import json
import re
from pathlib import Path

import pytest

from hdreprel.cli import main
from hdreprel.config import TrainConfig
from hdreprel.envs.check import check_domain
from hdreprel.knowledge import load_domain

GARDEN = Path(__file__).parent / "data" / "garden" / "garden.pl"
ACTIONS = ("up", "down", "left", "right", "fill", "pour")
"""garden.toml's env.actions."""
TINY = (
    "--steps", "300", "--collect-steps", "100", "--learning-starts", "128", "--batch-size",
    "32", "--buffer-size", "2000", "--eval-every", "300", "--eval-episodes", "1",
    "--checkpoint-every", "300", "--hidden", "32", "32", "--channels", "4", "8",
)  # fmt: skip


def test_the_garden_agrees_with_its_environment() -> None:
    report = check_domain(GARDEN, steps=300)
    assert report.disagreements == ()
    latent = load_domain(GARDEN).latent_layout()
    assert [(f.codec, f.template, f.width) for f in latent.fields] == [
        ("cell", "gardener_at(_)", 2),
        ("flag", "can_full", 1),
    ]


@pytest.fixture(scope="module")
def garden_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("garden") / "run"
    assert main(["train", "--domain", str(GARDEN), "--out", str(out), "--quiet", *TINY]) == 0
    return out


def test_a_run_without_a_task_trains_the_first_declared(garden_run: Path) -> None:
    config = TrainConfig.load(garden_run / "config.json")
    assert config.run.task == "water_all"  # garden.toml's first [tasks.NAME]
    assert config.agent.ground_latents  # the cell and the flag, read off the image


def test_explain_names_the_declared_actions(
    garden_run: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(["explain", str(garden_run), "--steps", "20"]) == 0
    out = capsys.readouterr().out
    # each step's scores, the header's "Q-values: [chosen], (masked out)" line first
    scores = [line for line in out.splitlines() if line.startswith("Q-values: ")][1:]
    assert scores and all(
        re.fullmatch(r"Q-values: " + "  ".join(rf"[\[(]?{a} -?\d+\.\d\d[\])]?" for a in ACTIONS), s)
        for s in scores
    ), scores[0]
    assert re.search(r"^action (up|down|left|right|fill|pour), reward ", out, re.MULTILINE)
    # fill has no argument: its input is the well's field, on the input line itself
    assert re.search(r"^input of fill: at\(well,cell\(\d,\d\)\)$", out, re.MULTILINE), out
    assert re.search(r"^latent img:can_full: read (can_full|can_full=0) ", out, re.MULTILINE)
    assert main(["explain", str(garden_run), "--steps", "2", "--json"]) == 0
    header = json.loads(capsys.readouterr().out.splitlines()[0])
    assert header["actions"] == list(ACTIONS)
