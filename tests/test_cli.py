"""The hdreprel command: plan and abstraction, text and JSON, and every bad input."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from hdreprel.cli import EXIT_BAD_INPUT, EXIT_DOMAIN, EXIT_NO_PLAN, main
from hdreprel.paths import domains_dir


def run(capsys: pytest.CaptureFixture[str], *argv: str) -> tuple[int, str, str]:
    status = main(list(argv))
    out, err = capsys.readouterr()
    return status, out, err


def test_plan_taxi_json(capsys: pytest.CaptureFixture[str]) -> None:
    status, out, _ = run(capsys, "plan", "taxi", "--passengers", "3", "--seed", "0", "--json")
    assert status == 0
    reply = json.loads(out)
    assert set(reply) == {"domain", "file", "task", "seed", "facts", "plan", "expansion", "seconds"}
    assert reply["domain"] == "taxi" and reply["task"] == "deliver_all" and reply["seed"] == 0
    assert [o["name"] for o in reply["plan"]] == ["pick", "drop"] * 3
    assert {o["args"][0] for o in reply["plan"]} == {"p1", "p2", "p3"}
    assert all(o["text"] == f"{o['name']}({o['args'][0]})" for o in reply["plan"])
    assert sum(f.startswith("dest(") for f in reply["facts"]) == 3
    # same seed, same facts and plan
    status, again, _ = run(capsys, "plan", "taxi", "--passengers", "3", "--seed", "0", "--json")
    assert json.loads(again)["facts"] == reply["facts"]


def test_plan_craftworld_text(capsys: pytest.CaptureFixture[str]) -> None:
    status, out, _ = run(capsys, "plan", "craftworld", "--task", "make_bread", "--seed", "0")
    assert status == 0
    assert "plan: go_to(axe) ; pick(axe) ; go_to(wheat)" in out


def test_plan_from_given_facts(capsys: pytest.CaptureFixture[str]) -> None:
    status, out, _ = run(capsys, "plan", "taxi", "--facts", "in_taxi(p2)", "dest(p2,b)", "--json")
    assert status == 0
    reply = json.loads(out)
    assert reply["seed"] is None and [o["text"] for o in reply["plan"]] == ["drop(p2)"]


def test_abstraction_json(capsys: pytest.CaptureFixture[str]) -> None:
    status, out, _ = run(capsys, "abstraction", "taxi", "drop(p1)", "--json")
    assert status == 0
    reply = json.loads(out)
    assert set(reply) == {
        "domain",
        "file",
        "option",
        "literals",
        "latent",
        "structured",
        "fired",
        "input",
        "not_in_input",
    }  # docs/json-output.md
    assert reply["not_in_input"] == []
    assert {lit["text"] for lit in reply["literals"]} == {
        "at_dest(p1)",
        "at(p1,_)",
        "dest(p1,_)",
        "in_taxi(p1)",
        "img:taxi_at(_)",
        "action",
    }
    assert reply["latent"] == ["img:taxi_at(_)"]
    assert sorted(reply["structured"]) == ["at(p1,_)", "dest(p1,_)", "in_taxi(p1)"]
    assert [f["id"] for f in reply["fired"]] == [1, 4, 5, 6]
    assert reply["fired"][1]["statement"] == "drop(A) : [at_dest(A)] -> reward"


def test_abstraction_craftworld_text(capsys: pytest.CaptureFixture[str]) -> None:
    status, out, _ = run(capsys, "abstraction", "craftworld", "go_to(axe)")
    assert status == 0
    assert "img:agent_at(_)" in out and "latent" in out and "statements used:" in out
    assert "structured input, role first: fields [9, 10, 11, 0, 1, 2," in out
    assert "then 15 argument marks, 1 for fields [9, 10, 11]" in out


GARDEN = Path(__file__).parent / "data" / "garden" / "garden.pl"
"""A domain of a user's own (tests/test_garden.py): fill has no argument, pour(P) one."""


def test_abstraction_input_of_an_option_without_argument(
    capsys: pytest.CaptureFixture[str],
) -> None:
    status, out, _ = run(capsys, "abstraction", str(GARDEN), "fill")
    assert status == 0
    assert out.endswith(
        "structured input: field [0]\n  then 1 argument mark, 0: fill has no argument\n"
    )
    _, out, _ = run(capsys, "abstraction", str(GARDEN), "pour(p1)")
    assert out.endswith("structured input, role first: fields [1, 3]\n")  # marks: none
    _, out, _ = run(capsys, "abstraction", "craftworld", "go_to(wheat)")
    assert "\n  then 15 argument marks, all 0: none of these fields is its argument's\n" in out


def test_abstraction_json_gives_the_input(capsys: pytest.CaptureFixture[str]) -> None:
    _, out, _ = run(capsys, "abstraction", "craftworld", "go_to(wheat)", "--json")
    given = json.loads(out)["input"]
    assert given["fields"][:3] == [21, 22, 23] and len(given["fields"]) == 18
    assert given["argument_marks"] == [0] * 15  # wheat is none of the other fields
    _, out, _ = run(capsys, "abstraction", "taxi", "drop(p2)", "--json")
    assert json.loads(out)["input"] == {"fields": [3, 5, 4], "argument_marks": []}


def test_abstraction_of_lifted_option(capsys: pytest.CaptureFixture[str]) -> None:
    status, out, _ = run(capsys, "abstraction", "taxi", "pick(P)", "--json")
    assert status == 0
    assert json.loads(out)["option"] == "pick(P1)"
    assert json.loads(out)["input"] is None  # a lifted option has no input of its own


@pytest.mark.parametrize(
    "argv, status, message",
    [
        (("abstraction", "taxi", "fly(p1)"), EXIT_BAD_INPUT, "fly/1 is not an option of taxi"),
        (("abstraction", "taxi", "drop(p1"), EXIT_BAD_INPUT, "does not parse"),
        (("plan", "taxi", "--task", "fly"), EXIT_BAD_INPUT, "'fly' is not a task of taxi"),
        (("plan", "chess"), EXIT_BAD_INPUT, "unknown domain 'chess'"),
        (("plan", "taxi", "--passengers", "0"), EXIT_BAD_INPUT, "--passengers must be at least 1"),
        (("plan", "taxi", "--facts", "at(p1,"), EXIT_BAD_INPUT, "does not parse"),
        (
            ("plan", "craftworld", "--task", "make_bread", "--facts", "at(wheat,cell(1,1))"),
            EXIT_NO_PLAN,
            "no plan for make_bread",
        ),
        (("plan", "/nonexistent/taxi.pl"), EXIT_BAD_INPUT, "does not exist"),
    ],
)
def test_bad_input(
    capsys: pytest.CaptureFixture[str], argv: tuple[str, ...], status: int, message: str
) -> None:
    got, out, err = run(capsys, *argv)
    assert got == status and message in err and out == ""


def test_broken_domain_file(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    text = (domains_dir() / "craftworld.pl").read_text()
    text = text.replace(":- module(craftworld, [])", ":- module(craftworld_cli_broken, [])")
    text = text.replace("holdable(axe).", "holdable(axe", 1)
    path = tmp_path / "broken.pl"
    path.write_text(text)
    status, _, err = run(capsys, "abstraction", str(path), "go_to(axe)")
    line = next(i for i, t in enumerate(text.splitlines(), 1) if t.startswith("holdable(axe"))
    assert status == EXIT_DOMAIN
    assert f"{path}:" in err and "Syntax error" in err
    assert any(f":{n}:" in err for n in (line, line + 1))


def test_a_statement_for_one_grounding_loads_with_a_warning(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    text = (domains_dir() / "office.pl").read_text()
    text = text.replace(":- module(office, []).", ":- module(office_cli_warned, []).")
    text = text.replace(
        "influence(pick(X) : [holding(X)] -> reward).",
        "influence(pick(X) : [holding(X)] -> reward).\n"
        "influence(go_to(office) : [holding(coffee), holding(mail)] -> reward).",
    )
    path = tmp_path / "office_cli_warned.pl"
    path.write_text(text)
    line = next(n for n, ln in enumerate(text.splitlines(), 1) if "go_to(office) :" in ln)
    warned = (
        f"hdreprel: {path}:{line}: warning: statement for go_to(office), some groundings of "
        "go_to/1 only: one network serves every grounding, its input from the lifted closure, "
        "so the network of go_to/1 will not see at(coffee,_), at(mail,_), holdable(coffee), "
        "holdable(mail), holding(coffee), holding(mail)"
    )
    facts = ("holding(coffee)", "at(office,cell(1,1))")
    status, out, err = run(capsys, "plan", str(path), "--facts", *facts)
    assert status == 0 and "plan: go_to(office)" in out and warned in err
    status, out, err = run(capsys, "abstraction", str(path), "go_to(office)")
    assert status == 0 and warned in err
    rows = {ln.split()[0]: ln for ln in out.splitlines() if ln.startswith("  ")}
    assert rows["holding(mail)"].endswith("structured  fields [1]  not in the network's input")
    assert rows["at(office,_)"].endswith("structured  fields [2]")
    assert rows["img:agent_at(_)"].endswith("latent")
    status, out, _ = run(capsys, "abstraction", str(path), "go_to(office)", "--json")
    reply = json.loads(out)
    assert reply["not_in_input"] == [
        "at(coffee,_)",
        "at(mail,_)",
        "holdable(coffee)",
        "holdable(mail)",
        "holding(coffee)",
        "holding(mail)",
    ]
    assert reply["input"] == {"fields": [2], "argument_marks": []}
    status, out, _ = run(capsys, "abstraction", str(path), "go_to(X)", "--json")
    assert json.loads(out)["not_in_input"] == []  # the lifted closure is the network's input


def test_a_grounding_no_operator_allows_is_not_counted(capsys: pytest.CaptureFixture[str]) -> None:
    # pick(office) would read fewer entries than pick(coffee), but the office is not pickable
    path = Path(__file__).parent / "prolog" / "office_pickable.pl"
    status, out, err = run(capsys, "abstraction", str(path), "pick(coffee)")
    assert status == 0 and err == ""
    assert "structured input, role first: fields [0, 5]" in out


def test_console_script_runs() -> None:
    exe = shutil.which("hdreprel", path=str(Path(sys.executable).parent))
    assert exe is not None
    done = subprocess.run(
        [exe, "abstraction", "taxi", "pick(p1)"],
        capture_output=True,
        text=True,
        timeout=60,
        stdin=subprocess.DEVNULL,
    )
    assert done.returncode == 0 and "in_taxi(p1)" in done.stdout


def test_a_domain_file_cannot_run_code_unless_trusted(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    flag = tmp_path / "pwned"
    text = (
        (domains_dir() / "taxi.pl")
        .read_text()
        .replace(":- module(taxi, []).", f":- module(taxi_shell, []).\n:- shell('touch {flag}').")
    )
    (tmp_path / "taxi_shell.pl").write_text(text)
    status, _, err = run(capsys, "plan", str(tmp_path / "taxi_shell.pl"), "--passengers", "2")
    assert (
        status == EXIT_DOMAIN and f"{tmp_path / 'taxi_shell.pl'}:2: error: directive shell(" in err
    )
    assert not flag.exists()
    facts = ["--facts", "at(p1,r)", "dest(p1,g)", "taxi_at(cell(3,2))"]
    status, out, _ = run(capsys, "plan", str(tmp_path / "taxi_shell.pl"), *facts, "--trust-domain")
    assert status == 0 and flag.exists() and "plan: pick(p1) ; drop(p1)" in out


def test_halt_in_a_condition_is_a_load_error_not_an_exit(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    text = (domains_dir() / "craftworld.pl").read_text()
    text = text.replace(":- module(craftworld, []).", ":- module(craft_halt, []).")
    text = text.replace("{T \\== axe}", "{halt}")
    (tmp_path / "craft_halt.pl").write_text(text)
    status, out, err = run(capsys, "plan", str(tmp_path / "craft_halt.pl"), "--json")
    line = next(n for n, ln in enumerate(text.splitlines(), 1) if "{halt}" in ln)
    assert status == EXIT_DOMAIN and out == ""
    assert f"craft_halt.pl:{line}: error: halt may not run in a domain file" in err


def test_unequal_slots_are_a_load_error(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    text = (domains_dir() / "craftworld.pl").read_text()
    text = text.replace(":- module(craftworld, []).", ":- module(craft_slots, []).")
    text = text.replace(
        "    between(1, Slots, _).",
        "    (Type == wheat -> between(1, 2, _) ; between(1, Slots, _)).",
    )
    (tmp_path / "craft_slots.pl").write_text(text)
    status, out, err = run(capsys, "plan", str(tmp_path / "craft_slots.pl"), "--task", "make_bread")
    lines = enumerate(text.splitlines(), 1)
    line = next(n for n, ln in lines if ln.startswith("observation_field"))
    assert status == EXIT_DOMAIN and out == ""
    assert (
        f"craft_slots.pl:{line}: error: observation_field/2 gives go_to(axe) 6 input entries and "
        "go_to(wheat) 4 (with 3 slots): one network serves every grounding of go_to/1" in err
    )


@pytest.mark.parametrize(
    ("argv", "says"),
    [
        (["abstraction", "taxi", "pick(p9)"], "pick(p9): at(p9,_), in_taxi(p9) are not in taxi's"),
        (["abstraction", "taxi", ""], "the option is empty"),
        (["abstraction", "taxi", "  "], "the option is empty"),
        (
            ["plan", "taxi", "--facts", "teleport(me)", "at(p1,r)", "dest(p1,g)"],
            "teleport(me): not in taxi's vocabulary",
        ),
    ],
)
def test_bad_queries_say_what_is_wrong(
    capsys: pytest.CaptureFixture[str], argv: list[str], says: str
) -> None:
    status, out, err = run(capsys, *argv)
    assert status == EXIT_BAD_INPUT and out == "" and says in err
    assert len(err.strip().splitlines()) == 1


def test_facts_outside_the_vocabulary_can_be_allowed(capsys: pytest.CaptureFixture[str]) -> None:
    facts = ["teleport(me)", "at(p7,r)", "dest(p7,g)", "taxi_at(cell(3,2))"]
    status, out, _ = run(capsys, "plan", "taxi", "--any-facts", "--facts", *facts)
    assert status == 0 and "plan: pick(p7) ; drop(p7)" in out


def test_plan_and_abstraction_load_no_torch() -> None:
    # a 2 ms query should not wait 2.5 s for torch to import
    code = (
        "import sys\n"
        "from hdreprel.cli import main\n"
        "assert main(['plan', 'taxi', '--passengers', '3']) == 0\n"
        "assert 'hdreprel.envs.craftworld' not in sys.modules, 'a plan of taxi made a craftworld'\n"
        "assert main(['abstraction', 'craftworld', 'go_to(axe)']) == 0\n"
        "assert 'torch' not in sys.modules, 'torch was imported'\n"
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
