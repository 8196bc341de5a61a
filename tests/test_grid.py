"""A grid file's agent variants and report pairs: what they make of the runs, every mistake in
them named by file and key, and the shipped baselines grid, whose cells are the paper's."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from hdreprel.grids.grid import GridError, default_pairs, load_grid

ROOT = Path(__file__).resolve().parents[1]

GRID = """
[grid]
agents = ["dqn", "slow"]
seeds = [0, 1]

[agents.slow]
agent = "hdreprel"
label = "HDRePReL, slow"
lr = 0.0005

[train]
eval_every = 500

[report]
pairs = [["hdreprel", "slow"], ["slow", "dqn"]]

[tasks.t1]
domain = "taxi"
task = "1"
steps = 2000

[tasks.t2]
from = "t1"
domain = "taxi"
task = "2"
steps = 1000
[tasks.t2.train]
lr = 0.002
eval_every = 250
"""


def write(tmp_path: Path, text: str) -> Path:
    path = tmp_path / "grid.toml"
    path.write_text(text)
    return path


def test_a_variant_runs_its_agent_with_its_flags_under_its_own_name(tmp_path: Path) -> None:
    grid = load_grid(write(tmp_path, GRID))
    assert [r.name for r in grid.runs] == [
        "t1/dqn-s0", "t1/dqn-s1", "t1/slow-s0", "t1/slow-s1",
        "t2/dqn-s0", "t2/dqn-s1", "t2/slow-s0", "t2/slow-s1",
    ]  # fmt: skip
    slow, dqn = grid.run("t1/slow-s1").config, grid.run("t1/dqn-s1").config
    assert (slow.run.agent, slow.learner.lr, slow.run.seed) == ("hdreprel", 0.0005, 1)
    assert (dqn.run.agent, dqn.learner.lr) == ("dqn", 0.001)
    # a variant's flags come after the task's own (lr), the task's others stay (eval_every)
    transfer = grid.run("t2/slow-s0")
    assert (transfer.config.learner.lr, transfer.config.run.eval_every) == (0.0005, 250)
    assert grid.run("t2/dqn-s0").config.learner.lr == 0.002
    assert transfer.source == "t1/slow-s0"  # +T from the variant's own run
    assert grid.pairs == (("hdreprel", "slow"), ("slow", "dqn"))
    saved = json.loads(json.dumps(grid.to_json()))
    assert saved["agents"]["slow"] == {
        "agent": "hdreprel", "label": "HDRePReL, slow", "train": {"lr": 0.0005},
    }  # fmt: skip
    assert saved["agents"]["dqn"] == {"agent": "dqn", "label": "", "train": {}}
    assert saved["runs"]["t1/slow-s0"]["agent"] == "slow"
    assert saved["pairs"] == [["hdreprel", "slow"], ["slow", "dqn"]]


def test_a_plain_agent_may_have_a_table_for_its_label_and_pairs_default(tmp_path: Path) -> None:
    text = GRID.replace('agents = ["dqn", "slow"]', 'agents = ["hdreprel", "dqn", "slow"]')
    text = text.replace('pairs = [["hdreprel", "slow"], ["slow", "dqn"]]\n', "")
    text += '\n[agents.dqn]\nlabel = "DQN (ours)"\n'
    grid = load_grid(write(tmp_path, text))
    assert [(a.name, a.agent, a.label, a.is_variant) for a in grid.agents] == [
        ("hdreprel", "hdreprel", "", False),
        ("dqn", "dqn", "DQN (ours)", False),
        ("slow", "hdreprel", "HDRePReL, slow", True),
    ]
    assert grid.pairs == (("hdreprel", "dqn"), ("hdreprel", "slow"))  # HDRePReL against each
    assert default_pairs(["dqn", "slow"]) == ()
    assert load_grid(write(tmp_path, text.replace("[report]", "[report]\npairs = []"))).pairs == ()


@pytest.mark.parametrize(
    ("change", "key", "says"),
    [
        (('"dqn", "slow"]', '"dqn", "fast"]'), "grid.agents[1]", "unknown agent 'fast'"),
        (('"dqn", "slow"]', '"dqn", "fast"]'), "grid.agents[1]", "[agents.fast] table"),
        (('agent = "hdreprel"\n', ""), "agents.slow.agent", "missing"),
        (('agent = "hdreprel"', 'agent = "ppo"'), "agents.slow.agent", "unknown agent 'ppo'"),
        (("lr = 0.0005\n", "lrr = 0.0005\n"), "agents.slow.lrr", "unknown train flag"),
        (("lr = 0.0005\n", 'lr = "fast"\n'), "agents.slow.lr", "expected a"),
        (("lr = 0.0005\n", "gamma = 2\n"), "agents.slow.gamma", "out of range"),
        (("lr = 0.0005\n", "seed = 3\n"), "agents.slow.seed", "set by the grid"),
        (('label = "HDRePReL, slow"', "label = 3"), "agents.slow.label", "expected a string"),
        (
            ("[agents.slow]", '[agents.slower]\nagent = "dqn"\n[agents.slow]'),
            "agents.slower",
            "'slower' is not in grid.agents",
        ),
        (
            ("[agents.slow]", "[agents.dqn]\nlr = 1e-4\n[agents.slow]"),
            "agents.dqn.lr",
            "unknown key",
        ),
        (('["slow", "dqn"]]', '["slow", "ppo"]]'), "report.pairs[1]", "'ppo' is neither"),
        (('["slow", "dqn"]]', '["slow", "slow"]]'), "report.pairs[1]", "with itself"),
        (('["slow", "dqn"]]', '["hdreprel", "slow"]]'), "report.pairs[1]", "twice"),
        (('["slow", "dqn"]]', '["slow"]]'), "report.pairs[1]", "a pair of agent names"),
        (("pairs = [", "pears = ["), "report.pears", "unknown key"),
    ],
)
def test_every_mistake_in_a_variant_or_a_pair_names_the_file_and_the_key(
    tmp_path: Path, change: tuple[str, str], key: str, says: str
) -> None:
    assert change[0] in GRID
    path = write(tmp_path, GRID.replace(change[0], change[1], 1))
    with pytest.raises(GridError) as caught:
        load_grid(path)
    assert caught.value.key == key
    assert str(caught.value).startswith(f"{path}: {key}: ") and says in str(caught.value)


def test_a_variant_name_must_be_one_plain_folder_name(tmp_path: Path) -> None:
    text = GRID.replace('"slow"]', '"s/low"]').replace("[agents.slow]", '[agents."s/low"]')
    with pytest.raises(GridError) as caught:
        load_grid(write(tmp_path, text.replace('["hdreprel", "slow"], ["slow", "dqn"]', "")))
    assert caught.value.key == "agents.s/low" and "cannot name an agent variant" in str(
        caught.value
    )


def test_the_baselines_grid_shares_its_cells_with_the_paper_and_office_grids() -> None:
    baselines = load_grid(ROOT / "experiments" / "baselines.toml")
    assert [a.name for a in baselines.agents] == [
        "sb3-ppo", "sb3-dqn", "planner-only", "no-grounding",
    ]  # fmt: skip
    assert len(baselines.runs) == 4 * 4 * 5 and all(t.why for t in baselines.tasks)
    assert {("planner-only", "hdreprel"), ("no-grounding", "hdreprel")} <= set(baselines.pairs)
    # make baselines reports these tasks alone
    makefile = (ROOT / "Makefile").read_text()
    (tasks,) = [line for line in makefile.splitlines() if line.startswith("BASELINE_TASKS :=")]
    assert tasks.split(":=")[1].strip().split(",") == [t.name for t in baselines.tasks]
    others = [load_grid(ROOT / "experiments" / f"{n}.toml") for n in ("paper", "office")]
    for task in baselines.tasks:
        (same,) = [t for g in others for t in g.tasks if t.name == task.name]
        assert (task.domain, task.task, task.steps, task.train, task.source, task.zero_shot) == (
            same.domain, same.task, same.steps, same.train, same.source, same.zero_shot,
        )  # fmt: skip
    # each rung is HDRePReL with one flag changed, so its curves compare with the paper's
    paper = others[0]
    hdreprel = paper.run("taxi-1/hdreprel-s3").config
    assert baselines.run("taxi-1/planner-only-s3").config.differences(hdreprel) == {
        "abstraction": ("full", "closure")
    }
    assert baselines.run("taxi-1/no-grounding-s3").config.differences(hdreprel) == {
        "ground_latents": (False, True)
    }


def test_the_replay_ratio_grid_differs_from_the_paper_and_office_cells_in_the_ratio_alone() -> None:
    ratios = load_grid(ROOT / "experiments" / "replay-ratio.toml")
    assert [a.name for a in ratios.agents] == ["ratio-0.25", "ratio-0.5"]
    assert ratios.sections == ("updates",) and len(ratios.runs) == 3 * 2 * 3
    makefile = (ROOT / "Makefile").read_text()
    (tasks,) = [line for line in makefile.splitlines() if line.startswith("REPLAY_RATIO_TASKS :=")]
    assert tasks.split(":=")[1].strip().split(",") == [t.name for t in ratios.tasks]
    others = [load_grid(ROOT / "experiments" / f"{n}.toml") for n in ("paper", "office")]
    for task in ratios.tasks:
        (same,) = [g for g in others if any(t.name == task.name for t in g.tasks)]
        ratio_1 = same.run(f"{task.name}/hdreprel-s2").config
        for agent, ratio in (("ratio-0.25", 0.25), ("ratio-0.5", 0.5)):
            config = ratios.run(f"{task.name}/{agent}-s2").config
            assert config.differences(ratio_1) == {"updates_per_step": (ratio, 1.0)}
