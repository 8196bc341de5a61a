"""What the commands of ``hdreprel`` share: exit statuses, the size flags, printing."""

from __future__ import annotations

import argparse
import json
import sys
from typing import Any, TypeAlias

from hdreprel.declarations import Resize, load_declaration

EXIT_NO_PLAN = 1
EXIT_BAD_INPUT = 2
EXIT_DOMAIN = 3
EXIT_RUN = 4
EXIT_FAILED = 5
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
"""What ``add_subparsers`` returns: each ``add_<name>_command`` adds its command to it."""


def add_size_arguments(parser: argparse.ArgumentParser, why: str = "") -> None:
    parser.add_argument("--size", type=int, metavar="N", help=SIZE_HELP + why)
    parser.add_argument("--passengers", type=int, metavar="N", help=PASSENGERS_HELP)


def resize_asked(args: argparse.Namespace) -> Resize | None:
    """What ``--size`` or ``--passengers`` asks for (None: neither was given)."""
    if args.size is not None and args.passengers is not None:
        raise ValueError("--size and --passengers both set the size: give one")
    if args.passengers is not None:
        return Resize(args.passengers, "passengers")
    return None if args.size is None else Resize(args.size)


def size_of(domain: str, resize: Resize | None) -> dict[str, int]:
    """``{"passengers": 3}``: the size parameter an evaluation changed, and its value."""
    if resize is None:
        return {}
    size = load_declaration(domain).size
    assert size is not None  # load_run refused the flag otherwise
    return {size: resize.count}


def print_json(value: dict[str, Any]) -> None:
    json.dump(value, sys.stdout, indent=2)
    sys.stdout.write("\n")


def say(message: object) -> None:
    """Print ``message`` on stderr as ``hdreprel: MESSAGE``, each line cut at LINE_LIMIT
    characters (an echoed request or term never floods the terminal)."""
    for i, line in enumerate(str(message).splitlines() or [""]):
        cut = len(line) - LINE_LIMIT
        shown = line if cut <= 0 else f"{line[:LINE_LIMIT]}... ({cut:,} more characters)"
        print(f"hdreprel: {shown}" if i == 0 else shown, file=sys.stderr)
