"""The ``hdreprel`` command: query plans and abstractions from the shell.

    hdreprel plan taxi --passengers 3 --seed 0 [--json]
    hdreprel plan craftworld --task make_bread --seed 0 [--json]
    hdreprel abstraction taxi 'drop(p1)' [--json]
    hdreprel abstraction craftworld 'go_to(axe)' [--json]
    hdreprel train --domain taxi --task 1 --agent hdreprel --steps 100000 --seed 0 --out DIR
    hdreprel train --domain DIR/NAME.pl ...      (a domain file outside the package)
    hdreprel train --out DIR --resume            (continue an interrupted run)
    hdreprel train ... --from RUN                (transfer: start from RUN's networks)
    hdreprel eval RUN [--checkpoint latest|best|step_N] [--passengers N] [--episodes K] [--json]
    hdreprel explain RUN [--checkpoint ...] [--seed S] [--passengers N] [--steps K] [--json]
                         [--gif FILE]        (watch one greedy episode, step by step)
    hdreprel explain RUN --probe [--maps M] [--json]   (latent readings, subgoal paths)
    hdreprel experiment experiments/paper.toml [--tasks T,...] [--address HOST:PORT]
                         (every run of a grid on Ray; again: skips finished runs, resumes)
    hdreprel report results/paper [--out docs] [--readme README.md]   (results.md, figures)
    hdreprel new-domain NAME [--dir DIR]   (a small working domain of your own, to edit)

DOMAIN is a bundled domain's name or the path of a domain file (an edited copy of
domains/taxi.pl, say); the environment that supplies the facts is the one declared beside
it (domains/taxi.toml: hdreprel.declarations). ``--size N`` runs that environment with N objects
of its declared size parameter; ``--passengers N`` does so where that parameter is
passengers. Exit status: 0 success, 1 no plan, 2 bad input, 3 a domain file or declaration
with problems, 4 an unusable run, run folder or checkpoint, 5 training diverged
(summary.json records it), 130/143 training stopped by SIGINT/SIGTERM (a checkpoint was
saved).
The JSON output is described in docs/json-output.md and kept stable.
"""

from __future__ import annotations

import argparse
import json
import math
import signal
import sys
import warnings
from collections.abc import Callable, Sequence
from datetime import datetime, timezone
from pathlib import Path
from typing import Any, TextIO, TypeAlias

from hdreprel.config import (
    EVAL_SEED_BASE,
    TrainConfig,
    add_config_arguments,
    check_seeds,
    config_from_arguments,
    domain_presets,
    flag_names,
    transfer_config,
)
from hdreprel.declarations import DeclarationError, Resize, load_declaration
from hdreprel.envs.check import DEFAULT_STEPS, EnvironmentMismatch
from hdreprel.errors import CheckpointError, RunFinished, TrainingDiverged, TrainingInterrupted
from hdreprel.knowledge import (
    Domain,
    DomainLoadError,
    DomainWarning,
    MalformedFactError,
    NoPlanError,
    PrologError,
    UnknownOptionError,
    UnknownTaskError,
    load_domain,
)

EXIT_NO_PLAN = 1
EXIT_BAD_INPUT = 2
EXIT_DOMAIN = 3
EXIT_RUN = 4
EXIT_FAILED = 5
VOCABULARY_SLOTS = 64
"""Objects per slot that --facts may name (p64 in taxi): enough for any query by hand."""
LINE_LIMIT = 400
"""The most characters of one line of an error or warning the command prints: a message that
echoes a request or a term (a million passengers' facts) is cut there."""
SIZE_HELP = "run the environment with N objects of its declared size parameter ([env] size)"
PASSENGERS_HELP = "--size N for a domain whose size parameter is passengers (taxi)"
TRUST_HELP = (
    "load the domain file without the sandbox: let it run directives and any goal (only for "
    "a file you wrote or trust)"
)
Commands: TypeAlias = "argparse._SubParsersAction[argparse.ArgumentParser]"
"""What ``add_subparsers`` returns: each ``_add_<name>_command`` adds its command to it."""


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="hdreprel", description="Hybrid Deep RePReL: plans, abstractions and training."
    )
    sub = parser.add_subparsers(dest="command", required=True)
    for add in (
        _add_plan_command,
        _add_abstraction_command,
        _add_check_command,
        _add_train_command,
        _add_experiment_command,
        _add_report_command,
        _add_eval_command,
        _add_explain_command,
        _add_new_domain_command,
    ):
        add(sub)
    return parser


def _add_plan_command(sub: Commands) -> None:
    """``hdreprel plan``: a plan of a task, from an environment reset or given facts."""
    plan = sub.add_parser("plan", help="plan a task from an environment's reset state")
    plan.add_argument("domain", help="bundled domain name (taxi, craftworld, ...) or a domain file")
    plan.add_argument(
        "--task",
        help="task to plan (default: the domain's first task); for "
        "craftworld one of make_bread, build_house, break_rock",
    )
    _add_size_arguments(plan)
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
    plan.add_argument("--trust-domain", action="store_true", help=TRUST_HELP)


def _add_abstraction_command(sub: Commands) -> None:
    """``hdreprel abstraction``: an option's relevant literals (its D-FOCI closure)."""
    abstraction = sub.add_parser("abstraction", help="relevant literals of an option")
    abstraction.add_argument("domain", help="bundled domain name or a domain file")
    abstraction.add_argument(
        "option", help="a ground option, e.g. 'drop(p1)'; 'drop(P)' for the lifted one"
    )
    abstraction.add_argument("--json", action="store_true", help="print JSON")
    abstraction.add_argument("--trust-domain", action="store_true", help=TRUST_HELP)


def _add_check_command(sub: Commands) -> None:
    """``hdreprel check``: does the environment keep the contract its domain file declares?"""
    check = sub.add_parser(
        "check",
        help="step a domain's environment and check it against its domain file",
        description="Step the environment of each task with random legal actions and check "
        "every observation against the domain file: vector length, each field's decoding "
        "against info['facts'], the vocabulary, image values, latent cells, the action mask, "
        "plans at reset and termination (docs/environments.md). Exit 0 when they agree, 3 "
        "with one line per disagreement.",
    )
    check.add_argument("domain", help="bundled domain name or a domain file")
    check.add_argument("--task", help="check only this task (default: every declared task)")
    check.add_argument(
        "--steps", type=int, default=DEFAULT_STEPS,
        help=f"environment steps per task (default {DEFAULT_STEPS:,})",
    )  # fmt: skip
    check.add_argument(
        "--seed", type=int, default=0, help="seed of the first episode; then +1 each (default 0)"
    )
    check.add_argument("--trust-domain", action="store_true", help=TRUST_HELP)


def _add_train_command(sub: Commands) -> None:
    """``hdreprel train``: one run, with every flag of its config."""
    train = sub.add_parser("train", help="train an agent (HDRePReL or the DQN baseline)")
    train.add_argument("--out", type=_run_folder, required=True, help="the run folder")
    train.add_argument(
        "--restart",
        action="store_true",
        help="move the run in --out aside (to --out.old-<time>) and start a new one there",
    )
    train.add_argument(
        "--resume",
        action="store_true",
        help="continue the interrupted run in --out (only --steps may change)",
    )
    train.add_argument(
        "--from",
        dest="transfer",
        type=Path,
        metavar="RUN",
        help="start from the networks of RUN (+T; fresh replay buffers, and exploration "
        "goes on from RUN's final epsilon unless --epsilon-start is given)",
    )
    train.add_argument("--quiet", action="store_true", help="no progress line")
    add_config_arguments(train)


def _add_experiment_command(sub: Commands) -> None:
    """``hdreprel experiment``: every run of a grid file, on Ray."""
    experiment = sub.add_parser(
        "experiment", help="run every (task, agent, seed) of a grid file on Ray, resumably"
    )
    experiment.add_argument("grid", type=Path, help="a grid file, e.g. experiments/paper.toml")
    experiment.add_argument(
        "--out", type=Path, help="folder of the run folders (default runs/<grid name>)"
    )
    experiment.add_argument(
        "--results",
        type=Path,
        help="where each finished run's small files are copied, to commit (default "
        "results/<grid name>)",
    )
    experiment.add_argument(
        "--address",
        help="a running Ray cluster (host:port, ray://host:port or auto; default RAY_ADDRESS, "
        "else a local cluster on this machine)",
    )
    experiment.add_argument(
        "--num-cpus", type=int, help="CPUs of the local cluster (default: all; one run each)"
    )
    experiment.add_argument(
        "--tasks",
        type=lambda text: [t for t in text.split(",") if t],
        metavar="TASK[,TASK]",
        help="run only these tasks of the grid, and the tasks their +T runs start from",
    )
    experiment.add_argument("--check", action="store_true", help="check the grid file and stop")
    experiment.add_argument("--quiet", action="store_true", help="no progress bar")


def _add_report_command(sub: Commands) -> None:
    """``hdreprel report``: results.md and the figures of a grid."""
    report = sub.add_parser("report", help="figures and results.md from a grid's run folders")
    report.add_argument("runs", type=Path, help="a grid's run or results folder (holds grid.json)")
    report.add_argument(
        "--out", type=Path, default=Path("docs"), help="where results.md and figures/ go (docs)"
    )
    report.add_argument(
        "--readme",
        type=Path,
        help="also write the grid's summary table into this file, between its two marker "
        "lines (<!-- results of the grid NAME: ... -->; make figures: README.md)",
    )


def _add_eval_command(sub: Commands) -> None:
    """``hdreprel eval``: a run's greedy policy, on its own task or resized."""
    evaluate = sub.add_parser("eval", help="evaluate a run's greedy policy")
    evaluate.add_argument("run", type=Path, help="a run folder")
    _add_size_arguments(evaluate, " (zero-shot generalization)")
    evaluate.add_argument("--episodes", type=int, default=100, help="episodes (default 100)")
    evaluate.add_argument(
        "--checkpoint",
        default="latest",
        help="whose networks: latest (default), best (the run's best greedy evaluation: "
        "success, then return) or step_<N>",
    )
    evaluate.add_argument(
        "--mask-noops",
        action=argparse.BooleanOptionalAction,
        default=None,
        help="greedy actions only among those that change the state (default: as the run "
        "was trained, its config's mask_noops)",
    )
    evaluate.add_argument(
        "--seed",
        type=int,
        default=EVAL_SEED_BASE,
        help=f"first evaluation seed (default {EVAL_SEED_BASE})",
    )
    evaluate.add_argument("--json", action="store_true", help="print JSON")


def _add_explain_command(sub: Commands) -> None:
    """``hdreprel explain``: one greedy episode traced, or the networks probed."""
    explain = sub.add_parser(
        "explain",
        help="trace one greedy episode of a run: plan, option, abstract input, latent reading, "
        "Q-values, replans (or --probe its networks on fresh maps)",
    )
    explain.add_argument("run", type=Path, help="a run folder")
    explain.add_argument(
        "--checkpoint", default="latest", help="whose networks: latest (default), best, step_<N>"
    )
    explain.add_argument(
        "--seed",
        type=int,
        default=EVAL_SEED_BASE,
        help=f"the episode's reset seed; with --probe the first map's (default {EVAL_SEED_BASE}, "
        "the first evaluation episode)",
    )
    _add_size_arguments(explain)
    explain.add_argument("--steps", type=int, help="trace at most this many steps")
    explain.add_argument(
        "--json",
        action="store_true",
        help="JSON lines: a header, one object per step, a footer (with --probe: one object)",
    )
    explain.add_argument(
        "--gif", type=Path, metavar="FILE", help="also write the episode as an animated GIF"
    )
    explain.add_argument(
        "--probe",
        action="store_true",
        help="instead of an episode: the grounding network's accuracy per latent field and "
        "each option's shortest-path agreement, over fresh maps and every cell",
    )
    explain.add_argument("--maps", type=int, default=20, help="--probe: fresh maps (default 20)")


def _add_new_domain_command(sub: Commands) -> None:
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


def _add_size_arguments(parser: argparse.ArgumentParser, why: str = "") -> None:
    parser.add_argument("--size", type=int, metavar="N", help=SIZE_HELP + why)
    parser.add_argument("--passengers", type=int, metavar="N", help=PASSENGERS_HELP)


def _resize(args: argparse.Namespace) -> Resize | None:
    """What ``--size`` or ``--passengers`` asks for (None: neither was given)."""
    if args.size is not None and args.passengers is not None:
        raise ValueError("--size and --passengers both set the size: give one")
    if args.passengers is not None:
        return Resize(args.passengers, "passengers")
    return None if args.size is None else Resize(args.size)


def _run_folder(text: str) -> Path:
    if not text.strip():
        raise argparse.ArgumentTypeError("a run folder must be named (it is empty)")
    return Path(text)


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``hdreprel`` console script; returns the exit status."""
    with warnings.catch_warnings():
        warnings.showwarning = _showing_domain_warnings(warnings.showwarning)
        return _command(argv)


def _showing_domain_warnings(show: Callable[..., None]) -> Callable[..., None]:
    """A ``warnings.showwarning`` that prints a domain file's warning (DomainWarning: the file
    loads, every command that loads it says so) as one line on stderr, ``hdreprel:
    FILE:LINE: warning: MESSAGE``, and any other warning as ``show`` does."""

    def shown(
        message: Warning | str,
        category: type[Warning],
        filename: str,
        lineno: int,
        file: TextIO | None = None,
        line: str | None = None,
    ) -> None:
        if issubclass(category, DomainWarning):
            _say(message)
        else:
            show(message, category, filename, lineno, file, line)

    return shown


def _command(argv: Sequence[str] | None) -> int:
    """The command ``argv`` asks for; its exit status."""
    args = _parser().parse_args(argv)
    try:
        if args.command == "train":
            return _train(args)
        if args.command == "eval":
            return _eval(args)
        if args.command == "explain":
            return _explain(args)
        if args.command == "experiment":
            return _experiment(args)
        if args.command == "report":
            return _report(args)
        if args.command == "new-domain":
            return _new_domain(args)
        if args.command == "check":
            return _check(args)
        if args.command == "plan":
            _check_plan_arguments(args)  # before the seconds of loading the domain
        domain = load_domain(args.domain, trusted=args.trust_domain)
        if args.command == "plan":
            return _plan(domain, args)
        return _abstraction(domain, args)
    except RunFinished as e:
        _say(e)
        return 0
    except TrainingDiverged as e:
        _say(e)
        return EXIT_FAILED
    except KeyboardInterrupt:  # before training installed its own handlers
        print("\nhdreprel: interrupted before training started", file=sys.stderr)
        return 128 + signal.SIGINT
    except TrainingInterrupted as e:
        print(
            f"\nhdreprel: {e}; continue with: hdreprel train --out {e.checkpoint.parents[1]} "
            "--resume",
            file=sys.stderr,
        )
        return 128 + e.signum
    except ConnectionError as e:  # an unreachable Ray cluster
        _say(e)
        return EXIT_BAD_INPUT
    except CheckpointError as e:
        _say(e)
        return EXIT_RUN
    except (DomainLoadError, DeclarationError, EnvironmentMismatch) as e:
        _say(e)
        return EXIT_DOMAIN
    except NoPlanError as e:
        _say(e)
        return EXIT_NO_PLAN
    except (
        UnknownOptionError,
        UnknownTaskError,
        MalformedFactError,
        ValueError,
        FileNotFoundError,
    ) as e:
        _say(e)
        return EXIT_BAD_INPUT
    except PrologError as e:
        _say(e)
        return EXIT_DOMAIN
    except MemoryError as e:  # what memory_estimate did not foresee
        _say(f"out of memory: {e or 'an allocation failed'}")
        return EXIT_BAD_INPUT


def _say(message: object) -> None:
    """Print ``message`` on stderr as ``hdreprel: MESSAGE``, each line cut at LINE_LIMIT
    characters (an echoed request or term never floods the terminal)."""
    for i, line in enumerate(str(message).splitlines() or [""]):
        cut = len(line) - LINE_LIMIT
        shown = line if cut <= 0 else f"{line[:LINE_LIMIT]}... ({cut:,} more characters)"
        print(f"hdreprel: {shown}" if i == 0 else shown, file=sys.stderr)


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
    preset = declaration.task_for_goal(task)
    resize = _resize(args)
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
        _print_json(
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
        _print_json(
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
            print(f"structured input, role first: fields {list(fields)}")
            if marks:
                print(f"  then {len(marks)} argument marks, 1 for fields {marked}")
    return 0


def _check(args: argparse.Namespace) -> int:
    from hdreprel.envs.check import check_domain

    check_seeds("--seed", args.seed)  # the first episode's; then +1 each
    tasks = None if args.task is None else [args.task]
    report = check_domain(args.domain, tasks, args.steps, args.seed, args.trust_domain)
    for task in report.tasks:
        seeds = f"seed {task.seeds[0]}" if len(task.seeds) == 1 else (
            f"seeds {task.seeds[0]}-{task.seeds[-1]}" if task.seeds else "no seed"
        )  # fmt: skip
        found = len(task.disagreements)
        verdict = "agrees" if not found else f"{found} disagreement{'s' * (found != 1)}"
        print(
            f"{report.declaration.name} task {task.task}: {task.steps:,} steps, "
            f"{task.episodes} episode{'s' * (task.episodes != 1)} ({seeds}): {verdict} "
            f"({task.seconds:.1f} s)"
        )
    for line in report.lines():
        print(line, file=sys.stderr)
    return EXIT_DOMAIN if report.disagreements else 0


def _train(args: argparse.Namespace) -> int:
    from hdreprel.runs.folder import RunFolder
    from hdreprel.runs.loop import train

    if args.resume and args.restart:
        raise ValueError("--resume continues a run and --restart starts it again: give one")
    if args.resume:
        if args.transfer is not None:
            raise ValueError("--resume continues a run; it cannot also start --from another")
        folder = RunFolder(args.out)
        if not folder.config_file.exists():
            raise CheckpointError(f"--resume: {args.out} holds no run (no config.json)")
        given = {k for k in flag_names() if k != "steps" and getattr(args, k) is not None}
        if given:
            raise ValueError(
                f"--resume keeps the run's config; only --steps may be given, "
                f"not {', '.join('--' + g.replace('_', '-') for g in sorted(given))}"
            )
        config = config_from_arguments(args, TrainConfig.load(folder.config_file))
    else:
        if args.restart:
            _move_aside(args.out)
        config = config_from_arguments(args)
        source = None if args.transfer is None else args.transfer / "config.json"
        if source is not None and source.exists():  # else train() says there is no run
            given = {k for k in flag_names() if getattr(args, k) is not None}
            config = transfer_config(config, TrainConfig.load(source), given)
    result = train(
        config, args.out, resume=args.resume, transfer=args.transfer, progress=not args.quiet
    )
    print(
        f"final greedy evaluation: return {result.mean_return:.2f}, success "
        f"{result.success_rate:.2f}, length {result.mean_length:.1f} ({args.out})"
    )
    return 0


def _move_aside(folder: Path) -> None:
    """``--restart``: the old run keeps its files, under a new name beside it (never while
    another process trains it)."""
    from hdreprel.runs.folder import RunFolder

    if not folder.exists():
        return
    stamp = datetime.now(timezone.utc).strftime("%Y%m%dT%H%M%S")
    aside = folder.with_name(f"{folder.name}.old-{stamp}")
    with RunFolder(folder).locked():
        folder.rename(aside)
    print(f"hdreprel: moved the old {folder} to {aside}", file=sys.stderr)


def _eval(args: argparse.Namespace) -> int:
    from hdreprel.runs.evaluate import evaluate
    from hdreprel.runs.resume import load_run

    if args.episodes < 1:
        raise ValueError(f"--episodes must be at least 1, not {args.episodes}")
    check_seeds("--seed", args.seed, args.episodes)  # seeds --seed + i, one per episode
    resize = _resize(args)
    config, agent, envs, step = load_run(args.run, args.episodes, args.checkpoint, resize)
    mask_noops = config.agent.mask_noops if args.mask_noops is None else args.mask_noops
    result = evaluate(agent, envs, seed_base=args.seed, mask_noops=mask_noops)
    for lifted in sorted(getattr(agent, "untrained", ())):
        print(
            f"hdreprel: note: {lifted} has no network in the checkpoint (it never ran in "
            "training) and acted untrained",
            file=sys.stderr,
        )
    report = {
        "run": str(args.run),
        "domain": config.run.domain,
        "task": config.run.task,
        "agent": config.run.agent,
        **_size_of(config.run.domain, resize),
        "checkpoint": args.checkpoint,
        "checkpoint_step": step,
        "mask_noops": mask_noops,
        **result.to_json(),
    }
    if args.json:
        _print_json(report)
    else:
        extra = "".join(f", {n} {name}" for name, n in _size_of(config.run.domain, resize).items())
        print(
            f"{config.run.agent} on {config.run.domain} task {config.run.task}{extra}, "
            f"{args.checkpoint} networks (step {step}): "
            f"success {result.success_rate:.3f}, return {result.mean_return:.2f}, "
            f"length {result.mean_length:.1f} over {result.episodes} episodes"
            + (
                f"; in {result.no_plan} of them the planner found no plan (counted as failures)"
                if result.no_plan
                else ""
            )
        )
    return 0


def _explain(args: argparse.Namespace) -> int:
    from hdreprel.watch import explain

    if args.steps is not None and args.steps < 1:
        raise ValueError(f"--steps must be at least 1, not {args.steps}")
    if args.maps < 1:
        raise ValueError(f"--maps must be at least 1, not {args.maps}")
    check_seeds("--seed", args.seed, args.maps if args.probe else 1)  # --probe: one per map
    if args.gif is not None:
        if args.probe:
            raise ValueError("--gif draws an episode; --probe runs none")
        explain.check_writable(args.gif)
    watched = explain.open_run(args.run, args.checkpoint, _resize(args))
    if args.probe:
        return _probe(watched, args)
    trace = explain.trace_episode(watched, args.seed, args.steps)
    if args.json:
        for line in trace.to_json_lines():
            print(line)
    else:
        sys.stdout.write(explain.format_trace(trace))
    if args.gif is not None:
        frames = explain.episode_frames(watched, trace)
        explain.write_gif(args.gif, frames, explain.frame_captions(trace))
        print(f"hdreprel: wrote {args.gif} ({len(frames)} frames)", file=sys.stderr)
    return 0


def _probe(watched: Any, args: argparse.Namespace) -> int:
    from hdreprel.watch.probe import probe

    result = probe(
        watched.agent, watched.env, args.maps, args.seed, watched.config.agent.mask_noops
    )
    if args.json:
        _print_json({"run": str(args.run), "checkpoint": args.checkpoint, **result.to_json()})
        return 0
    run = watched.config.run
    print(
        f"{run.agent} on {run.domain} task {run.task}, "
        f"{args.checkpoint} networks (step {watched.checkpoint_step}), {result.maps} fresh "
        f"maps from seed {result.seed}, the agent put on every cell it can stand on"
    )
    if not result.grounding:
        print("grounding network: none (the run trained without one)")
    for g in result.grounding:
        print(f"  grounding {g.field:<20} accuracy {g.accuracy:.3f} ({g.correct}/{g.pairs})")
    if not result.options:
        print("options: none (the baseline has no plan)")
    for o in result.options:
        share = f"{o.agreement:.3f} ({o.agree}/{o.pairs})" if o.pairs else "never in a plan here"
        print(f"  option {o.option:<12} greedy action on a shortest path to beta: {share}")
    return 0


def _experiment(args: argparse.Namespace) -> int:
    from hdreprel.grids.grid import load_grid

    grid = load_grid(args.grid)
    runs = grid.runs if args.tasks is None else grid.select(args.tasks)
    if args.num_cpus is not None and args.num_cpus < 1:
        raise ValueError(f"--num-cpus must be at least 1, not {args.num_cpus}")
    print(
        f"{grid.file}: {len(runs)} runs ({len({r.task.name for r in runs})} tasks), "
        f"{sum(r.config.run.steps for r in runs):,} environment steps in all",
        file=sys.stderr,
    )
    from hdreprel.envs.check import preflight
    from hdreprel.grids.experiment import check_folders, run_grid

    out = args.out or Path("runs") / grid.name
    results = args.results or Path("results") / grid.name
    check_folders(out, results)
    for domain, task in dict.fromkeys((r.config.run.domain, r.config.run.task) for r in runs):
        preflight(domain, task)  # imports the entry point; an env at odds never trains
    from hdreprel.runs.memory import check_memory

    for config in dict.fromkeys(r.config.replace(seed=0) for r in runs):  # as train will
        try:
            check_memory(config)
        except ValueError as e:
            raise ValueError(f"{grid.file}: task {config.run.task}, {config.run.agent}: {e}") from e
    if args.check:
        return 0
    result = run_grid(grid, out, results, args.address, args.num_cpus, not args.quiet, args.tasks)
    counts = {s: result.count(s) for s in ("finished", "failed", "skipped", "interrupted")}
    print(
        "hdreprel: grid "
        + ", ".join(f"{n} {s}" for s, n in counts.items() if n)
        + f" of {len(runs)} runs ({out}; results in {results})",
        file=sys.stderr,
    )
    if result.interrupted:
        print("hdreprel: run the same command again to resume", file=sys.stderr)
    return result.exit_status


def _report(args: argparse.Namespace) -> int:
    from hdreprel.grids.report import read_results, write_report

    results = read_results(args.runs)
    written = write_report(args.runs, args.out, args.readme, results)
    for name, why in results.damaged:  # results.md lists every run left out, these too
        _say(f"{args.runs / name}: not counted: {why}")
    for path in written:
        print(path)
    return 0


def _new_domain(args: argparse.Namespace) -> int:
    from hdreprel.scaffold import next_steps, write_domain

    for path in write_domain(args.name, args.dir):  # a ScaffoldError (a ValueError): exit 2
        print(f"wrote {path}")
    print(next_steps(args.name, args.dir), end="")
    return 0


def _size_of(domain: str, resize: Resize | None) -> dict[str, int]:
    """``{"passengers": 3}``: the size parameter an evaluation changed, and its value."""
    if resize is None:
        return {}
    size = load_declaration(domain).size
    assert size is not None  # load_run refused the flag otherwise
    return {size: resize.count}


def _print_json(value: dict[str, Any]) -> None:
    json.dump(value, sys.stdout, indent=2)
    sys.stdout.write("\n")


if __name__ == "__main__":
    sys.exit(main())
