"""The Python bridge to the Prolog knowledge layer: plans, closures, layouts, and bad input."""

from __future__ import annotations

import resource
import shutil
import subprocess
import threading
from itertools import count
from pathlib import Path

import numpy as np
import pytest

from hdreprel.knowledge import (
    DEFAULT_QUERY_LIMIT,
    Domain,
    DomainLoadError,
    DomainReplacedError,
    DomainWarning,
    MalformedFactError,
    NoPlanError,
    Option,
    PlanTimeoutError,
    PrologError,
    QueryTimeoutError,
    UnknownOptionError,
    UnknownTaskError,
    load_domain,
    set_query_time_limit,
)
from hdreprel.paths import domains_dir, prolog_dir

_module_ids = count()


@pytest.fixture
def taxi() -> Domain:
    return load_domain("taxi")


@pytest.fixture
def craft() -> Domain:
    return load_domain("craftworld")


def passengers(n: int) -> list[str]:
    depots = "rgyb"
    facts = []
    for i in range(1, n + 1):
        facts += [f"at(p{i},{depots[i % 4]})", f"dest(p{i},{depots[(i + 1) % 4]})"]
    return [*facts, "taxi_at(cell(3,3))"]


def domain_copy(tmp_path: Path, name: str, edit: tuple[str, str] | None = None) -> Path:
    """A copy of a bundled domain file under a fresh module name, optionally edited."""
    text = (domains_dir() / f"{name}.pl").read_text()
    module = f"{name}_copy{next(_module_ids)}"
    text = text.replace(f":- module({name}, [])", f":- module({module}, [])", 1)
    if edit is not None:
        assert edit[0] in text, edit[0]
        text = text.replace(edit[0], edit[1], 1)
    path = tmp_path / f"{module}.pl"
    path.write_text(text)
    return path


# --- planning ---------------------------------------------------------------------------------


@pytest.mark.parametrize("n", [1, 3, 10])
def test_same_methods_plan_for_any_number_of_passengers(taxi: Domain, n: int) -> None:
    plan = taxi.plan(passengers(n), "deliver_all")
    # each passenger picked and then dropped at once, every passenger once
    assert [o.name for o in plan] == ["pick", "drop"] * n
    assert all(plan[i].args == plan[i + 1].args for i in range(0, 2 * n, 2))
    assert {o.args[0] for o in plan} == {f"p{i}" for i in range(1, n + 1)}


def test_plan_is_typed(taxi: Domain) -> None:
    plan = taxi.plan(passengers(1), "deliver_all")
    assert plan == (Option("pick", ("p1",)), Option("drop", ("p1",)))
    assert [str(o) for o in plan] == ["pick(p1)", "drop(p1)"]
    assert plan[0].lifted == "pick/1"


def test_replan_after_wrong_boarding(taxi: Domain) -> None:
    # the taxi boarded p2 while the plan said pick(p1): planning again from the facts repairs it
    facts = ["at(p1,r)", "dest(p1,g)", "in_taxi(p2)", "dest(p2,b)"]
    assert [str(o) for o in taxi.plan(facts, "deliver_all")] == ["drop(p2)", "pick(p1)", "drop(p1)"]


def test_state_is_not_kept_between_calls(taxi: Domain) -> None:
    first = taxi.plan(passengers(3), "deliver_all")
    assert taxi.plan(passengers(1), "deliver_all") == first[:2]
    assert taxi.plan(passengers(3), "deliver_all") == first


def test_explained_plan(taxi: Domain) -> None:
    result = taxi.solve(passengers(1), "deliver_all", explain=True)
    assert result.expansion[0] == "method(deliver_all,serve_next)"
    assert result.seconds >= 0


@pytest.mark.parametrize("task", ["make_bread", "build_house", "break_rock"])
def test_craftworld_tasks(craft: Domain, task: str) -> None:
    facts = [
        "agent_at(cell(0,0))",
        "at(axe,cell(1,1))",
        "at(hammer,cell(2,2))",
        "at(wheat,cell(3,3))",
        "at(wood,cell(4,4))",
        "at(rock,cell(5,5))",
    ]
    tool = "axe" if task == "make_bread" else "hammer"
    target = {"make_bread": "wheat", "build_house": "wood", "break_rock": "rock"}[task]
    assert [str(o) for o in craft.plan(facts, task)] == [
        f"go_to({tool})",
        f"pick({tool})",
        f"go_to({target})",
    ]


def test_unreachable_goal_is_no_plan(craft: Domain) -> None:
    with pytest.raises(NoPlanError, match="no plan for make_bread"):
        craft.plan(["at(wheat,cell(3,3))"], "make_bread")


def test_planning_is_time_bounded(tmp_path: Path) -> None:
    # a method whose condition has infinitely many solutions, none leading to a plan
    path = domain_copy(
        tmp_path,
        "taxi",
        (
            "method(deliver_all, all_delivered,",
            "method(deliver_all, stuck, [{between(1, inf, _)}, {fail}], []).\n"
            "method(deliver_all, all_delivered,",
        ),
    )
    domain = load_domain(path)
    with pytest.raises(PlanTimeoutError, match=r"within 0\.2 s"):
        domain.plan([*passengers(1), "in_taxi(p9)"], "deliver_all", time_limit=0.2)


def test_unknown_task(taxi: Domain) -> None:
    with pytest.raises(UnknownTaskError, match="fly is not a task of taxi"):
        taxi.plan([], "fly")


@pytest.mark.parametrize(
    "fact, why",
    [
        ("at(p1,", "does not parse"),
        ("at(p1,X)", "not ground"),
        ("42", "not a callable"),
    ],
)
def test_malformed_state(taxi: Domain, fact: str, why: str) -> None:
    with pytest.raises(MalformedFactError, match=why):
        taxi.plan(["dest(p1,g)", fact], "deliver_all")


def test_bad_time_limit(taxi: Domain) -> None:
    with pytest.raises(ValueError, match="time_limit"):
        taxi.plan([], "deliver_all", time_limit=0)


# --- termination --------------------------------------------------------------------------------


def test_termination(taxi: Domain, craft: Domain) -> None:
    assert taxi.terminated("pick(p1)", ["in_taxi(p1)", "dest(p1,g)"])
    assert not taxi.terminated("pick(p1)", ["in_taxi(p2)", "at(p1,r)"])
    assert taxi.terminated(Option("drop", ("p1",)), ["at(p2,r)"])
    assert not taxi.terminated("drop(p1)", ["in_taxi(p1)"])
    assert craft.terminated("go_to(axe)", ["agent_at(cell(1,1))", "at(axe,cell(1,1))"])
    assert not craft.terminated("go_to(axe)", ["agent_at(cell(1,2))", "at(axe,cell(1,1))"])


def test_unknown_option(taxi: Domain) -> None:
    with pytest.raises(
        UnknownOptionError,
        match=r"fly/1 is not an option of taxi \(options: "
        r"pick/1, drop/1\)",
    ):
        taxi.terminated("fly(p1)", [])
    with pytest.raises(UnknownOptionError):
        taxi.closure("fly(p1)")


# --- closures -------------------------------------------------------------------------------------


def test_taxi_closures_are_the_papers(taxi: Domain) -> None:
    assert taxi.closure("pick(p1)").texts == {"in_taxi(p1)", "at(p1,_)", "img:taxi_at(_)", "action"}
    drop = taxi.closure("drop(p1)")
    assert drop.texts == {
        "at_dest(p1)",
        "at(p1,_)",
        "dest(p1,_)",
        "in_taxi(p1)",
        "img:taxi_at(_)",
        "action",
    }
    assert not any("p2" in t for t in drop.texts)
    assert [lit.text for lit in drop.latent] == ["img:taxi_at(_)"]
    assert {lit.text for lit in drop.structured} == {"at(p1,_)", "dest(p1,_)", "in_taxi(p1)"}
    assert drop.fired == (1, 4, 5, 6)


def test_craftworld_closures_follow_eq3_narrowed_by_types(craft: Domain) -> None:
    go_to = craft.closure("go_to(axe)")
    # holdable/1 is static: Y of statements 1 and 2 is each holdable type, never any object
    assert go_to.texts == {
        "action",
        "at(axe,_)",
        "at(hammer,_)",
        "at(rock,_)",
        "at(tree,_)",
        "at(wood,_)",
        "holdable(axe)",
        "holdable(hammer)",
        "holdable(wood)",
        "holding(axe)",
        "holding(hammer)",
        "holding(wood)",
        "img:agent_at(_)",
    }
    assert go_to.fired == (1, 2, 3, 4, 6, 7, 9)
    assert craft.closure("pick(axe)").texts == {"at(axe,_)", "holdable(axe)", "holding(axe)"}


def test_lifted_closure(taxi: Domain) -> None:
    lifted = taxi.lifted_closure("drop", 1)
    assert lifted.option == "drop(P1)"
    assert lifted.texts == {
        "action",
        "at(P1,_)",
        "at_dest(P1)",
        "dest(P1,_)",
        "img:taxi_at(_)",
        "in_taxi(P1)",
    }
    assert taxi.closure("drop(P)").texts == lifted.texts


def test_closures_are_cached(taxi: Domain) -> None:
    assert taxi.closure("drop(p1)") is taxi.closure("drop(p1)")


def test_statements_read_back(taxi: Domain) -> None:
    statements = taxi.statements()
    assert len(statements) == 6
    assert str(statements[1]) == (
        "pick(A) : [action, in_taxi(A), at(A,B), img:taxi_at(C)] +1> in_taxi(A)"
    )


# --- observation layout ---------------------------------------------------------------------------


def test_taxi_layout_roundtrip(taxi: Domain) -> None:
    layout = taxi.layout()
    assert layout.size == 27
    facts = {"at(p1,r)", "dest(p1,g)", "in_taxi(p2)", "dest(p2,b)"}
    v = layout.encode(facts)
    assert v[0] == 1 and v[6] == 1 and v[9 + 4] == 1 and v[9 + 5 + 3] == 1
    assert v.sum() == 4
    assert layout.decode(v) == facts
    assert taxi.layout(10).size == 90


def test_craftworld_layout_roundtrip(craft: Domain) -> None:
    layout = craft.layout()
    assert layout.size == 48
    facts = {"at(rock,cell(0,9))", "at(rock,cell(2,2))", "holding(hammer)", "at(wheat,cell(9,0))"}
    v = layout.encode(facts)
    np.testing.assert_allclose(v[0:4], [0.1, 1.0, 0.3, 0.3])
    np.testing.assert_allclose(v[6:8], [-1, -1])
    assert layout.decode(v) == facts


def test_fields_come_as_structure_not_as_text_to_slice(taxi: Domain, craft: Domain) -> None:
    rock = craft.layout().fields[0]
    assert (rock.codec, rock.cell, rock.held, rock.scale) == (
        "cell",
        ("at(rock,", ")"),
        "holding(rock)",
        10,
    )
    assert rock.template == "at(rock,_)" and rock.cell_fact(2, 3) == "at(rock,cell(2,3))"
    assert rock.cell_of("at(rock,cell(2,3))") == (2, 3)
    assert rock.cell_of("at(rocks,cell(2,3))") is None and rock.cell_of("at(rock,here)") is None
    at_p1 = taxi.layout().fields[0]
    assert at_p1.codec == "one_hot" and at_p1.entries[0] == "at(p1,r)"
    assert at_p1.template == "at(p1,_)"
    assert taxi.layout().fields[1].template == "in_taxi(p1)"


def test_drop_inputs_align_across_passengers(taxi: Domain) -> None:
    layout = taxi.layout()
    e1 = layout.entries(taxi.input_fields("drop(p1)"))
    e3 = layout.entries(taxi.input_fields("drop(p3)"))
    assert len(e1) == len(e3) == 9
    np.testing.assert_array_equal(e3, e1 + 18)
    assert set(e1) == set(range(9))


# --- broken domain files ------------------------------------------------------------------------


def test_syntax_error_names_file_and_line(tmp_path: Path) -> None:
    path = domain_copy(tmp_path, "taxi", ("task(deliver_all,", "task(deliver_all ("))
    with pytest.raises(DomainLoadError) as err:
        load_domain(path)
    problem = err.value.problems[0]
    assert problem.file == str(path) and problem.line > 0 and problem.kind == "error"
    assert "Syntax error" in problem.message
    assert f"{path}:{problem.line}" in str(err.value)


def test_undefined_predicate_names_line(tmp_path: Path) -> None:
    path = domain_copy(tmp_path, "taxi", ("depots([r, g, y, b]).", "depots(L) :- depot_list(L)."))
    with pytest.raises(DomainLoadError, match=r"undefined predicate .*depot_list/1") as err:
        load_domain(path)
    line = next(i for i, t in enumerate(path.read_text().splitlines(), 1) if "depot_list" in t)
    assert err.value.problems[0].line == line


def test_singleton_variable_is_reported(tmp_path: Path) -> None:
    path = domain_copy(
        tmp_path,
        "taxi",
        ("terminates(pick(P), [in_taxi(P)]).", "terminates(pick(P), [in_taxi(Q)])."),
    )
    with pytest.raises(DomainLoadError, match="Singleton") as err:
        load_domain(path)
    # a singleton is a bug: an error, which the message says
    assert [p.kind for p in err.value.problems] == ["error"]
    assert ": error: Singleton variables: [P,Q]" in str(err.value)
    assert "warning" not in str(err.value)


def test_a_singleton_and_a_knowledge_problem_come_in_one_report(tmp_path: Path) -> None:
    # a singleton only warns the compiler, so the file loaded whole and is checked as well
    path = domain_copy(
        tmp_path,
        "taxi",
        ("terminates(pick(P), [in_taxi(P)]).", "terminates(pick(P), [in_taxi(Q)])."),
    )
    text = path.read_text().replace(
        "[in_taxi(P)], [drop(P), deliver_all]", "[in_txi(P)], [drop(P), deliver_all]", 1
    )
    path.write_text(text)
    with pytest.raises(DomainLoadError) as err:
        load_domain(path)
    messages = [p.message for p in err.value.problems]
    assert len(messages) == 2 and messages[0].startswith("Singleton variables: [P,Q]")
    assert "condition in_txi(P) is not a fact of the domain" in messages[1]


def test_messages_name_variables_as_the_file_does(tmp_path: Path) -> None:
    edit = ("[in_taxi(P)], [drop(P), deliver_all]", "[in_txi(P)], [drop(P), deliver_all]")
    path = domain_copy(tmp_path, "taxi", edit)
    with pytest.raises(DomainLoadError, match=r"condition in_txi\(P\) is not a fact"):
        load_domain(path)


# --- load warnings: the file loads, and its user is told -----------------------------------------

ONE_GROUNDING = (
    "influence(pick(X) : [holding(X)] -> reward).",
    "influence(pick(X) : [holding(X)] -> reward).\n"
    "influence(go_to(office) : [holding(coffee), holding(mail)] -> reward).",
)


def test_a_statement_for_one_grounding_is_a_warning_not_an_error(tmp_path: Path) -> None:
    path = domain_copy(tmp_path, "office", ONE_GROUNDING)
    line = next(n for n, t in enumerate(path.read_text().splitlines(), 1) if "go_to(office) :" in t)
    with pytest.warns(DomainWarning, match="statement for go_to\\(office\\)") as caught:
        office = load_domain(path)
    [problem] = office.warnings
    assert (problem.kind, problem.file, problem.line) == ("warning", str(path), line)
    assert "the network of go_to/1 will not see at(coffee,_), at(mail,_)" in problem.message
    assert [w.message.problem for w in caught.list if isinstance(w.message, DomainWarning)] == [
        problem
    ]
    # the domain is used as any other
    plan = office.plan(["at(mail,cell(1,1))", "at(office,cell(2,2))"], "deliver_mail")
    assert [str(o) for o in plan] == ["go_to(mail)", "pick(mail)", "go_to(office)"]
    # the literals the statement brings into go_to(office)'s closure, which no network reads
    assert office.outside_input("go_to(office)") == (
        "at(coffee,_)",
        "at(mail,_)",
        "holdable(coffee)",
        "holdable(mail)",
        "holding(coffee)",
        "holding(mail)",
    )
    assert office.outside_input("go_to(coffee)") == ()
    assert office.outside_input("go_to(X)") == ()  # the lifted closure is the network's


def test_an_error_is_raised_with_the_warnings_after_it(tmp_path: Path) -> None:
    path = domain_copy(tmp_path, "office", ONE_GROUNDING)
    text = path.read_text().replace("terminates(pick(X), [holding(X)]).", "")
    path.write_text(text)
    with pytest.raises(DomainLoadError) as err:
        load_domain(path)
    assert [p.kind for p in err.value.problems] == ["error", "warning"]


def test_groundings_no_operator_allows_need_no_input() -> None:
    # pick(office) would read fewer entries than pick(coffee), but only the coffee and the mail
    # are pickable (tests/prolog/office_pickable.pl)
    domain = load_domain(Path(__file__).parent / "prolog" / "office_pickable.pl")
    assert domain.warnings == ()
    assert len(domain.input_fields("pick(coffee)")) == len(domain.input_fields("pick(mail)")) == 2


@pytest.mark.parametrize(
    "edit, message",
    [
        (
            ("[in_taxi(P)], [drop(P), deliver_all]", "[in_txi(P)], [drop(P), deliver_all]"),
            "condition in_txi",
        ),
        (("img:taxi_at(X)] +1>", "img:taxi_pos(X)] +1>"), "latent literal img:taxi_pos"),
        (("terminates(pick(P), [in_taxi(P)]).", ""), "option pick"),
        (
            ("latent_field(cell(L, taxi_at(L), 8)).", "latent_field(cell(L, taxi_pos(L), 8))."),
            "latent_field/1 reads taxi_pos",
        ),
        (
            ("latent_field(cell(L, taxi_at(L), 8)).", "latent_field(cell(L, taxi_at(L), 0))."),
            r"latent_field\(.*\) is none of cell\(Var, Template, Scale\) \(Var once in "
            r"Template, Scale a positive integer\), flag\(Fact\)",
        ),
        (
            ("latent_field(cell(L, taxi_at(L), 8)).", "latent_field(flag(taxi_at(_)))."),
            r"latent_field\(flag\(taxi_at\(_\)\)\) is none of .* flag\(Fact\) \(Fact ground\)",
        ),
        (
            ("influence(pick(P) : [in_taxi(P)] -> reward).", "influence(pick(_) -> reward)."),
            "is not a D-FOCI statement",
        ),
    ],
)
def test_inconsistent_knowledge_is_reported(
    tmp_path: Path, edit: tuple[str, str], message: str
) -> None:
    path = domain_copy(tmp_path, "taxi", edit)
    with pytest.raises(DomainLoadError, match=message):
        load_domain(path)


def test_edited_copy_replaces_the_domain(tmp_path: Path) -> None:
    original = load_domain("taxi")
    text = (domains_dir() / "taxi.pl").read_text()
    # serve the last waiting passenger first: the methods' order is the user's to change
    text = text.replace(
        "[\\+ in_taxi(_), at(P, _)]", "[\\+ in_taxi(_), at(P, _), \\+ (at(Q, _), {Q @> P})]"
    )
    path = tmp_path / "taxi.pl"
    path.write_text(text)
    try:
        edited = load_domain(str(path))
        assert edited.name == "taxi"
        assert next(str(o) for o in edited.plan(passengers(2), "deliver_all")) == "pick(p2)"
        # the handle of the file it replaced says so, instead of answering with its knowledge
        with pytest.raises(DomainReplacedError, match=r"was replaced by .*taxi\.pl"):
            original.plan(passengers(2), "deliver_all")
    finally:
        assert load_domain(original.file).plan(passengers(2), "deliver_all")[0] == Option(
            "pick", ("p1",)
        )


def test_missing_or_unknown_domain() -> None:
    with pytest.raises(ValueError, match="unknown domain 'chess'"):
        load_domain("chess")
    with pytest.raises(FileNotFoundError):
        load_domain("/nonexistent/taxi.pl")


def test_path_with_apostrophe(tmp_path: Path) -> None:
    folder = tmp_path / "it's here"
    folder.mkdir()
    path = domain_copy(folder, "craftworld")
    assert load_domain(path).plan(["at(axe,cell(1,1))", "at(wheat,cell(2,2))"], "make_bread")


# --- the engine -----------------------------------------------------------------------------


def test_other_threads_are_refused(taxi: Domain) -> None:
    errors: list[BaseException] = []

    def worker() -> None:
        try:
            taxi.plan(passengers(1), "deliver_all")
        except PrologError as e:
            errors.append(e)

    t = threading.Thread(target=worker)
    t.start()
    t.join()
    assert len(errors) == 1 and "thread" in str(errors[0])
    assert taxi.plan(passengers(1), "deliver_all")  # the engine still works


def test_many_calls_do_not_leak(taxi: Domain) -> None:
    for i in range(2000):
        taxi.terminated("pick(p1)", ["at(p1,r)", f"taxi_at(cell({i % 8},{i // 8 % 8}))"])
    before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    for i in range(20000):
        taxi.terminated("pick(p1)", ["at(p1,r)", f"taxi_at(cell({i % 8},{i // 8 % 8}))"])
    grown_kib = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss - before
    assert grown_kib < 8 * 1024, f"20000 termination checks grew the process by {grown_kib} KiB"


def test_errors_leave_the_engine_usable(taxi: Domain) -> None:
    for _ in range(5):
        with pytest.raises(MalformedFactError):
            taxi.plan(["at(p1,"], "deliver_all")
    assert taxi.plan(passengers(1), "deliver_all")


def test_a_rule_that_never_ends_is_a_timeout_not_a_hang(tmp_path: Path, taxi: Domain) -> None:
    text = (domains_dir() / "craftworld.pl").read_text()
    text = text.replace(":- module(craftworld, []).", ":- module(craft_loop, []).")
    text = text.replace("holdable(wood).", "holdable(wood) :- repeat, fail.")
    (tmp_path / "craft_loop.pl").write_text(text)
    set_query_time_limit(1)
    try:
        # loading checks every lifted option's input, whose closure asks holdable/1
        says = r"load request on .*craft_loop.pl ran past its 1.0 s"
        with pytest.raises(QueryTimeoutError, match=says):
            load_domain(tmp_path / "craft_loop.pl")
        with pytest.raises(ValueError, match="positive number of seconds, not 0"):
            set_query_time_limit(0)
    finally:
        set_query_time_limit(DEFAULT_QUERY_LIMIT)
    assert taxi.plan(passengers(1), "deliver_all")  # the engine still works


# --- the Prolog files themselves ----------------------------------------------------------------


@pytest.mark.parametrize(
    "path",
    sorted(prolog_dir().glob("*.pl")) + sorted(domains_dir().glob("*.pl")),
    ids=lambda p: p.name,
)
def test_prolog_file_loads_without_warnings(path: Path) -> None:
    swipl = shutil.which("swipl")
    assert swipl is not None
    done = subprocess.run(
        [swipl, "-q", "-g", f"load_files({path.as_posix()!r}, []), halt(0)", "-t", "halt(1)"],
        capture_output=True,
        text=True,
        timeout=60,
        stdin=subprocess.DEVNULL,
    )
    assert done.returncode == 0 and done.stderr == "" and done.stdout == "", done.stderr


def test_option_status(taxi: Domain) -> None:
    assert taxi.option_status("pick(p1)", ["at(p1,r)", "dest(p1,g)"]) == (False, True)
    # another passenger boarded: pick(p1) can no longer happen, the plan must be repaired
    status = taxi.option_status("pick(p1)", ["at(p1,r)", "dest(p1,g)", "in_taxi(p2)"])
    assert not status.terminated and not status.applicable
    assert taxi.option_status("pick(p1)", ["in_taxi(p1)", "dest(p1,g)"]).terminated


def test_groundings_list_every_option_that_could_run(taxi: Domain, craft: Domain) -> None:
    waiting = ["at(p1,r)", "dest(p1,g)", "at(p2,y)", "dest(p2,b)"]
    assert taxi.groundings(waiting) == {
        Option("pick", ("p1",)): (False, True),
        Option("pick", ("p2",)): (False, True),
    }
    # p1 aboard: pick(p1) is done, drop(p1) runs, nobody else can board
    riding = ["in_taxi(p1)", "dest(p1,g)", "at(p2,y)", "dest(p2,b)"]
    assert taxi.groundings(riding, ["pick(p1)"]) == {
        Option("pick", ("p1",)): (True, False),
        Option("drop", ("p1",)): (False, True),
    }
    on_axe = ["agent_at(cell(1,1))", "at(axe,cell(1,1))", "at(rock,cell(2,2))"]
    assert craft.groundings(on_axe, ["go_to(axe)"]) == {
        Option("go_to", ("axe",)): (True, True),
        Option("pick", ("axe",)): (False, True),  # no go_to(rock): no hammer in hand
    }
    with pytest.raises(MalformedFactError):
        taxi.groundings(["at(p1,"])
