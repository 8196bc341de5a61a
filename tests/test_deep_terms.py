"""Terms that cross the bridge to Prolog (issue 39): none nested deeper than 1,000 gets across,
either way, and what is refused is one line, never a crash; a character outside Unicode's
basic plane crosses whole; a domain of 10,000 tasks loads in one request's time.

The embedded engine has no C-stack guard (pyswip starts it with ``--nosignals``), so reading
or writing a term some 14,000 deep ended the process with SIGSEGV. Each deep case runs the
command in a process of its own: a crash there is a failing return code here, not a dead test
run."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from hdreprel.cli import EXIT_BAD_INPUT, EXIT_DOMAIN
from hdreprel.knowledge import DomainLoadError, Option, load_domain
from hdreprel.knowledge.engine import request_bytes
from hdreprel.knowledge.errors import MalformedFactError
from hdreprel.paths import domains_dir

TAXI_TASK = 'task(deliver_all, "Deliver every passenger to its destination").'
TAXI_METHOD = "method(deliver_all, all_delivered,"
TAXI_OPERATOR = "operator(pick(P),"
TAXI_TERMINATES = "terminates(pick(P), [in_taxi(P)])."


def nested(depth: int) -> str:
    """``f(f(...f(x)...))``, ``depth`` deep."""
    return "f(" * depth + "x" + ")" * depth


def taxi_variant(
    path: Path, module: str, tasks: str = "", methods: str = "", rules: str = ""
) -> Path:
    """domains/taxi.pl as module ``module``, with ``tasks`` after its task, ``methods`` before
    its methods, a ``wait(_)`` option that does nothing, and ``rules`` at the end."""
    text = (domains_dir() / "taxi.pl").read_text()
    for old, new in [
        (":- module(taxi, []).", f":- module({module}, [])."),
        (TAXI_TASK, TAXI_TASK + "\n" + tasks),
        (TAXI_METHOD, methods + "\n" + TAXI_METHOD),
        (TAXI_OPERATOR, "operator(wait(_), [], [], []).\n" + TAXI_OPERATOR),
        (TAXI_TERMINATES, "terminates(wait(_), []).\n" + TAXI_TERMINATES),
    ]:
        assert old in text, old
        text = text.replace(old, new, 1)
    path.write_text(text + "\n" + rules, encoding="utf-8")
    return path


@pytest.fixture(scope="module")
def deep_domain(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Taxi with tasks whose methods build a term 30,000 or 100,000 deep while planning:
    as an option's argument (wait_deep, wait_deeper), or inside an error (raise_deep)."""
    return taxi_variant(
        tmp_path_factory.mktemp("deep") / "deeptaxi.pl",
        "deeptaxi",
        tasks='task(wait_deep, "wait, 30,000 deep").\n'
        'task(wait_deeper, "wait, 100,000 deep").\n'
        'task(raise_deep, "raise an error 30,000 deep").\n',
        methods="method(wait_deep, nested, [{nested(30000, T)}], [wait(T)]).\n"
        "method(wait_deeper, nested, [{nested(100000, T)}], [wait(T)]).\n"
        "method(raise_deep, raise, [{nested(30000, T), atom_length(T, _)}], []).\n",
        rules="% nested(+N, -T): T is x wrapped in N f/1s.\n"
        "nested(0, x) :- !.\n"
        "nested(N, f(T)) :- N > 0, N1 is N - 1, nested(N1, T).\n",
    )


def run_alone(argv: list[str]) -> subprocess.CompletedProcess[str]:
    """``hdreprel argv`` in a process of its own."""
    return subprocess.run(
        [sys.executable, "-m", "hdreprel.cli", *argv],
        capture_output=True,
        text=True,
        timeout=120,
    )


def python_alone(script: str) -> subprocess.CompletedProcess[str]:
    """``script`` run by Python in a process of its own (on its stdin: a long term would
    not fit an argument)."""
    return subprocess.run(
        [sys.executable, "-"], input=script, capture_output=True, text=True, timeout=120
    )


def refused_line(result: subprocess.CompletedProcess[str], status: int) -> str:
    """The one line ``result`` printed on stderr, having exited with ``status`` (a negative
    code or 139 is the crash this guards against)."""
    assert result.returncode == status, (result.returncode, result.stderr[-2000:])
    lines = result.stderr.splitlines()
    assert len(lines) == 1 and lines[0].startswith("hdreprel: "), result.stderr[-2000:]
    assert len(lines[0]) < 400  # a line a person reads, not the 120,000-character request
    return lines[0]


DEEP = nested(40000)
COMMAS = "(" + ",".join(["a"] * 30000) + ")"  # 30,000 deep with one bracket: operators nest


@pytest.mark.parametrize(
    ("what", "argv"),
    [
        ("option", ["abstraction", "taxi", f"drop({DEEP})"]),
        ("fact", ["plan", "taxi", "--any-facts", "--facts", f"at(p1,{DEEP})"]),
        ("fact", ["plan", "taxi", "--any-facts", "--facts", f"at(p1,{COMMAS})"]),
    ],
    ids=["abstraction-option", "plan-fact", "plan-fact-operators"],
)
def test_a_deep_request_term_is_one_line(what: str, argv: list[str]) -> None:
    line = refused_line(run_alone(argv), EXIT_BAD_INPUT)
    assert line.startswith(f"hdreprel: {what} ")
    assert "nests deeper than 1,000 (brackets, arguments and operators)" in line


def test_a_deep_task_and_environment_facts_are_refused_alike() -> None:
    # the command checks --task against the domain's tasks itself; the library asks Prolog,
    # as it does with the facts an environment emits each step
    script = (
        "from hdreprel.knowledge import MalformedFactError, load_domain\n"
        "d = load_domain('taxi')\n"
        f"for facts, task in [(['at(p1,r)'], {DEEP!r}), (['at(p1,r)', {'at(p2,' + DEEP + ')'!r}],"
        " 'deliver_all')]:\n"
        "    try:\n"
        "        d.plan(facts, task)\n"
        "    except MalformedFactError as e:\n"
        "        print(e)\n"
        "try:\n"
        f"    d.terminated('pick(p1)', ['at(p1,r)', {'dest(p1,' + DEEP + ')'!r}])\n"
        "except MalformedFactError as e:\n"
        "    print(e)\n"
    )
    result = python_alone(script)
    assert result.returncode == 0, (result.returncode, result.stderr[-2000:])
    task, plan_fact, step_fact = result.stdout.splitlines()
    assert task.startswith('task "f(f(f(') and "nests deeper than 1,000" in task
    assert plan_fact.startswith('fact "at(p2,f(f(') and "nests deeper than 1,000" in plan_fact
    assert step_fact.startswith('fact "dest(p1,f(') and "nests deeper than 1,000" in step_fact


@pytest.mark.parametrize(
    ("task", "expected"),
    [
        ("wait_deep", "the option wait/1 of the reply nests deeper than 1,000"),
        ("wait_deeper", "the option wait/1 of the reply nests deeper than 1,000"),
        ("raise_deep", "an error (type_error/2) whose term nests deeper than 1,000"),
    ],
)
def test_a_term_a_rule_builds_deep_is_one_line(deep_domain: Path, task: str, expected: str) -> None:
    argv = ["plan", str(deep_domain), "--any-facts", "--facts", "at(p1,r)", "--task", task]
    line = refused_line(run_alone(argv), EXIT_DOMAIN)
    assert line.startswith("hdreprel: plan request on deeptaxi: ")
    assert expected in line and "a rule of the domain file builds a term that deep" in line


def test_a_deep_reply_of_plans_is_a_deep_term_error(deep_domain: Path) -> None:
    # plans writes each option's context (the facts naming its arguments) too
    script = (
        "from hdreprel.knowledge import DeepTermError, load_domain\n"
        f"d = load_domain({str(deep_domain)!r})\n"
        "try:\n"
        "    d.alternatives(['at(p1,r)'], 'wait_deeper', 3)\n"
        "except DeepTermError as e:\n"
        "    print(e)\n"
        "print(d.plan(['at(p1,r)', 'dest(p1,g)'], 'deliver_all'))\n"  # the engine goes on
    )
    result = python_alone(script)
    assert result.returncode == 0, (result.returncode, result.stderr[-2000:])
    error, plan = result.stdout.splitlines()
    assert error.startswith("plans request on deeptaxi: the option wait/1 of the reply")
    assert "pick" in plan and "drop" in plan


# --- characters outside the basic plane ------------------------------------------------------


def test_an_emoji_in_a_request_arrives_whole() -> None:
    result = run_alone(["abstraction", "taxi", "drop('🚕')"])
    line = refused_line(result, EXIT_BAD_INPUT)  # 🚕 is no passenger of taxi's
    assert "drop(🚕)" in line and "\\uD83D" not in line


def test_an_emoji_round_trips_through_a_plan(tmp_path: Path) -> None:
    file = taxi_variant(
        tmp_path / "emojitaxi.pl",
        "emojitaxi",
        tasks='task(wait_emoji, "wait for the 🚕").\n',
        methods="method(wait_emoji, taxi, [], [wait('🚕 taxi')]).\n",
    )
    domain = load_domain(file)
    assert domain.tasks["wait_emoji"] == "wait for the 🚕"
    assert domain.plan([], "wait_emoji") == (Option("wait", ("'🚕 taxi'",)),)
    # the request carries it to Prolog and back: a fact naming the passenger 🚕
    plan = domain.plan(["at('🚕',r)", "dest('🚕',g)"], "deliver_all")
    assert plan == (Option("pick", ("🚕",)), Option("drop", ("🚕",)))


def test_a_lone_surrogate_is_refused_before_prolog() -> None:
    with pytest.raises(MalformedFactError, match="half of a UTF-16 pair"):
        request_bytes({"op": "plan", "facts": ["at(p1,'\ud83d')"]})


# --- many tasks ---------------------------------------------------------------------------------

TASKS = 10_000


def test_ten_thousand_tasks_load_and_plan(tmp_path: Path) -> None:
    file = taxi_variant(
        tmp_path / "manytasks.pl",
        "manytasks",
        tasks="".join(f'task(t{i}, "task {i}").\n' for i in range(TASKS)),
        methods="".join(f"method(t{i}, via, [], [deliver_all]).\n" for i in range(TASKS)),
    )
    domain = load_domain(file)  # a QueryTimeoutError past the request limit (30 s)
    assert len(domain.tasks) == TASKS + 1
    plan = domain.plan(["at(p1,r)", "dest(p1,g)"], f"t{TASKS - 1}")
    assert plan == (Option("pick", ("p1",)), Option("drop", ("p1",)))


def test_ten_thousand_tasks_without_methods_are_all_named(tmp_path: Path) -> None:
    # each problem is named with its clause's variables; this read the file once per problem
    file = taxi_variant(
        tmp_path / "nomethods.pl",
        "nomethods",
        tasks="".join(f'task(t{i}, "task {i}").\n' for i in range(TASKS)),
    )
    with pytest.raises(DomainLoadError) as caught:
        load_domain(file)
    problems = caught.value.problems
    assert len(problems) == TASKS
    assert problems[-1].message == f"task t{TASKS - 1} has no method (method/4)"
