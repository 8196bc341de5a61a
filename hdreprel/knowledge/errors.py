"""The errors of the knowledge layer: every failed request to Prolog is one of these."""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING

from hdreprel.text import counted

if TYPE_CHECKING:
    from hdreprel.knowledge.values import Problem


class PrologError(RuntimeError):
    """A request to the Prolog knowledge layer failed."""


class DomainReplacedError(PrologError):
    """A Domain handle whose module was since loaded from another file."""


class DomainLoadError(PrologError):
    """A domain file has syntax errors, undefined predicates or inconsistent knowledge.

    ``problems`` lists its errors first, then any warnings it has besides."""

    def __init__(self, file: str, problems: Sequence[Problem]) -> None:
        self.file = file
        self.problems = tuple(problems)
        lines = "\n".join(f"  {p}" for p in self.problems)
        count = counted(len(self.problems), "problem")
        super().__init__(f"domain file {file} has {count}:\n{lines}")


class DomainWarning(UserWarning):
    """A domain file loads and can be used, but something in it does not do what it seems to
    (a D-FOCI statement for one grounding of a lifted option, whose literals that option's
    network never sees). ``load_domain`` warns once per problem; ``problem`` says where."""

    def __init__(self, problem: Problem) -> None:
        self.problem = problem
        super().__init__(str(problem))


class NoPlanError(PrologError):
    """The planner proved that no plan reaches the task from the given facts."""


class PlanTimeoutError(NoPlanError):
    """The planner found no plan within its time limit."""


class UnknownOptionError(PrologError, ValueError):
    """An option the domain does not define (``fly(p1)``)."""


class UnknownTaskError(PrologError, ValueError):
    """A task the domain does not define."""


class MalformedFactError(PrologError, ValueError):
    """A fact, option or task that is not well-formed ground Prolog text."""


class DeepTermError(PrologError):
    """A term of a reply nested deeper than the bridge writes (1,000: a rule of the domain
    file built it while planning). A request's own term that deep is a MalformedFactError."""


class QueryTimeoutError(PrologError):
    """A request (loading included) that ran past the engine's query time limit."""


ERROR_TYPES: dict[str, type[PrologError]] = {  # the bridge's error types
    "unknown_option": UnknownOptionError,
    "unknown_task": UnknownTaskError,
    "malformed_fact": MalformedFactError,
    "time_limit": QueryTimeoutError,
    "deep_term": DeepTermError,
}
