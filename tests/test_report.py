"""The grid report on fixture run folders: the table's values, the runs it leaves out, the
figures."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from hdreprel.cli import main
from hdreprel.grids.grid import load_grid
from hdreprel.grids.report import results_markdown
from hdreprel.grids.results import read_results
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

SUCCESS = {  # greedy success at steps 0, 500, ..., 2000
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


def write_grid(tmp_path: Path, text: str, success: dict[str, list[float]]) -> Path:
    """A results folder of the grid ``text`` holding the runs of ``success``, each with
    that greedy-success curve."""
    (tmp_path / "grid.toml").write_text(text)
    grid = load_grid(tmp_path / "grid.toml")
    root = tmp_path / "results"
    grid.save(root / "grid.json")
    for run in grid.runs:
        if run.name not in success:
            continue
        folder = root / run.name
        folder.mkdir(parents=True)
        config = run.config
        if run.name == "t1/dqn-s2":
            config = config.replace(lr=0.002)
        config.save(folder / "config.json")
        rows = ["step,episodes,eval_return,eval_success"]
        rows += [f"{500 * i},{i},{10 * s - 5},{s}" for i, s in enumerate(success[run.name])]
        (folder / "metrics.csv").write_text("\n".join(rows) + "\n")
        (folder / "summary.json").write_text(json.dumps({"step": 2000}))
        if run.name == "t1/hdreprel-s0":  # the greedy episode the grid records
            (folder / "episode.gif").write_bytes(b"GIF89a...")
            (folder / "episode.txt").write_text("step 1 ...\n")
        if run.task.name == "t1":
            results = [{"passengers": 2, "success_rate": 1.0 if run.agent == "hdreprel" else 0.0}]
            results.append(
                {"passengers": 3, "success_rate": 0.9}
                if run.agent == "hdreprel"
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
    assert "- HDRePReL trained on t1, zero-shot on 3 passengers: 0.90." in text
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

    assert _verdict((1.0, 1.0, 1.0), seeds=1) == "too few seeds to tell"
    assert _verdict((0.9, 0.6, 1.0), seeds=5) == "HDRePReL ahead"
    assert _verdict((0.5, 0.2, 0.8), seeds=5) == "no clear difference"
    assert _verdict((0.1, 0.0, 0.3), seeds=5) == "the baseline ahead"


def test_a_grid_of_one_agent_is_reported_without_a_comparison(tmp_path: Path) -> None:
    grid = GRID.replace('agents = ["hdreprel", "dqn"]', 'agents = ["hdreprel"]')
    success = {name: curve for name, curve in SUCCESS.items() if "hdreprel" in name}
    text = results_markdown(read_results(write_grid(tmp_path, grid, success)))
    assert "| t1 | HDRePReL | 3 | 1K, 1.5K, never |" in text
    assert "Probability of improvement" not in text and "not both agents" not in text
    assert "The grid runs HDRePReL only: Q1 and Q2" in text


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
    final = interval([1.0, 1.0, 0.9])
    assert (
        f"| t1 | 3 + 2 | ≥ 1.5K (1 never) | {final[0]:.2f} [{final[1]:.2f}, {final[2]:.2f}] "
        "| ≥ 2K (2 never) | 0.00 | 1.00 |" in text
    )
    assert "| t2 | 3 + 0 | 0K | 1.00 | - | - | - |" in text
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
