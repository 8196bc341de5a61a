"""``hdreprel check``'s dynamics check on two fixture domains of their own, each with a
planted bug that a constructor argument switches on (tests/fixtures/):

- doors: three rooms, a red and a blue locked door, a key of each colour; walking into a
  door with its key unlocks it (``unlock(D)`` adds ``open(D)``, uses the key up). The bug
  (task ``open_both_bug``): unlocking one door opens the other too.
- kitchen: a tomato and an onion to put in the pot on the stove, the stove to light, and
  the pot boils by itself (an event/4). The bug (task ``make_soup_bug``): putting one
  ingredient in the pot tips the other off the counter into it.

The clean tasks must agree with their domain files (no false positive) with every operator
and event seen; the bug tasks must be named, in the check's line, with the fact that wrongly
changed, and make ``hdreprel check`` exit 3.
"""

from __future__ import annotations

from functools import cache
from pathlib import Path

import pytest

from hdreprel.cli import EXIT_DOMAIN, main
from hdreprel.envs.check import CheckReport, check_domain
from hdreprel.knowledge import load_domain

FIXTURES = Path(__file__).resolve().parent / "fixtures"
DOORS = FIXTURES / "doors" / "doors.pl"
KITCHEN = FIXTURES / "kitchen" / "kitchen.pl"

CLEAN_STEPS = 2000
BUG_STEPS = 300
"""The first half walks the planner's plans: both bugs show in seed 0's plan (step 8 of
doors, step 18 of the kitchen), so a few hundred steps catch them."""
CLI_STEPS = 600

CLEAN = {DOORS: ("open_red", "open_both"), KITCHEN: ("make_soup",)}
BUG = {DOORS: "open_both_bug", KITCHEN: "make_soup_bug"}
LIFTED = {
    DOORS: {"go_to/1", "pick/1", "unlock/1"},
    KITCHEN: {"go_to/1", "pick/1", "put/1", "cook/1", "boil/1"},
}


@cache
def checked(pl: Path, tasks: tuple[str, ...], steps: int) -> CheckReport:
    return check_domain(pl, tasks=list(tasks), steps=steps)


@pytest.mark.parametrize("pl", [DOORS, KITCHEN], ids=["doors", "kitchen"])
def test_the_clean_tasks_agree_and_every_operator_and_event_is_seen(pl: Path) -> None:
    report = checked(pl, CLEAN[pl], CLEAN_STEPS)
    assert report.lines() == []
    assert [t.task for t in report.tasks] == list(CLEAN[pl])
    for task in report.tasks:
        assert task.steps == CLEAN_STEPS
    for task in report.tasks:  # what a task leaves unchecked is among the file's names
        assert set(task.unchecked) <= LIFTED[pl], task.unchecked
    unseen = set.intersection(*(set(t.unchecked) for t in report.tasks))
    assert unseen == set(), f"never seen over the clean tasks: {sorted(unseen)}"


def test_the_kitchen_s_event_is_what_the_check_counts() -> None:
    """boil/1 is an event/4 of kitchen.pl, not an operator: a check that never counted events
    could not see it."""
    report = checked(KITCHEN, CLEAN[KITCHEN], CLEAN_STEPS)
    domain = load_domain(KITCHEN)
    assert "boil/1" in domain.events and "boil/1" not in domain.options
    assert "boil/1" not in report.tasks[0].unchecked


def dynamics_lines(report: CheckReport) -> list[str]:
    return [line for line in report.lines() if " dynamics: " in line]


def test_doors_bug_one_unlock_opens_both_doors() -> None:
    report = checked(DOORS, (BUG[DOORS],), BUG_STEPS)
    assert {d.what for d in report.disagreements} == {"dynamics"}, report.lines()
    lines = dynamics_lines(report)
    assert lines, report.lines()
    first = lines[0]
    assert first.startswith(f"{DOORS}: task open_both_bug, seed 0, step ")
    assert "open(blue_door) became true" in first
    assert "open(red_door) became true" not in first  # that one unlock(red_door) explains
    assert "while unlock(red_door) ran" in first
    assert "no applicable operator" in first
    assert (
        "adds open(blue_door) (unlock(blue_door) would, but its condition holding(blue_key) "
        "does not hold before the step)"
    ) in first
    assert "unlock(red_door) adds open(red_door) and deletes holding(red_key)" in first
    assert all("open(blue_door) became true" in line for line in lines)


def test_kitchen_bug_a_put_tips_the_other_ingredient_into_the_pot() -> None:
    report = checked(KITCHEN, (BUG[KITCHEN],), BUG_STEPS)
    assert {d.what for d in report.disagreements} == {"dynamics"}, report.lines()
    lines = dynamics_lines(report)
    assert lines, report.lines()
    first = lines[0]
    assert first.startswith(f"{KITCHEN}: task make_soup_bug, seed 0, step ")
    assert "while put(tomato) ran" in first
    assert "in_pot(onion) became true" in first
    assert "at(onion,cell(" in first and ") became false" in first
    assert "no applicable operator" in first
    assert (
        "adds in_pot(onion) (put(onion) would, but its condition holding(onion) does not "
        "hold before the step)"
    ) in first
    assert "deletes at(onion,cell(" in first
    assert "(pick(onion) would, but its condition \\+holding(_) does not hold" in first
    assert "put(tomato) adds in_pot(tomato) and deletes holding(tomato)" in first


@pytest.mark.parametrize("pl", [DOORS, KITCHEN], ids=["doors", "kitchen"])
def test_the_command_exits_3_on_the_bug_and_0_on_the_clean_task(
    pl: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    bug = main(["check", str(pl), "--task", BUG[pl], "--steps", str(CLI_STEPS)])
    err = capsys.readouterr().err
    assert bug == EXIT_DOMAIN, err
    changed = "open(blue_door) became true" if pl == DOORS else "in_pot(onion) became true"
    assert any(" dynamics: " in line and changed in line for line in err.splitlines()), err
    assert "Traceback" not in err
    clean = CLEAN[pl][-1]
    assert main(["check", str(pl), "--task", clean, "--steps", str(CLI_STEPS)]) == 0
    out = capsys.readouterr()
    assert "agrees" in out.out + out.err
