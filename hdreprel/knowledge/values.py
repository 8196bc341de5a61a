"""What the knowledge layer answers with: small frozen values, no Prolog in them."""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple


@dataclass(frozen=True)
class Problem:
    """One problem a domain file has, where it is.

    ``kind`` is ``error`` (the file is not to be used: load_domain raises DomainLoadError) or
    ``warning`` (it loads, and load_domain issues a DomainWarning)."""

    kind: str
    file: str
    line: int
    message: str

    def __str__(self) -> str:
        where = f"{self.file}:{self.line}" if self.line else self.file
        return f"{where}: {self.kind}: {self.message}"


@dataclass(frozen=True)
class Option:
    """A ground option of a plan, ``pick(p1)``: the name of its operator and its arguments."""

    name: str
    args: tuple[str, ...]

    @property
    def lifted(self) -> str:
        """The lifted option this grounds, as ``name/arity``; one RL agent serves each."""
        return f"{self.name}/{len(self.args)}"

    def __str__(self) -> str:
        return f"{self.name}({','.join(self.args)})" if self.args else self.name


@dataclass(frozen=True)
class Literal:
    """A literal template of a closure, e.g. ``at(p1,_)``.

    ``kind`` is ``action``, ``latent`` (an ``img:`` literal, grounded by the image embedding),
    ``structured`` (``fields`` are the observation fields that encode it), ``derived``,
    ``static`` or ``unknown``.
    """

    text: str
    kind: str
    fields: tuple[int, ...] = ()

    @property
    def latent(self) -> bool:
        return self.kind == "latent"

    def __str__(self) -> str:
        return self.text


@dataclass(frozen=True)
class Closure:
    """The relevant literals of an option, and the D-FOCI statements that produced them."""

    option: str
    literals: tuple[Literal, ...]
    fired: tuple[int, ...] = ()
    ground: bool = True
    """False for a lifted option (``drop(P)``: its arguments are roles)."""

    @property
    def texts(self) -> frozenset[str]:
        return frozenset(lit.text for lit in self.literals)

    @property
    def latent(self) -> tuple[Literal, ...]:
        return tuple(lit for lit in self.literals if lit.latent)

    @property
    def structured(self) -> tuple[Literal, ...]:
        return tuple(lit for lit in self.literals if lit.kind == "structured")


@dataclass(frozen=True)
class Statement:
    """One D-FOCI statement of a domain file, written back as text."""

    id: int
    option: str
    influents: tuple[str, ...]
    resultants: tuple[str, ...]
    timing: str

    def __str__(self) -> str:
        arrow = "+1>" if self.timing == "next" else "->"
        return f"{self.option} : [{', '.join(self.influents)}] {arrow} {', '.join(self.resultants)}"


class Hindsight(NamedTuple):
    """Where an option's subgoal lives, for hindsight relabelling (hdreprel.agents.hindsight)."""

    latent: int
    """the latent field (of ``Domain.latent_layout``) that holds the agent's cell"""
    fields: tuple[int, ...]
    """the vector fields of the option argument that beta compares with it"""
    unless: tuple[frozenset[str], ...]
    """sets of facts under which reaching the argument's cell has another effect too (a
    state where one holds is not relabelled)"""
    only: frozenset[str] = frozenset()
    """facts that must all hold in a state for it to be relabelled: where they do, the
    argument steers nothing (Craftworld's rock, with a hammer in hand); empty for an argument
    that never steers"""
    drawn: bool = False
    """the image draws the argument on its cell: a relabelled observation moves its pixel"""


class OptionStatus(NamedTuple):
    """Where a running option stands: its termination condition holds, its operator's
    preconditions (the plan's assumptions) still hold."""

    terminated: bool
    applicable: bool


@dataclass(frozen=True)
class PlanResult:
    """A plan and how the planner found it: the methods used, the search time."""

    plan: tuple[Option, ...]
    expansion: tuple[str, ...]
    seconds: float


@dataclass(frozen=True)
class Effects:
    """An operator grounding's STRIPS effects, written back as text."""

    option: Option
    deletes: tuple[str, ...]
    adds: tuple[str, ...]


@dataclass(frozen=True)
class Change:
    """A fact one environment step changed, which the knowledge does not explain."""

    fact: str
    pattern: str
    """the fact with every argument a variable (``watered(_)``): what repeats are counted by"""
    added: bool
    """True: it became true; False: it became false"""
    others: tuple[Option, ...]
    """applicable operator groundings that would explain this fact alone"""
    blocked: tuple[tuple[Option, str], ...]
    """operator or event groundings whose effects name it but whose conditions did not
    hold: each with its first condition that failed"""


@dataclass(frozen=True)
class StepExplanation:
    """What the knowledge says of one step's change of facts (prolog/dynamics.pl)."""

    explained: bool
    option: Option | None = None
    """the operator grounding whose effects cover the change (None: events or moved facts
    alone do, or it is unexplained)"""
    events: tuple[Option, ...] = ()
    """the events (event/4) that took part of the change, as name and arguments"""
    changes: tuple[Change, ...] = ()
    """what is unexplained (empty where it is explained)"""
    best: Effects | None = None
    """the applicable grounding that covers most of an unexplained change (None: none
    covers any of it)"""


@dataclass(frozen=True)
class Alternative:
    """One of the plans the planner finds for a task, with what it predicts along it."""

    plan: tuple[Option, ...]
    contexts: tuple[tuple[str, ...], ...]
    """per option, the facts of the planner's predicted state before it that name its
    arguments, written with roles (``at(P1,r)``, ``dest(P1,g)`` for ``pick(p1)``)"""
    cells: tuple[tuple[tuple[int, int], ...], ...] = ()
    """per option, the cells (row, col) those facts hold, in their order: where its
    argument is (``go_to(mail)``: the mail's cell); none for taxi's depots"""
    start: tuple[tuple[int, int], ...] = ()
    """the cells the latent facts hold before the first option: where the agent starts"""
