"""The knowledge meets the world: ``hdreprel check`` and every training run catch what an
environment does that the domain file's operators and events do not predict, and say what
they predicted there (prolog/dynamics.pl states the rule)."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import pytest
from test_check import copy_domain

from hdreprel.cli import EXIT_DOMAIN, main
from hdreprel.config import TrainConfig
from hdreprel.envs.check import EnvironmentMismatch, check_domain, preflight
from hdreprel.envs.dynamics import DynamicsMonitor
from hdreprel.knowledge import Option, load_domain
from hdreprel.runs.loop import train
from hdreprel.scaffold import write_domain

TAXI_BUG = """\
    def step(self, action):
        rider = self._riding
        obs, reward, terminated, truncated, info = super().step(action)
        if rider >= 0 and self._where[rider] == 5:  # a delivery: the bug delivers another too
            for p in range(len(self._where)):
                if 0 <= self._where[p] < 4:
                    self._where[p] = 5
                    self._undelivered -= 1
                    self._write_slot(p)
                    self._passenger_facts_changed()
                    break
            return self._observation(), reward, self._undelivered == 0, truncated, self._info()
        return obs, reward, terminated, truncated, info
"""
"""Taxi whose delivery of one passenger also delivers the next one waiting, wherever it is."""

OFFICE_BUG = """\
    def _deliver(self):
        if self._where[0] == -1 and self._where[1] >= 0:  # the mail too, wherever it lies
            self._where[1] = -2
            self._write_object(1)
        return super()._deliver()
"""
"""The office delivering the mail with the coffee, although the agent never carried it."""

LATE_TAXI_BUG = """\
    lived = 0

    def step(self, action):
        self.lived += 1
        out = super().step(action)
        if self.lived > 400 and int(action) < 4 and 0 <= self._where[0] < 3:
            self._where[0] += 1  # the bug: after 400 steps a move makes p1 hop to the next depot
            self._write_slot(0)
            self._passenger_facts_changed()
            return (self._observation(), *out[1:4], self._info())
        return out
"""
"""A taxi whose bug only shows after its 400th step: past the pre-flight check's 300."""


def variant(domain: str, base: str, folder: Path, body: str, name: str) -> Path:
    """A bundled domain whose environment is a subclass of ``base`` (``module:Class``) with
    the methods ``body``, in the module ``name`` (one name a process: Python imports it
    once) beside the copy of its files; its .pl file."""
    pl = copy_domain(domain, folder)
    module, cls = base.split(":")
    (folder / f"{name}.py").write_text(
        f"from {module} import {cls}\n\n\nclass Buggy({cls}):\n{body}"
    )
    toml = pl.with_suffix(".toml")
    text = toml.read_text()
    entry = f'entry_point = "{base}"'
    assert entry in text
    toml.write_text(
        text.replace(entry, f'entry_point = "{name}:Buggy"\npython_path = "."\nid = "t/{name}-v0"')
    )
    return pl


def check_lines(
    pl: Path, task: str, steps: int, capsys: pytest.CaptureFixture[str]
) -> tuple[int, list[str]]:
    status = main(["check", str(pl), "--task", task, "--steps", str(steps)])
    return status, capsys.readouterr().err.splitlines()


def test_a_delivery_that_delivers_another_passenger_is_named(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    pl = variant("taxi", "hdreprel.envs.taxi:HybridTaxiEnv", tmp_path, TAXI_BUG, "taxi_bug")
    status, lines = check_lines(pl, "2", 300, capsys)
    assert status == EXIT_DOMAIN
    dynamics = [line for line in lines if ": dynamics: " in line]
    assert len(dynamics) == 1, lines
    line = dynamics[0]
    assert line.startswith(f"{pl}: task 2, seed 0, step ")
    # p2, waiting elsewhere, left with p1's delivery: what the knowledge predicted instead
    assert ": dynamics: at(p2,g) became false, dest(p2,y) became false, action 5 (drop), " in line
    assert "while drop(p1) ran; no applicable operator or event deletes at(p2,g) (pick(p2) " in line
    assert "would, but its " in line
    assert "condition \\+in_taxi(_) does not hold before the step)" in line
    assert "; drop(p1) deletes in_taxi(p1), dest(p1,r) (and at " in line


def test_the_office_delivering_what_it_was_not_given(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    pl = variant("office", "hdreprel.envs.office:OfficeEnv", tmp_path, OFFICE_BUG, "office_bug")
    status, lines = check_lines(pl, "deliver_coffee", 300, capsys)
    assert status == EXIT_DOMAIN
    (line,) = [line for line in lines if ": dynamics: " in line]
    assert "delivered(mail) became true" in line
    assert "deliver(mail) would, but its condition holding(mail) does not hold" in line
    # the pre-flight check refuses it before anything is made
    with pytest.raises(EnvironmentMismatch, match="delivered\\(mail\\) became true"):
        preflight(pl, "deliver_coffee")


def test_the_scaffold_agrees_and_a_planted_pick_bug_is_caught(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    write_domain("keys", tmp_path / "clean")
    assert check_lines(tmp_path / "clean" / "keys.pl", "fetch_both", 400, capsys)[0] == 0
    write_domain("locks", tmp_path / "planted")  # another module name: Python imports once
    env = tmp_path / "planted" / "locks_env.py"
    text = env.read_text()
    pick = "                self._where[item] = None  # carried\n"
    assert pick in text
    env.write_text(
        text.replace(pick, pick + "                self._where.update(dict.fromkeys(ITEMS))\n")
    )
    pl = tmp_path / "planted" / "locks.pl"
    status, lines = check_lines(pl, "fetch_both", 400, capsys)
    assert status == EXIT_DOMAIN
    (line,) = [line for line in lines if ": dynamics: " in line]
    assert "no applicable operator or event adds holding(key) or deletes at(key,cell(" in line
    assert "(pick(key) would, but its condition agent_at(cell(" in line
    assert "; pick(gem) adds holding(gem) and deletes at(gem,cell(" in line


@pytest.mark.parametrize("domain", ["taxi", "office", "craftworld"])
def test_every_option_of_the_bundled_domains_is_checked(domain: str) -> None:
    report = check_domain(domain, steps=2000)
    assert report.disagreements == ()
    seen_somewhere = set.intersection(*(set(t.unchecked) for t in report.tasks))
    assert seen_somewhere <= {"break/1"} if domain == "craftworld" else not seen_somewhere


def test_the_monitor_asks_prolog_only_where_more_than_the_agent_moved() -> None:
    taxi = load_domain("taxi")
    monitor = DynamicsMonitor(taxi)
    before = frozenset({"taxi_at(cell(0,1))", "at(p1,r)", "dest(p1,g)"})
    after = frozenset({"taxi_at(cell(0,0))", "at(p1,r)", "dest(p1,g)"})
    assert monitor.observe(before, after, 2, 0, 1) is None
    assert not monitor.seen  # a move: no operator's effects
    boarded = frozenset({"taxi_at(cell(0,0))", "in_taxi(p1)", "dest(p1,g)"})
    assert monitor.observe(after, boarded, 4, 0, 2) is None
    assert monitor.seen == {"pick/1"} and monitor.unchecked() == ("drop/1",)


def _train_config(pl: Path, watch: bool) -> TrainConfig:
    return TrainConfig.for_domain(
        str(pl),
        task="1", steps=600, eval_every=300, eval_episodes=1,
        watch_dynamics=watch,
    )  # fmt: skip


def test_a_bug_past_the_preflight_check_is_recorded_in_the_run(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    pl = variant(
        "taxi", "hdreprel.envs.taxi:HybridTaxiEnv", tmp_path / "d", LATE_TAXI_BUG, "late_bug"
    )
    train(_train_config(pl, watch=True), tmp_path / "run", progress=False)
    warnings = [line for line in capsys.readouterr().err.splitlines() if "warning:" in line]
    assert len(warnings) == 1
    assert (
        "the environment did what the domain file does not predict at step 501: at(p1,y) "
        in (warnings[0])
    )
    report = json.loads((tmp_path / "run" / "dynamics.json").read_text())
    assert report["unexplained"] > 0
    kind = report["kinds"][0]
    assert {"pattern": "at(_,_)", "became": "true"} in kind["changes"]
    assert kind["first"]["step"] == 501 and kind["first"]["seed"] == 0
    assert kind["option"] == "pick/1" and kind["count"] == report["unexplained"] == 2
    with (tmp_path / "run" / "metrics.csv").open() as f:
        rows = list(csv.DictReader(f))
    assert [int(r["unexplained"]) for r in rows][:2] == [0, 0]
    assert int(rows[-1]["unexplained"]) == report["unexplained"]


def test_the_watch_turned_off_leaves_no_trace(tmp_path: Path) -> None:
    pl = variant(
        "taxi", "hdreprel.envs.taxi:HybridTaxiEnv", tmp_path / "d", LATE_TAXI_BUG, "late_bug_off"
    )
    train(_train_config(pl, watch=False), tmp_path / "run", progress=False)
    assert not (tmp_path / "run" / "dynamics.json").exists()
    header = (tmp_path / "run" / "metrics.csv").read_text().splitlines()[0]
    assert "unexplained" not in header


SEEDED_TAXI_BUG = """\
    def reset(self, *, seed=None, options=None):
        self.bugged = seed is not None and seed >= 5000
        return super().reset(seed=seed, options=options)

    def step(self, action):
        out = super().step(action)
        if getattr(self, "bugged", False):  # the bug: every passenger leaves at the first step
            self.bugged = False
            for p in range(len(self._where)):
                if self._where[p] != 5:
                    self._where[p] = 5
                    self._undelivered -= 1
                    self._write_slot(p)
            self._riding = -1
            self._passenger_facts_changed()
            return self._observation(), out[1], True, False, self._info()
        return out
"""
"""A taxi whose episodes of seed 5000 and on end at their first step, every passenger gone."""


def test_explain_marks_the_unexplained_step_and_the_options_never_run(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    pl = variant("taxi", "hdreprel.envs.taxi:HybridTaxiEnv", tmp_path / "d", SEEDED_TAXI_BUG,
                 "seeded_bug")  # fmt: skip
    config = TrainConfig.for_domain(str(pl), task="2", steps=200, eval_every=200, eval_episodes=1)
    train(config, tmp_path / "run", progress=False)  # its checks never reset on seed 5000
    assert json.loads((tmp_path / "run" / "dynamics.json").read_text())["unexplained"] == 0
    assert main(["explain", str(tmp_path / "run"), "--seed", "5000"]) == 0
    text = capsys.readouterr().out
    (line,) = [line for line in text.splitlines() if line.startswith("UNEXPLAINED")]
    assert "at(p1," in line and "became false" in line and "no applicable operator" in line
    assert "the task is done after 1 step: return" in text
    assert "the task ended with 3 planned options never run: drop(p1) ; pick(p2) ; drop(p2)" in (
        text
    )


def test_an_option_whose_beta_holds_without_its_effects_is_named() -> None:
    taxi = load_domain("taxi")
    monitor = DynamicsMonitor(taxi)
    start = frozenset({"in_taxi(p1)", "dest(p1,g)", "taxi_at(cell(0,0))"})
    left = frozenset({"dest(p1,g)", "taxi_at(cell(0,7))"})  # p1 gone, its destination kept
    surprise = monitor.option_ended(Option("drop", ("p1",)), start, left, 5, 3, 12)
    assert surprise is not None and surprise.unmet == ("deletes dest(p1,g)",)
    assert surprise.what == "effects"
    assert surprise.message(("up", "down", "left", "right", "pick", "drop")) == (
        "beta(drop(p1)) holds after action 5 (drop), but not its operator's effects: deletes "
        "dest(p1,g) (the planner assumes every effect of an option holds where it ends)"
    )
    done = frozenset({"taxi_at(cell(0,7))"})
    assert monitor.option_ended(Option("drop", ("p1",)), start, done, 5, 3, 14) is None
    assert "drop/1" in monitor.seen and monitor.surprises == 1
