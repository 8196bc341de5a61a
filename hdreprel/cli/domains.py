"""The commands on a domain: ``plan``, ``abstraction``, ``check`` and ``new-domain``."""

from __future__ import annotations

import argparse
import math
import signal
import sys
from pathlib import Path

from hdreprel.cli.common import (
    EXIT_DOMAIN,
    TRUST_HELP,
    Commands,
    add_size_arguments,
    print_json,
    resize_asked,
)
from hdreprel.config_checks import check_seeds
from hdreprel.declarations import DeclarationError, load_declaration
from hdreprel.envs.check import DEFAULT_CALL_LIMIT, DEFAULT_STEPS, MAX_STEPS
from hdreprel.knowledge import (
    Domain,
    MalformedFactError,
    UnknownOptionError,
    UnknownTaskError,
    load_domain,
)
from hdreprel.text import counted, plural
from hdreprel.train_flags import domain_presets

PLAN_TRUST_HELP = (
    "; and, to plan from a reset, let it import the environment's Python of a domain of its "
    "own (a python_path, or an entry point outside hdreprel), which is refused without it"
)
VOCABULARY_SLOTS = 64
"""Objects per slot that --facts may name (p64 in taxi): enough for any query by hand."""


def add_plan_command(sub: Commands) -> None:
    """``hdreprel plan``: a plan of a task, from an environment reset or given facts."""
    plan = sub.add_parser("plan", help="plan a task from an environment's reset state")
    plan.add_argument("domain", help="bundled domain name (taxi, craftworld, ...) or a domain file")
    plan.add_argument(
        "--task",
        help="task to plan (default: the domain's first task); for "
        "craftworld one of make_bread, build_house, break_rock",
    )
    add_size_arguments(plan)
    plan.add_argument("--seed", type=int, default=0, help="environment reset seed (default 0)")
    plan.add_argument(
        "--facts",
        nargs="+",
        metavar="FACT",
        help="plan from these facts instead of an environment reset",
    )
    plan.add_argument(
        "--any-facts",
        action="store_true",
        help="accept --facts outside the domain's vocabulary (by default each must be encoded, "
        "latent, derived or static)",
    )
    plan.add_argument(
        "--time-limit", type=float, default=1.0, help="planner seconds, above 0 (default 1)"
    )
    plan.add_argument("--json", action="store_true", help="print JSON")
    plan.add_argument("--trust-domain", action="store_true", help=TRUST_HELP + PLAN_TRUST_HELP)


def add_abstraction_command(sub: Commands) -> None:
    """``hdreprel abstraction``: an option's relevant literals (its D-FOCI closure)."""
    abstraction = sub.add_parser("abstraction", help="relevant literals of an option")
    abstraction.add_argument("domain", help="bundled domain name or a domain file")
    abstraction.add_argument(
        "option", help="a ground option, e.g. 'drop(p1)'; 'drop(P)' for the lifted one"
    )
    abstraction.add_argument("--json", action="store_true", help="print JSON")
    abstraction.add_argument("--trust-domain", action="store_true", help=TRUST_HELP)


def add_check_command(sub: Commands) -> None:
    """``hdreprel check``: does the environment keep the contract its domain file declares?"""
    check = sub.add_parser(
        "check",
        help="step a domain's environment and check it against its domain file",
        description="Step the environment of each task, along the planner's plans and with "
        "random legal actions, and check every observation against the domain file: vector "
        "length, each field's decoding against info['facts'], the vocabulary, image values, "
        "latent cells, the action mask, plans at reset and termination, and every step's "
        "change of facts against the operators' and events' effects (docs/environments.md). "
        "Exit 0 when they agree, 3 with one line per disagreement.",
    )
    check.add_argument("domain", help="bundled domain name or a domain file")
    check.add_argument("--task", help="check only this task (default: every declared task)")
    check.add_argument(
        "--steps", type=int, default=DEFAULT_STEPS,
        help=f"environment steps per task (default {DEFAULT_STEPS:,}, at most {MAX_STEPS:,})",
    )  # fmt: skip
    check.add_argument(
        "--seed", type=int, default=0, help="seed of the first episode; then +1 each (default 0)"
    )
    check.add_argument(
        "--call-limit", type=float, default=DEFAULT_CALL_LIMIT, metavar="SECONDS",
        help="seconds each call of the environment's code (constructor, reset, step, "
        f"pickling) may take before it is reported as hung (default {DEFAULT_CALL_LIMIT:g})",
    )  # fmt: skip
    check.add_argument("--trust-domain", action="store_true", help=TRUST_HELP)


def add_new_domain_command(sub: Commands) -> None:
    """``hdreprel new-domain``: a small working domain of the user's own, to edit."""
    new = sub.add_parser(
        "new-domain",
        help="write a small working domain of your own (NAME.pl, NAME.toml, NAME_env.py)",
        description="Write DIR/NAME.pl (the knowledge), DIR/NAME.toml (its declaration) and "
        "DIR/NAME_env.py (its environment, a GridEnv): a 7x7 two-room world with a key and "
        "a gem, two tasks, the options go_to(X) and pick(X), and the agent's cell latent. "
        "It plans, abstracts and trains as written; every file says how to edit it into "
        "yours. Nothing is written if any of the three files exists.",
    )
    new.add_argument("name", metavar="NAME", help="a lowercase Prolog atom and Python identifier")
    new.add_argument(
        "--dir", type=Path, default=Path("."), help="the folder to write into (default: here)"
    )


def plan(args: argparse.Namespace) -> int:
    """``hdreprel plan``: its numbers checked before the seconds of loading the domain."""
    _check_plan_arguments(args)
    return _plan(load_domain(args.domain, trusted=args.trust_domain), args)


def abstraction(args: argparse.Namespace) -> int:
    """``hdreprel abstraction``."""
    return _abstraction(load_domain(args.domain, trusted=args.trust_domain), args)


def _check_plan_arguments(args: argparse.Namespace) -> None:
    """``hdreprel plan``'s numbers: a reset seed in range, a finite positive time limit."""
    check_seeds("--seed", args.seed)
    if not (math.isfinite(args.time_limit) and args.time_limit > 0):
        raise ValueError(
            f"--time-limit must be a finite number of seconds above 0, not {args.time_limit}"
        )


def _reset_facts(domain: Domain, task: str, args: argparse.Namespace) -> list[str]:
    """The facts of the environment declared beside ``domain``'s file after a reset with
    ``args.seed``."""
    from hdreprel.envs import make_task

    declaration = load_declaration(args.domain)
    domain_presets(args.domain)  # the whole declaration is checked, its [train] table too
    if declaration.imports_own_python and not args.trust_domain:
        raise DeclarationError(
            declaration.file,
            "env.entry_point",
            f"planning from a reset would import and run this domain's own Python "
            f"({declaration.entry_point}); give --trust-domain if you trust the folder, or "
            "plan from --facts, which imports none",
        )
    preset = declaration.task_for_goal(task)
    resize = resize_asked(args)
    overrides = {} if resize is None else declaration.resized(resize)
    env = make_task(preset.domain, preset.task, **overrides)
    try:
        _, info = env.reset(seed=args.seed)
    finally:
        env.close()
    return sorted(info["facts"])


def _plan(domain: Domain, args: argparse.Namespace) -> int:
    tasks = domain.tasks
    task = args.task or next(iter(tasks))
    if task not in tasks:
        raise UnknownTaskError(
            f"{task!r} is not a task of {domain.name} (tasks: {', '.join(tasks)})"
        )
    facts = sorted(args.facts) if args.facts else _reset_facts(domain, task, args)
    if args.facts and not args.any_facts:
        kinds = domain.fact_kinds(facts, slots=max(domain.default_slots, VOCABULARY_SLOTS))
        unknown = [f for f, kind in kinds.items() if kind == "unknown"]
        if unknown:
            raise MalformedFactError(
                f"{', '.join(unknown)}: not in {domain.name}'s vocabulary (neither encoded by "
                "its observation nor latent, derived or static); --any-facts accepts them"
            )
    result = domain.solve(facts, task, time_limit=args.time_limit, explain=True)
    if args.json:
        print_json(
            {
                "domain": domain.name,
                "file": str(domain.file),
                "task": task,
                "seed": None if args.facts else args.seed,
                "facts": facts,
                "plan": [
                    {"name": o.name, "args": list(o.args), "text": str(o)} for o in result.plan
                ],
                "expansion": list(result.expansion),
                "seconds": result.seconds,
            }
        )
    else:
        print(f"{domain.name} / {task}, from: {' '.join(facts)}")
        print("plan: " + " ; ".join(str(o) for o in result.plan))
        print("methods: " + " ".join(s for s in result.expansion if s.startswith("method")))
    return 0


def _abstraction(domain: Domain, args: argparse.Namespace) -> int:
    if not args.option.strip():
        raise UnknownOptionError("the option is empty: name one, e.g. 'drop(p1)' or 'drop(P)'")
    closure = domain.closure(args.option)
    unknown = [lit.text for lit in closure.literals if lit.kind == "unknown"]
    if closure.ground and unknown:
        raise UnknownOptionError(
            f"{closure.option}: {', '.join(unknown)} {'is' if len(unknown) == 1 else 'are'} "
            f"not in {domain.name}'s vocabulary with its {domain.default_slots} object slots; "
            "is every argument an object of the domain?"
        )
    statements = {s.id: s for s in domain.statements()}
    # a ground option's network input: its fields, role first, and its argument marks
    ground = closure.ground
    fields = domain.input_fields(closure.option) if ground else ()
    marks = domain.argument_marks(closure.option) if ground else ()
    free = fields[len(fields) - len(marks) :]
    marked = [f for f, m in zip(free, marks, strict=True) if m]
    # literals of the closure that the network of the lifted option never sees (a statement
    # for some groundings only brings them in); none for a lifted option
    outside = set(domain.outside_input(closure.option)) if ground else set()
    if args.json:
        print_json(
            {
                "domain": domain.name,
                "file": str(domain.file),
                "option": closure.option,
                "literals": [
                    {"text": lit.text, "kind": lit.kind, "fields": list(lit.fields)}
                    for lit in closure.literals
                ],
                "latent": [lit.text for lit in closure.latent],
                "structured": [lit.text for lit in closure.structured],
                "fired": [{"id": i, "statement": str(statements[i])} for i in closure.fired],
                "input": {"fields": list(fields), "argument_marks": list(marks)}
                if ground
                else None,
                "not_in_input": [lit.text for lit in closure.literals if lit.text in outside],
            }
        )
    else:
        print(f"{domain.name}: relevant literals of {closure.option}")
        for lit in closure.literals:
            where = f"  fields {list(lit.fields)}" if lit.fields else ""
            unseen = "  not in the network's input" if lit.text in outside else ""
            print(f"  {lit.text:<24} {lit.kind}{where}{unseen}")
        print("statements used:")
        for i in closure.fired:
            print(f"  {i}. {statements[i]}")
        if ground:
            for line in _input_text(closure.option, fields, marks, marked):
                print(line)
    return 0


def _input_text(
    option: str, fields: tuple[int, ...], marks: tuple[int, ...], marked: list[int]
) -> list[str]:
    """A ground option's network input as ``abstraction`` prints it: its fields (those of its
    arguments first), then its argument marks and the fields they mark."""
    arguments = "(" in option  # a ground option's text: fill, pick(p1)
    if not fields:
        return ["structured input: none (no field of the object vector)"]
    order = ", role first" if arguments else ""
    lines = [f"structured input{order}: {plural(len(fields), 'field')} {list(fields)}"]
    if not marks:
        return lines
    zeros = "0" if len(marks) == 1 else "all 0"
    if marked:
        which = f"1 for {plural(len(marked), 'field')} {marked}"
    elif arguments:
        which = f"{zeros}: none of these fields is its argument's"
    else:
        which = f"{zeros}: {option} has no argument"
    lines.append(f"  then {counted(len(marks), 'argument mark')}, {which}")
    return lines


def check(args: argparse.Namespace) -> int:
    """``hdreprel check``: a line per task, then one per disagreement; exit 0 only with
    every task's verdict printed and every task agreeing."""
    from hdreprel.envs.check import check_arguments, check_domain

    check_arguments(args.steps, args.seed, args.call_limit)  # before the seconds of loading
    tasks = None if args.task is None else [args.task]
    try:
        report = check_domain(
            args.domain, tasks, args.steps, args.seed, args.trust_domain, args.call_limit
        )
    except KeyboardInterrupt:
        print("\nhdreprel: check interrupted; nothing was written", file=sys.stderr)
        return 128 + signal.SIGINT
    for task in report.tasks:
        seeds = f"seed {task.seeds[0]}" if len(task.seeds) == 1 else (
            f"seeds {task.seeds[0]}-{task.seeds[-1]}" if task.seeds else "no seed"
        )  # fmt: skip
        found = len(task.disagreements)
        verdict = "agrees" if not found else counted(found, "disagreement")
        steps = f"{task.steps:,} {plural(task.steps, 'step')}"
        print(
            f"{report.declaration.name} task {task.task}: {steps}, "
            f"{counted(task.episodes, 'episode')} ({seeds}): {verdict} "
            f"({task.seconds:.1f} s)"
        )
        if task.unchecked:
            print(
                f"  note: no step showed the effects of {', '.join(task.unchecked)}, so "
                "they were not compared with the environment's (more --steps may reach them)"
            )
    for line in report.lines():
        print(line, file=sys.stderr)
    return EXIT_DOMAIN if report.disagreements else 0


def new_domain(args: argparse.Namespace) -> int:
    from hdreprel.scaffold import next_steps, write_domain

    for path in write_domain(args.name, args.dir):  # a ScaffoldError (a ValueError): exit 2
        print(f"wrote {path}")
    print(next_steps(args.name, args.dir), end="")
    return 0
