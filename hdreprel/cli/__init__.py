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
import signal
import sys
import warnings
from collections.abc import Callable, Sequence
from typing import TextIO

from hdreprel.cli import domains, grids, runs
from hdreprel.cli.common import (
    EXIT_BAD_INPUT,
    EXIT_DOMAIN,
    EXIT_FAILED,
    EXIT_NO_PLAN,
    EXIT_RUN,
    LINE_LIMIT,
    Commands,
    say,
)
from hdreprel.declarations import DeclarationError
from hdreprel.envs.check import EnvironmentMismatch
from hdreprel.errors import CheckpointError, RunFinished, TrainingDiverged, TrainingInterrupted
from hdreprel.knowledge import (
    DomainLoadError,
    DomainWarning,
    MalformedFactError,
    NoPlanError,
    PrologError,
    UnknownOptionError,
    UnknownTaskError,
)

__all__ = [
    "EXIT_BAD_INPUT", "EXIT_DOMAIN", "EXIT_FAILED", "EXIT_NO_PLAN", "EXIT_RUN", "LINE_LIMIT",
    "main",
]  # fmt: skip

COMMANDS: dict[str, tuple[Callable[[Commands], None], Callable[[argparse.Namespace], int]]] = {
    "plan": (domains.add_plan_command, domains.plan),
    "abstraction": (domains.add_abstraction_command, domains.abstraction),
    "check": (domains.add_check_command, domains.check),
    "train": (runs.add_train_command, runs.train),
    "experiment": (grids.add_experiment_command, grids.experiment),
    "report": (grids.add_report_command, grids.report),
    "eval": (runs.add_eval_command, runs.evaluate),
    "explain": (runs.add_explain_command, runs.explain),
    "new-domain": (domains.add_new_domain_command, domains.new_domain),
}
"""Each command: what adds it to the parser, and what runs it (in ``--help``'s order)."""


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="hdreprel", description="Hybrid Deep RePReL: plans, abstractions and training."
    )
    sub = parser.add_subparsers(dest="command", required=True)
    for add, _ in COMMANDS.values():
        add(sub)
    return parser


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
            say(message)
        else:
            show(message, category, filename, lineno, file, line)

    return shown


def interrupted(command: str) -> str:
    """What a Ctrl-C that reached the command's top says: training has handlers of its own,
    so one that gets here came before it started."""
    return "interrupted before training started" if command == "train" else f"{command} interrupted"


def _command(argv: Sequence[str] | None) -> int:
    """The command ``argv`` asks for; its exit status."""
    args = _parser().parse_args(argv)
    try:
        return COMMANDS[args.command][1](args)
    except RunFinished as e:
        say(e)
        return 0
    except TrainingDiverged as e:
        say(e)
        return EXIT_FAILED
    except KeyboardInterrupt:  # outside training's own handlers
        print(f"\nhdreprel: {interrupted(args.command)}", file=sys.stderr)
        return 128 + signal.SIGINT
    except TrainingInterrupted as e:
        print(
            f"\nhdreprel: {e}; continue with: hdreprel train --out {e.checkpoint.parents[1]} "
            "--resume",
            file=sys.stderr,
        )
        return 128 + e.signum
    except ConnectionError as e:  # an unreachable Ray cluster
        say(e)
        return EXIT_BAD_INPUT
    except CheckpointError as e:
        say(e)
        return EXIT_RUN
    except (DomainLoadError, DeclarationError, EnvironmentMismatch) as e:
        say(e)
        return EXIT_DOMAIN
    except NoPlanError as e:
        say(e)
        return EXIT_NO_PLAN
    except (
        UnknownOptionError,
        UnknownTaskError,
        MalformedFactError,
        ValueError,
        FileNotFoundError,
    ) as e:
        say(e)
        return EXIT_BAD_INPUT
    except PrologError as e:
        say(e)
        return EXIT_DOMAIN
    except MemoryError as e:  # what memory_estimate did not foresee
        say(f"out of memory: {str(e) or 'an allocation failed'}")
        return EXIT_BAD_INPUT
