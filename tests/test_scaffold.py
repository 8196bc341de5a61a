"""``hdreprel new-domain``: the three files it writes, every name and file it refuses, and the
domain they make working end to end from a folder outside the package with no PYTHONPATH:
check, plan, abstraction, train and a one-run grid on a local Ray cluster."""

from __future__ import annotations

import json
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from hdreprel.cli import EXIT_BAD_INPUT, main
from hdreprel.config import TrainConfig
from hdreprel.declarations import bundled_domains, load_declaration
from hdreprel.envs import LEFT, PICK, make_task
from hdreprel.knowledge import load_domain
from hdreprel.scaffold import TEMPLATES, Scaffold, check_name, write_domain

NAME = "treasure"
"""The name the tests give their domain (a Prolog module and a Python module ``treasure_env``
of this name: every test writes the same text, so a module loaded by one serves the next)."""
FILES = (f"{NAME}.pl", f"{NAME}.toml", f"{NAME}_env.py")
SIZE = 7
ITEMS = ("key", "gem")
TASK_ITEMS = {"fetch_key": {"key"}, "fetch_both": {"key", "gem"}}


def run(capsys: pytest.CaptureFixture[str], *argv: str) -> tuple[int, str, str]:
    status = main(list(argv))
    out, err = capsys.readouterr()
    return status, out, err


# --- the files -------------------------------------------------------------------------------


def test_new_domain_writes_the_three_files_and_says_what_to_run(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    folder = tmp_path / "my domains" / "new"  # made, parents too
    status, out, err = run(capsys, "new-domain", NAME, "--dir", str(folder))
    assert status == 0 and err == ""
    assert sorted(p.name for p in folder.iterdir()) == sorted(FILES)
    for name in FILES:
        assert f"wrote {folder / name}\n" in out
    for command in ("check", "plan", "abstraction", "train --domain", "experiment"):
        assert f"hdreprel {command} " in out
    assert "[grid]" in out and 'domain = "treasure.pl"' in out

    pl, toml, env = (folder / name for name in FILES)
    assert pl.read_text().startswith(f":- module({NAME}, []).\n")
    assert "class TreasureEnv(GridEnv):" in env.read_text()
    for text in (pl.read_text(), toml.read_text(), env.read_text()):
        assert "$" not in text  # every placeholder filled
    declaration = load_declaration(pl)
    assert declaration.entry_point == "treasure_env:TreasureEnv"
    assert declaration.env_id == "treasure_env/Treasure-v0"
    assert declaration.python_path == (folder.resolve(),)
    assert {t: p.goal for t, p in declaration.tasks.items()} == {
        "fetch_key": "fetch_key",
        "fetch_both": "fetch_both",
    }
    assert dict(declaration.train) == {"bound_targets": True, "gamma": 0.95}
    assert declaration.actions == ("up", "down", "left", "right", "pick", "drop")
    # what the files say of a typed option and of the image's values
    text = " ".join(pl.read_text().replace("%", " ").split())
    assert "a type among its conditions: a literal declared static/1" in text
    assert "image values are multiples of 1/2 in [0, 127.5]" in " ".join(env.read_text().split())
    # the environment's docstring is its spec, section by section
    sections = re.findall(r"^    ## (.+)$", env.read_text(), re.MULTILINE)
    assert sections == [
        "Description", "Action Space", "Observation Space", "Starting State", "Rewards",
        "Episode End", "Information", "Arguments", "Version History",
    ]  # fmt: skip


def test_the_class_name_is_the_name_in_camel_case(tmp_path: Path) -> None:
    assert Scaffold("my_world_2", tmp_path).camel == "MyWorld2"
    written = write_domain("my_world_2", tmp_path)
    assert [p.name for p in written] == ["my_world_2.pl", "my_world_2.toml", "my_world_2_env.py"]
    assert load_declaration(written[0]).entry_point == "my_world_2_env:MyWorld2Env"


def test_the_templates_are_the_package_data_the_wheel_ships() -> None:
    assert sorted(p.name for p in TEMPLATES.iterdir()) == sorted(
        Scaffold(NAME, Path()).files  # every template is used, and only they are there
    )


# --- refusals ----------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("name", "says"),
    [
        ("Treasure", "domain name 'Treasure': must be a lowercase letter"),
        ("2nd", "domain name '2nd': must be"),
        ("my-world", "domain name 'my-world': must be"),
        ("my world", "domain name 'my world': must be"),
        ("", "domain name '': must be"),
        ("office", "domain name 'office' is a bundled domain's"),
        ("taxi", "domain name 'taxi' is a bundled domain's"),
        ("htn", "domain name 'htn' is taken by a Prolog module"),
        ("lists", "domain name 'lists' is taken by a Prolog module"),
    ],
)
def test_a_bad_name_is_refused_and_nothing_is_written(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], name: str, says: str
) -> None:
    folder = tmp_path / "out"
    status, out, err = run(capsys, "new-domain", name, "--dir", str(folder))
    assert status == EXIT_BAD_INPUT and out == ""
    assert err.startswith(f"hdreprel: {says}") and err.count("\n") == 1
    assert not folder.exists()


def test_every_bundled_name_is_refused() -> None:
    for name in bundled_domains():
        with pytest.raises(ValueError, match="bundled domain"):
            check_name(name)


@pytest.mark.parametrize("existing", FILES)
def test_an_existing_file_is_refused_and_nothing_is_written(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], existing: str
) -> None:
    (tmp_path / existing).write_text("mine\n")
    status, out, err = run(capsys, "new-domain", NAME, "--dir", str(tmp_path))
    assert status == EXIT_BAD_INPUT and out == ""
    says = f"{tmp_path / existing} exists already; move it away or choose another name"
    assert err == f"hdreprel: {says}\n"
    assert [p.name for p in tmp_path.iterdir()] == [existing]
    assert (tmp_path / existing).read_text() == "mine\n"


def test_a_dir_that_is_a_file_is_refused(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    (tmp_path / "file").write_text("")
    status, _, err = run(capsys, "new-domain", NAME, "--dir", str(tmp_path / "file"))
    assert status == EXIT_BAD_INPUT
    assert err == f"hdreprel: --dir {tmp_path / 'file'}: not a folder\n"


# --- the environment against the domain file, in process ----------------------------------------


@pytest.mark.parametrize("task", ["fetch_key", "fetch_both"])
def test_random_legal_steps_keep_the_vector_and_the_facts_in_step(
    tmp_path: Path, task: str
) -> None:
    pl = write_domain(NAME, tmp_path)[0]
    domain = load_domain(pl)
    layout = domain.layout()
    env = make_task(pl, task)
    obs, info = env.reset(seed=0)
    assert layout.size == obs["objects"].shape[0] == 4
    rng = np.random.default_rng(0)
    episodes = 0
    for _ in range(400):
        kinds = domain.fact_kinds(info["facts"])
        structured = {f for f, kind in kinds.items() if kind == "structured"}
        assert layout.decode(obs["objects"]) == structured
        assert sorted(kinds.values()).count("latent") == 1 and len(structured) == 2, kinds
        assert env.observation_space.contains(obs)
        image = obs["image"]
        assert np.array_equal(image * 2, np.rint(image * 2))  # multiples of 1/2
        (agent,) = [f for f, kind in kinds.items() if kind == "latent"]
        row, col = map(int, re.findall(r"\d+", agent))
        assert np.argwhere(image[0] == 0.5).tolist() == [[row, col]]  # the image shows it
        mask = info["action_mask"]
        assert mask.dtype == np.int8 and mask.shape == (6,) and mask.any()
        obs, reward, terminated, truncated, info = env.step(rng.choice(np.flatnonzero(mask)))
        held = {i for i in ITEMS if f"holding({i})" in info["facts"]}
        assert terminated == (held >= TASK_ITEMS[task])  # never starts done, so only a pick
        assert reward == (29.0 if terminated else -1.0)
        if terminated or truncated:
            episodes += 1
            obs, info = env.reset()
    assert episodes >= 1
    env.close()


def test_the_pictures_and_the_agent_s_cells(tmp_path: Path) -> None:
    pl = write_domain(NAME, tmp_path)[0]
    env = make_task(pl, "fetch_both", render_mode="ansi")
    env.reset(seed=0, options={"agent": (3, 3), "objects": {"key": (3, 2)}})
    env.step(LEFT)  # onto the key
    _, _, terminated, _, info = env.step(PICK)
    assert "holding(key)" in info["facts"] and not terminated
    text = str(env.render())
    assert "carrying key" in text and "|..@....|" in text
    base = env.unwrapped
    assert len(base.agent_cells()) == SIZE * SIZE - 6 and base.agent_cell == (3, 2)
    _, info = base.place_agent((0, 0))
    assert "agent_at(cell(0,0))" in info["facts"]
    rgb = make_task(pl, "fetch_key", render_mode="rgb_array")
    rgb.reset(seed=0)
    picture = rgb.render()
    assert picture.shape == (190, 168, 3) and picture.dtype == np.uint8


# --- end to end, from a folder outside the package, with no PYTHONPATH ------------------------


def _hdreprel() -> list[str]:
    exe = shutil.which("hdreprel", path=str(Path(sys.executable).parent))
    return [exe] if exe is not None else [sys.executable, "-m", "hdreprel.cli"]


def test_a_new_domain_checks_plans_abstracts_trains_and_runs_a_grid(tmp_path: Path) -> None:
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    env["RAY_ADDRESS"] = ""

    def hdreprel(*argv: str, timeout: float = 120) -> subprocess.CompletedProcess[str]:
        done = subprocess.run(
            [*_hdreprel(), *argv], capture_output=True, text=True, cwd=tmp_path, env=env,
            timeout=timeout, stdin=subprocess.DEVNULL,
        )  # fmt: skip
        assert done.returncode == 0, f"hdreprel {' '.join(argv)}:\n{done.stdout}\n{done.stderr}"
        return done

    hdreprel("new-domain", NAME, "--dir", "my domains")
    pl = f"my domains/{NAME}.pl"  # relative to cwd, tmp_path: not on any path of Python's

    checked = hdreprel("check", pl, "--steps", "500")
    assert "task fetch_key: 500 steps" in checked.stdout and "agrees" in checked.stdout
    plans = {"fetch_key": "go_to(key) ; pick(key)",
             "fetch_both": "go_to(key) ; pick(key) ; go_to(gem) ; pick(gem)"}  # fmt: skip
    for task, plan in plans.items():
        planned = hdreprel("plan", pl, "--task", task, "--seed", "0", "--trust-domain").stdout
        assert f"plan: {plan}\n" in planned
    for option, literals, fields in [
        ("go_to(key)", {"at(key,_)", "img:agent_at(_)"}, [0]),
        ("go_to(gem)", {"at(gem,_)", "img:agent_at(_)"}, [1]),
        ("pick(key)", {"at(key,_)", "holdable(key)", "holding(key)", "img:agent_at(_)"}, [0]),
        ("pick(gem)", {"at(gem,_)", "holdable(gem)", "holding(gem)", "img:agent_at(_)"}, [1]),
    ]:
        reply = json.loads(hdreprel("abstraction", pl, option, "--json").stdout)
        assert {lit["text"] for lit in reply["literals"]} == {"action", *literals}
        assert reply["latent"] == ["img:agent_at(_)"] and reply["input"]["fields"] == fields

    tiny = ["--collect-steps", "100", "--learning-starts", "256", "--batch-size", "32",
            "--buffer-size", "4000", "--eval-every", "1000", "--eval-episodes", "3",
            "--checkpoint-every", "1000", "--hidden", "32", "32",
            "--channels", "4", "8"]  # fmt: skip
    hdreprel("train", "--domain", pl, "--task", "fetch_both", "--steps", "2000", *tiny,
             "--out", "run", "--quiet", timeout=300)  # fmt: skip
    summary = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert summary["status"] == "finished" and summary["step"] == 2000
    config = TrainConfig.load(tmp_path / "run" / "config.json")
    assert config.run.domain == str((tmp_path / pl).resolve())
    assert config.learner.bound_targets and config.learner.gamma == 0.95  # the [train] preset

    grid = tmp_path / "my domains" / "grid.toml"
    grid.write_text(
        '[grid]\nagents = ["hdreprel"]\nseeds = [0]\n\n'
        "[train]\neval_every = 1000\neval_episodes = 3\ncheckpoint_every = 1000\n"
        "learning_starts = 256\n\n"
        f'[tasks.fetch_key]\ndomain = "{NAME}.pl"\ntask = "fetch_key"\nsteps = 2000\n'
    )
    done = hdreprel("experiment", str(grid.relative_to(tmp_path)), "--num-cpus", "1",
                    "--out", "runs", "--results", "results", "--quiet", timeout=600)  # fmt: skip
    assert "1 finished of 1 runs" in done.stderr
    kept = tmp_path / "results" / "fetch_key" / "hdreprel-s0"
    assert json.loads((kept / "summary.json").read_text())["step"] == 2000
    assert (kept / "episode.gif").read_bytes()[:6] == b"GIF89a"  # explain drew its episode
    assert "plan: go_to(key) ; pick(key)" in (kept / "episode.txt").read_text()
