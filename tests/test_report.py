"""The grid report on fixture run folders: the table's values, the runs it leaves out, the
figures; and the report of two results folders as one (a cell they share, a cell they hold
with different configs, a variant, the pairs they name)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from hdreprel.cli import main
from hdreprel.grids.grid import load_grid
from hdreprel.grids.report import results_markdown
from hdreprel.grids.results import Results, read_folders, read_results
from hdreprel.grids.statistics import improvement, interval

GRID = """
[grid]
agents = ["hdreprel", "dqn"]
seeds = [0, 1, 2]

[train]
eval_every = 500

[tasks.t1]
domain = "taxi"
task = "1"
steps = 2000
figure = "taxi"
panel = "task 1"
zero_shot = { passengers = [2, 3], episodes = 10 }

[tasks.t2]
from = "t1"
domain = "taxi"
task = "2"
steps = 2000
figure = "taxi"
panel = "task 2"
"""

SUCCESS: dict[str, list[float]] = {  # greedy success at steps 0, 500, ..., 2000
    "t1/hdreprel-s0": [0, 0.5, 1.0, 1.0, 1.0],  # >= 95% at 1K, area 0.75
    "t1/hdreprel-s1": [0, 0, 0.5, 0.95, 1.0],  # at 1.5K, area 0.4875
    "t1/hdreprel-s2": [0, 0, 0, 0, 0.9],  # never, area 0.1125
    "t1/dqn-s0": [0, 0, 0, 0, 0],
    "t1/dqn-s1": [0, 0, 0, 0, 0],
    "t1/dqn-s2": [0, 0, 0, 0, 0],  # trained with another lr: not counted
    "t2/hdreprel-s0": [1, 1, 1, 1, 1],
    "t2/hdreprel-s1": [1, 0.5, 1, 1, 1],
    "t2/hdreprel-s2": [1, 1, 1, 1, 1],
}  # t2/dqn-*: never run


def write_grid(
    tmp_path: Path,
    text: str,
    success: dict[str, list[float]],
    name: str = "grid",
    other_config: tuple[str, ...] = ("t1/dqn-s2",),
    no_zero_shot: tuple[str, ...] = (),
) -> Path:
    """A results folder of the grid ``text`` (its file ``name``.toml) holding the runs of
    ``success``, each with that greedy-success curve; those of ``other_config`` trained with
    another learning rate than the grid's, those of ``no_zero_shot`` finished before the grid
    asked for zero-shot evaluations (none recorded)."""
    (tmp_path / f"{name}.toml").write_text(text)
    grid = load_grid(tmp_path / f"{name}.toml")
    root = tmp_path / name
    grid.save(root / "grid.json")
    for run in grid.runs:
        if run.name not in success:
            continue
        folder = root / run.name
        folder.mkdir(parents=True)
        config = run.config
        if run.name in other_config:
            config = config.replace(lr=0.002)
        config.save(folder / "config.json")
        rows = ["step,episodes,eval_return,eval_success"]
        rows += [f"{500 * i},{i},{10 * s - 5},{s}" for i, s in enumerate(success[run.name])]
        (folder / "metrics.csv").write_text("\n".join(rows) + "\n")
        (folder / "summary.json").write_text(json.dumps({"step": 2000}))
        if run.name == "t1/hdreprel-s0":  # the greedy episode the grid records
            (folder / "episode.gif").write_bytes(b"GIF89a...")
            (folder / "episode.txt").write_text("step 1 ...\n")
        if run.task.name == "t1" and run.name not in no_zero_shot:
            ours = config.run.agent == "hdreprel"
            results: list[dict[str, object]] = [
                {"passengers": 2, "success_rate": 1.0 if ours else 0.0}
            ]
            results.append(
                {"passengers": 3, "success_rate": 0.9}
                if ours
                else {"passengers": 3, "error": "does not fit"}
            )
            (folder / "zero_shot.json").write_text(json.dumps({"results": results}))
    return root


@pytest.fixture(scope="module")
def grid_folder(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return write_grid(tmp_path_factory.mktemp("grid"), GRID, SUCCESS)


@pytest.fixture(scope="module")
def text(grid_folder: Path) -> str:
    return results_markdown(read_results(grid_folder))


def test_the_table_holds_each_task_and_agent(text: str) -> None:
    rows = {tuple(c.strip() for c in line.split("|")[1:3]): line for line in text.splitlines()
            if line.startswith("| t")}  # fmt: skip
    # Expected by hand. Three seeds: a stratified bootstrap resample draws each seed three
    # times with probability 1/27 = 3.7%, more than 2.5%, so the 95% percentile interval of the
    # mean runs from the smallest value to the largest; the point is the plain mean.
    final = (0.9667, 0.9, 1.0)  # [1.0, 1.0, 0.9]
    area = (0.45, 0.1125, 0.75)  # [0.75, 0.4875, 0.1125]
    first = (1500, 1000, 2000)  # [1000, 1500, 2000]: the seed that never gets there, at its budget
    for values, expected in (([1.0, 1.0, 0.9], final), ([0.75, 0.4875, 0.1125], area),
                             ([1000, 1500, 2000], first)):  # fmt: skip
        assert interval(values) == pytest.approx(expected, abs=1e-4)
    ours = rows[("t1", "HDRePReL")]
    assert "| 3 | 1K, 1.5K, never |" in ours
    assert "| ≥ 1.5K [1K, 2K] | 0.97 [0.90, 1.00] | 0.45 [0.11, 0.75] |" in ours
    assert "| t1 | DQN | 2 | never, never | ≥ 2K | 0.00 | 0.00 |" in text  # seed 2 left out
    assert "| t2 | DQN | 0 | - |" in text
    # HDRePReL's areas all beat the baseline's: P(improvement) = 1 in every resample
    assert improvement([0.75, 0.4875, 0.1125], [0.0, 0.0]) == (1.0, 1.0, 1.0)
    assert "| t1 | 1.00 | 3 vs 2 | HDRePReL ahead |" in text


def test_runs_of_another_config_or_unfinished_are_listed_not_counted(text: str) -> None:
    assert "- `t1/dqn-s2`: another config: lr 0.002 (the grid: 0.001)" in text
    assert "- not run yet: t2 dqn-s0, dqn-s1, dqn-s2" in text
    assert "8 of 12 runs are finished and counted" in text


def test_zero_shot_and_transfer_are_reported(text: str) -> None:
    assert "| HDRePReL | 3 | 1.00 | 0.90 |" in text
    assert "| DQN | 2 | 0.00 | cannot take them (its input has fewer slots) |" in text
    assert "- HDRePReL trained on t1, zero-shot on 3 passengers: 0.90 (3 seeds)." in text
    start = "HDRePReL +T starts at 1.00"
    assert f"- t2: {start}, area " in text and "(from scratch on" not in text.split(start)[1][:60]


def test_report_writes_the_figures_and_results(
    grid_folder: Path, tmp_path: Path, text: str
) -> None:
    docs = tmp_path / "docs"
    assert main(["report", str(grid_folder), "--out", str(docs)]) == 0
    figure = docs / "figures" / "taxi.png"
    assert figure.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and figure.stat().st_size > 10_000
    # the same runs, the same report, to the byte (the bootstrap is seeded), and the episode
    written = (docs / "results.md").read_text()
    assert written.startswith(text)
    assert written[len(text) :].count("![t1-hdreprel-s0](episodes/t1-hdreprel-s0.gif)") == 1
    assert (docs / "episodes" / "t1-hdreprel-s0.gif").read_bytes() == b"GIF89a..."
    assert (docs / "episodes" / "t1-hdreprel-s0.txt").read_text() == "step 1 ...\n"


def test_report_of_a_folder_without_a_grid(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(["report", str(tmp_path)]) == 2
    assert "holds no grid.json" in capsys.readouterr().err


def test_one_seed_of_either_agent_gives_no_verdict() -> None:
    from hdreprel.grids.report import _verdict

    pair = ("HDRePReL", "DQN")
    assert _verdict((1.0, 1.0, 1.0), 1, *pair) == "too few seeds to tell"
    assert _verdict((0.9, 0.6, 1.0), 5, *pair) == "HDRePReL ahead"
    assert _verdict((0.5, 0.2, 0.8), 5, *pair) == "no clear difference"
    assert _verdict((0.1, 0.0, 0.3), 5, *pair) == "DQN ahead"


def test_a_grid_of_one_agent_is_reported_without_a_comparison(tmp_path: Path) -> None:
    grid = GRID.replace('agents = ["hdreprel", "dqn"]', 'agents = ["hdreprel"]')
    success = {name: curve for name, curve in SUCCESS.items() if "hdreprel" in name}
    text = results_markdown(read_results(write_grid(tmp_path, grid, success)))
    assert "| t1 | HDRePReL | 3 | 1K, 1.5K, never |" in text
    assert "Probability of improvement" not in text and "not both agents" not in text
    assert "The grid runs HDRePReL only: Q1 and Q2, which compare two agents" in text


README = """# A project

Some prose that stays.

<!-- results of the grid grid: written by hdreprel report, do not edit -->
an old table
<!-- end of the results of the grid grid -->

More prose that stays.
"""


def test_report_writes_the_summary_table_between_the_readme_markers(
    grid_folder: Path, tmp_path: Path
) -> None:
    readme = tmp_path / "README.md"
    readme.write_text(README)
    docs = tmp_path / "docs"
    for _ in range(2):  # a second report replaces the first table, it does not add one
        assert main(["report", str(grid_folder), "--out", str(docs), "--readme", str(readme)]) == 0
    text = readme.read_text()
    assert text.startswith("# A project\n\nSome prose that stays.\n\n<!-- results of the grid")
    assert text.endswith("<!-- end of the results of the grid grid -->\n\nMore prose that stays.\n")
    assert "an old table" not in text and text.count("| t1 |") == 1
    assert "| task | seeds | HDRePReL | DQN | P(HDRePReL > DQN) |\n|---|---|---|---|---|\n" in text
    final = interval([1.0, 1.0, 0.9])
    assert (
        f"| t1 | 3 + 2 | {final[0]:.2f} [{final[1]:.2f}, {final[2]:.2f}]; ≥ 1.5K (1 never) "
        "| 0.00; ≥ 2K (2 never) | 1.00 |" in text
    )
    assert "| t2 | 3 + 0 | 1.00; 0K | - | - |" in text
    assert "8 of 12 runs of `" in text and "[docs/results.md](docs/results.md)" in text


def test_a_readme_without_the_markers_is_refused_and_left_as_it_was(
    grid_folder: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    readme = tmp_path / "README.md"
    readme.write_text("# A project\n")
    status = main(["report", str(grid_folder), "--out", str(tmp_path), "--readme", str(readme)])
    assert status == 2 and readme.read_text() == "# A project\n"
    err = capsys.readouterr().err
    assert str(readme) in err and "<!-- results of the grid grid: written by" in err


BASELINES = """
[grid]
agents = ["dqn", "slow"]
seeds = [0, 1, 2]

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
figure = "taxi"
panel = "task 1"
zero_shot = { passengers = [2, 3], episodes = 10 }

[tasks.t3]
domain = "taxi"
task = "2"
steps = 2000
figure = "taxi"
panel = "task 2"
"""
"""A second grid, as experiments/baselines.toml is to the paper's: t1 defined as GRID defines
it, so its DQN cell is GRID's; a variant; a task GRID lacks."""

BASELINE_SUCCESS: dict[str, list[float]] = {
    "t1/dqn-s2": [0, 0, 0.5, 1.0, 1.0],  # at 1.5K, area 0.5: the seed GRID's folder lacks
    "t1/slow-s0": [0, 1, 1, 1, 1],  # at 0.5K, area 0.875
    "t1/slow-s1": [0, 1, 1, 1, 1],
    "t1/slow-s2": [0, 1, 1, 1, 1],
    "t3/slow-s0": [0, 0, 1, 1, 1],  # at 1K, area 0.625
}  # t1/dqn-s0, s1: in GRID's folder; t3/dqn-*, t3/slow-s1, s2: never run


@pytest.fixture(scope="module")
def two_folders(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    tmp = tmp_path_factory.mktemp("two")
    paper = write_grid(tmp, GRID, SUCCESS, name="paper")
    baselines = write_grid(
        tmp, BASELINES, BASELINE_SUCCESS, name="baselines", other_config=(),
        no_zero_shot=("t1/slow-s2",),
    )  # fmt: skip
    return paper, baselines


@pytest.fixture(scope="module")
def merged(two_folders: tuple[Path, Path]) -> str:
    return results_markdown(read_folders(list(two_folders)))


def test_two_folders_are_one_report_each_cell_counted_once(
    two_folders: tuple[Path, Path], merged: str
) -> None:
    paper, baselines = two_folders
    rows = [line for line in merged.splitlines() if line.startswith(("| t1 ", "| t2 ", "| t3 "))]
    # the cells some grid names, in the order the folders name them; no (t2, slow), (t3, HDRePReL)
    assert [tuple(c.strip() for c in r.split("|")[1:3]) for r in rows[:7]] == [
        ("t1", "HDRePReL"), ("t1", "DQN"), ("t1", "HDRePReL, slow"),
        ("t2", "HDRePReL"), ("t2", "DQN"), ("t3", "DQN"), ("t3", "HDRePReL, slow"),
    ]  # fmt: skip
    # HDRePReL's t1 row as in the one-folder report; DQN's t1 seeds 0 and 1 from paper/ (flat
    # at 0, area 0) and seed 2 from baselines/ (paper/'s seed 2 is another config): firsts
    # [budget 2K, 2K, 1.5K], mean 1833 shown as 2K to the half thousand, CI from the smallest
    # to the largest (three seeds, see above); finals [0, 0, 1]; areas [0, 0, 0.5]
    assert "| t1 | HDRePReL | 3 | 1K, 1.5K, never | ≥ 1.5K [1K, 2K] | 0.97 [0.90, 1.00] |" in merged
    assert "| t1 | DQN | 3 | never, never, 1.5K | ≥ 2K [1.5K, 2K] | 0.33 [0.00, 1.00] " \
        "| 0.17 [0.00, 0.50] |" in merged  # fmt: skip
    assert "| t1 | HDRePReL, slow | 3 | 0.5K, 0.5K, 0.5K | 0.5K | 1.00 | 0.88 |" in merged
    assert "| t3 | HDRePReL, slow | 1 | 1K | 1K | 1.00 | 0.62 |" in merged
    assert "| t3 | DQN | 0 | - |" in merged
    # 8 of GRID's 12 runs, and baselines/' 5 of its 12, 3 of which share no name with GRID's
    # (t1/dqn-s0..2 are GRID's names too): 13 counted of 12 + 9 runs
    assert "13 of 21 runs are finished and counted" in merged
    assert f"| `{paper}` | paper | `{paper.parent / 'paper.toml'}` | 8 of 12 |" in merged
    assert f"| `{baselines}` | baselines | `{baselines.parent / 'baselines.toml'}` | 5 of 12 |" in (
        merged
    )
    # what is left out, per folder: never a run counted from the other folder
    assert f"Runs of `{paper}` not counted:\n\n- not run yet: t2 dqn-s0, dqn-s1, dqn-s2\n" in merged
    assert "another config" not in merged  # paper/'s t1/dqn-s2: counted from baselines/
    assert f"Runs of `{baselines}` not counted:\n\n- not run yet: t3 dqn-s0, dqn-s1, dqn-s2, " \
        "slow-s1, slow-s2\n" in merged  # fmt: skip
    assert "- `slow` (HDRePReL, slow): the HDRePReL agent (`hdreprel`) with lr = 0.0005" in merged


def test_two_folders_compare_every_pair_their_grids_name(merged: str) -> None:
    # paper/'s pair by default (HDRePReL, DQN), then baselines/' two. Areas: HDRePReL's t1
    # [0.75, 0.4875, 0.1125], DQN's [0, 0, 0.5], slow's [0.875] * 3. Of HDRePReL x DQN's 9
    # pairs, 0.75 beats all 3, 0.4875 and 0.1125 beat the two zeros: P = 7/9 = 0.78
    assert "| task | P(HDRePReL > DQN) on the area under the curve [95% CI] |" in merged
    (line,) = [x for x in merged.splitlines() if x.startswith("| t1 | 0.78 [")]
    low, high = map(float, line.split("[")[1].split("]")[0].split(", "))
    assert low <= 7 / 9 <= high and line.endswith("| 3 vs 3 | no clear difference |") is (
        low <= 0.5
    )
    # slow beats every HDRePReL and every DQN run, whatever the resample: 0 and 1 exactly
    assert "| task | P(HDRePReL > HDRePReL, slow) on the area under the curve" in merged
    assert "| t1 | 0.00 | 3 vs 3 | HDRePReL, slow ahead |" in merged
    assert "| task | P(HDRePReL, slow > DQN) on the area under the curve" in merged
    assert "| t1 | 1.00 | 3 vs 3 | HDRePReL, slow ahead |" in merged
    assert "for each pair of agents the grid files name" in merged
    assert "**Q1, sample efficiency** (the area under the greedy-success curve, HDRePReL, slow " \
        "against the DQN baseline):\n\n- t1: HDRePReL, slow ahead (P = 1.00); area 0.88 " \
        "against 0.17 [0.00, 0.50]" in merged  # fmt: skip
    # the ablation table of each task a variant runs on: t1 and t3, not t2
    ablation = merged.split("every agent side by side")[1]
    assert "t1:\n\n| agent | seeds | area under the success curve | first evaluation ≥ 95% " \
        "| final success |\n|---|---|---|---|---|\n" \
        "| HDRePReL | 3 | 0.45 [0.11, 0.75] | ≥ 1.5K [1K, 2K] | 0.97 [0.90, 1.00] |\n" \
        "| DQN | 3 | 0.17 [0.00, 0.50] | ≥ 2K [1.5K, 2K] | 0.33 [0.00, 1.00] |\n" \
        "| HDRePReL, slow | 3 | 0.88 | 0.5K | 1.00 |\n" in ablation  # fmt: skip
    assert "t3:\n\n| agent | seeds |" in ablation and "t2:\n" not in ablation
    assert "| DQN | 0 | - | - | - |\n| HDRePReL, slow | 1 | 0.62 | 1K | 1.00 |" in ablation
    # zero-shot: DQN's three seeds, two folders; slow's seed 2 finished without zero-shot
    # evaluations, so its means are over seeds 0 and 1, and say so
    assert "| DQN | 3 | 0.00 | cannot take them (its input has fewer slots) |" in merged
    assert "| HDRePReL, slow | 2 | 1.00 | 0.90 |" in merged
    assert "- HDRePReL, slow trained on t1, zero-shot on 3 passengers: 0.90 (2 seeds)." in merged


def test_zero_shot_without_transfer_tasks_has_its_own_heading(
    two_folders: tuple[Path, Path],
) -> None:
    _, baselines = two_folders  # t1 runs zero-shot, and no task starts from another
    text = results_markdown(read_results(baselines))
    heading = "**Q2, generalization** (zero-shot: a task's final networks on more objects"
    assert heading in text and "+T" not in text
    after = text.split(heading)[1]
    assert "- HDRePReL, slow trained on t1, zero-shot on 2 passengers: 1.00 (2 seeds)." in after


def test_a_cell_two_folders_hold_with_different_configs_counts_from_the_first(
    two_folders: tuple[Path, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    paper, _ = two_folders
    faster = GRID.split("[tasks.t2]")[0].replace('"hdreprel", "dqn"]', '"hdreprel"]')
    faster = faster.replace("eval_every = 500", "eval_every = 500\nlr = 0.0005")
    flat = {f"t1/hdreprel-s{i}": [1.0] * 5 for i in range(3)}  # all 1: would show if counted
    other = write_grid(tmp_path, faster, flat, name="faster")
    results = read_folders([paper, other])
    (conflict,) = results.conflicts
    assert (conflict.task, conflict.agent, conflict.kept, conflict.other) == (
        "t1", "hdreprel", paper, other,
    )  # fmt: skip
    assert conflict.differences == {"lr": (0.0005, 0.001)}
    text = results_markdown(results)
    assert "Cells that two folders hold with different configs" in text
    assert f"- t1/hdreprel: {other} holds it with another config than {paper}: lr 0.0005 " \
        f"(in {paper}: 0.001)" in text  # fmt: skip
    assert "| t1 | HDRePReL | 3 | 1K, 1.5K, never | ≥ 1.5K [1K, 2K] |" in text  # paper/'s
    assert f"| `{other}` | faster | `{other.parent / 'faster.toml'}` | 3 of 3 |" in text
    assert f"Runs of `{other}` not counted" not in text  # listed as the conflict instead
    # the command says so too, and the report is written
    docs = tmp_path / "docs"
    assert main(["report", str(paper), str(other), "--out", str(docs)]) == 0
    assert f"not counted: t1/hdreprel: {other} holds it" in capsys.readouterr().err
    assert (docs / "results.md").read_text().startswith(text)


def test_tasks_narrow_a_report_to_those_tasks_in_every_folder(
    two_folders: tuple[Path, Path], tmp_path: Path
) -> None:
    paper, baselines = two_folders
    docs = tmp_path / "docs"
    assert main(["report", str(paper), str(baselines), "--tasks", "t1,t3", "--out", str(docs)]) == 0
    text = (docs / "results.md").read_text()
    rows = [line for line in text.splitlines() if line.startswith(("| t1 ", "| t2 ", "| t3 "))]
    assert rows and not any(r.startswith("| t2 ") for r in rows)
    assert "Budgets: t1 2K, t3 2K." in text
    # paper/ on t1: HDRePReL's 3 seeds and DQN's seeds 0 and 1 (its seed 2 is another config)
    # of its 6 runs; baselines/ names t1 and t3 only; the 15 runs the two name on t1 and t3,
    # 10 counted (DQN's seed 2 from baselines/)
    assert f"| `{paper}` | paper | `{paper.parent / 'paper.toml'}` | 5 of 6 |" in text
    assert f"| `{baselines}` | baselines | `{baselines.parent / 'baselines.toml'}` | 5 of 12 |" in (
        text
    )
    assert "10 of 15 runs are finished and counted" in text
    assert "not run yet: t2" not in text
    # only the episodes of the tasks reported: t1's
    assert sorted(p.name for p in (docs / "episodes").iterdir()) == sorted(
        ["t1-hdreprel-s0.gif", "t1-hdreprel-s0.txt"]
    )
    only_t3 = tmp_path / "t3"
    assert main(["report", str(paper), str(baselines), "--tasks", "t3", "--out", str(only_t3)]) == 0
    assert not (only_t3 / "episodes").exists()
    # the same report into the first one's folder: t1's episodes go with t1's rows
    (docs / "episodes" / "notes.md").write_text("a user's file")
    assert main(["report", str(paper), str(baselines), "--tasks", "t3", "--out", str(docs)]) == 0
    assert [p.name for p in (docs / "episodes").iterdir()] == ["notes.md"]


def test_a_task_no_folder_has_is_refused_before_anything_is_written(
    two_folders: tuple[Path, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    paper, baselines = two_folders
    out = tmp_path / "docs"
    assert main(["report", str(paper), str(baselines), "--tasks", "t1,t9", "--out", str(out)]) == 2
    assert "--tasks: no task 't9' (the tasks: t1, t2, t3)" in capsys.readouterr().err
    assert not out.exists()


def test_a_folder_given_twice_is_refused(
    two_folders: tuple[Path, Path], capsys: pytest.CaptureFixture[str]
) -> None:
    paper, _ = two_folders
    assert main(["report", str(paper), str(paper / "." / "")]) == 2
    assert "is given twice" in capsys.readouterr().err


def test_a_figure_of_many_agents_gives_each_its_own_colour(
    two_folders: tuple[Path, Path], tmp_path: Path
) -> None:
    from hdreprel.grids.figures import AGENT_COLOURS, agent_colours, plot_figure

    agents = ["hdreprel", "dqn", "sb3-ppo", "sb3-dqn", "planner-only", "mine"]
    colours = agent_colours(agents)
    assert len(set(colours.values())) == 6 and colours["mine"] not in AGENT_COLOURS.values()
    assert (colours["hdreprel"], colours["dqn"]) == ("tab:blue", "tab:orange")
    assert agent_colours(["mine"])["mine"] == colours["mine"]  # the same in any report
    # three agents, and six (legend below the panels): a PNG each
    for name, results in (("three", read_folders(list(two_folders))), ("six", _six(tmp_path))):
        path = tmp_path / f"{name}.png"
        plot_figure(results, "taxi", path)
        assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and path.stat().st_size > 10_000
    six = _six(tmp_path)
    assert [six.label(a) for a in six.agents] == ["HDRePReL", "DQN", "v1", "v2", "v3", "v4"]


def test_many_agents_share_one_legend_below_the_figure(
    two_folders: tuple[Path, Path], tmp_path: Path
) -> None:
    import matplotlib.pyplot as plt

    from hdreprel.grids.figures import draw_figure

    # three agents: each panel's legend inside it, none below
    fig = draw_figure(read_folders(list(two_folders)), "taxi")
    assert not fig.legends and all(ax.get_legend() for ax in fig.axes[: len(fig.axes) // 2])
    plt.close(fig)
    # six: one legend below every panel, each line named once, no panel's own legend
    fig = draw_figure(_six(tmp_path), "taxi")
    (legend,) = fig.legends
    labels = [t.get_text() for t in legend.get_texts()]
    assert labels == [f"{n} (3 seeds)" for n in ("HDRePReL", "DQN", "v1", "v2", "v3", "v4")]
    assert not any(ax.get_legend() for ax in fig.axes)
    fig.canvas.draw()
    box = legend.get_window_extent()
    assert all(box.y1 <= ax.get_window_extent().y0 for ax in fig.axes)  # below the curves
    plt.close(fig)


def _six(tmp_path: Path) -> Results:
    """A grid of six agents, four of them variants of DQN, each with SUCCESS's t1 curves."""
    folder = tmp_path / "six"
    if not folder.exists():
        text = GRID.replace('agents = ["hdreprel", "dqn"]', 'agents = ["hdreprel", "dqn", '
                            '"v1", "v2", "v3", "v4"]')  # fmt: skip
        for i in range(1, 5):
            text += f'\n[agents.v{i}]\nagent = "dqn"\nlr = 0.000{i}\n'
        curves = {n.replace("hdreprel", a): c for n, c in SUCCESS.items() if n.startswith("t1/h")
                  for a in ("hdreprel", "dqn", "v1", "v2", "v3", "v4")}  # fmt: skip
        write_grid(tmp_path, text, curves, name="six", other_config=())
    return read_results(folder)


def test_runs_that_watched_their_dynamics_add_a_column_of_their_counts(tmp_path: Path) -> None:
    root = write_grid(tmp_path, GRID, SUCCESS)
    plain = results_markdown(read_results(root))
    assert "unexplained changes" not in plain  # runs from before the watch: the old table
    for name, count in (("t1/hdreprel-s0", 0), ("t1/hdreprel-s1", 4)):
        (root / name / "dynamics.json").write_text(json.dumps({"unexplained": count}))
    text = results_markdown(read_results(root))
    header = next(line for line in text.splitlines() if line.startswith("| task | agent |"))
    assert header.endswith("| unexplained changes, per seed |")
    ours = next(line for line in text.splitlines() if line.startswith("| t1 | HDRePReL |"))
    assert ours.endswith("| 0, 4, - |")  # seed 2 kept no record
    assert "| t2 | DQN | 0 | - | - | - | - | - |" in text


def test_lengths_are_reported_against_the_exact_shortest_episodes(tmp_path: Path) -> None:
    text = GRID.replace("[train]", "[report]\nlengths = true\n\n[train]")
    root = write_grid(tmp_path, text, SUCCESS)
    for name, length in (
        ("t1/hdreprel-s0", 30.0),
        ("t1/hdreprel-s1", 40.0),
        ("t1/hdreprel-s2", 50.0),
    ):
        metrics = root / name / "metrics.csv"
        rows = metrics.read_text().splitlines()
        rows = [rows[0] + ",eval_length"] + [f"{r},{length}" for r in rows[1:]]
        metrics.write_text("\n".join(rows) + "\n")
    from hdreprel.config import EVAL_SEED_BASE
    from hdreprel.grids.lengths import shortest_lengths

    floor = shortest_lengths("taxi", "1", tuple(EVAL_SEED_BASE + i for i in range(20)))
    assert all(isinstance(f, int) and 5 <= f <= 40 for f in floor)
    # one passenger: to its depot, pick, to its destination, drop; never shorter than the
    # two depots' distance plus the two actions, which the search found exactly
    report = results_markdown(read_results(root))
    assert "## Greedy episode length against the shortest" in report
    shortest = sum(floor) / len(floor)
    section = report.split("## Greedy episode length against the shortest")[1]
    row = next(line for line in section.splitlines() if line.startswith("| t1 | "))
    assert row.startswith(
        f"| t1 | {shortest:.1f} | HDRePReL | 3 | 0.97 [0.90, 1.00] | 40.0 [30.0, 50.0] "
    )
    assert row.endswith(f"| {40.0 / shortest:.2f} |")


def test_updates_are_reported_to_the_first_95_percent_and_over_the_run(tmp_path: Path) -> None:
    assert "## Updates" not in results_markdown(read_results(write_grid(tmp_path, GRID, SUCCESS)))
    text = GRID.replace("[train]", "[report]\nupdates = true\n\n[train]")
    root = write_grid(tmp_path, text, SUCCESS, name="on")
    for name, ratio in (("t1/hdreprel-s0", 0.5), ("t1/hdreprel-s1", 1.0), ("t1/hdreprel-s2", 0.25)):
        metrics = root / name / "metrics.csv"
        rows = metrics.read_text().splitlines()
        steps = [int(r.split(",")[0]) for r in rows[1:]]
        rows = [rows[0] + ",updates"] + [
            f"{r},{int(s * ratio)}" for r, s in zip(rows[1:], steps, strict=True)
        ]
        metrics.write_text("\n".join(rows) + "\n")
    report = results_markdown(read_results(root))
    table = report.split("## Updates")[1].strip().split("\n\n")[1].splitlines()
    (row,) = [line for line in table if line.startswith("| t1 | ")]
    # seed 0 reaches 95% at 1K after 500 updates, seed 1 at 1.5K after 1.5K, seed 2 never
    # (500 updates at its end): the mean is a lower bound, and so are the steps
    cells = [c.strip() for c in row.strip("|").split("|")]
    assert cells[:3] == ["t1", "HDRePReL", "3"]
    assert cells[3].startswith(f"{(0.5 + 1.0 + 0.25) / 3:.2f} [")
    assert cells[4].startswith("≥ 1.5K [") and cells[5].startswith("≥ 1K [")  # 1.5K, 833
    assert cells[6].startswith("1K [")  # (1000 + 2000 + 500) / 3
    assert not any(line.startswith("| t1 | DQN |") for line in table)
