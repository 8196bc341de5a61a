"""A loaded domain file: plans, closures, option terminations and the observation layout.

>>> taxi = load_domain("taxi")
>>> taxi.plan(["at(p1,r)", "dest(p1,g)"], "deliver_all")
(Option(name='pick', args=('p1',)), Option(name='drop', args=('p1',)))
"""

from __future__ import annotations

import warnings
from collections.abc import Iterable
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path
from typing import Any

from hdreprel.declarations import domain_file
from hdreprel.knowledge.engine import get_engine
from hdreprel.knowledge.errors import (
    DomainLoadError,
    DomainReplacedError,
    DomainWarning,
    NoPlanError,
    PlanTimeoutError,
)
from hdreprel.knowledge.layout import ObservationLayout, layout_from_json
from hdreprel.knowledge.values import (
    Alternative,
    Change,
    Closure,
    Effects,
    Hindsight,
    Literal,
    Option,
    OptionStatus,
    PlanResult,
    Problem,
    Statement,
    StepExplanation,
)


def load_domain(domain: str | Path, trusted: bool = False) -> Domain:
    """Load a domain file (a bundled domain's name, or a path) and return its handle.

    Loading a file that declares the same module as one loaded before replaces it, and the
    old handle then refuses to answer (DomainReplacedError); a module name of the engine's is
    refused. Raises
    DomainLoadError, naming each file and line at fault, when the file does not load cleanly
    or its knowledge is inconsistent. A problem of kind ``warning`` does not stop the load:
    each is issued as a DomainWarning (``warnings.warn``, so every caller's user sees it;
    the ``hdreprel`` command prints them as ``hdreprel: FILE:LINE: warning: ...``) and kept
    in ``Domain.warnings``. The file is read whole before any of it loads, as the loader
    reads it: a syntax error or a term nested deeper than 1,000 is refused, and untrusted
    (the default) so is a directive, a clause of another module or an expansion hook. Once
    loaded, a clause body or ``{Goal}`` condition that does more than compute is refused
    (library(sandbox) refuses it, ``shell/1``, ``halt``, or it prints, reads, changes the
    database, ...), as is a ``static/1`` naming anything but the file's own facts and rules,
    and a ``default_slots/1`` that is not a positive integer. ``trusted=True`` lifts the
    directive and goal refusals for a file the user vouches for (prolog/domain.pl).
    """
    path = domain_file(domain)
    request: dict[str, Any] = {"op": "load", "file": str(path)}
    if trusted:
        request["trusted"] = True
    reply = get_engine().request(request)
    problems = [Problem(**p) for p in reply["problems"]]
    errors = [p for p in problems if p.kind == "error"]
    warned = tuple(p for p in problems if p.kind != "error")
    if errors:
        raise DomainLoadError(str(path), errors + list(warned))
    for problem in warned:
        warnings.warn(DomainWarning(problem), stacklevel=1)  # one place: shown once a process
    engine = get_engine()
    engine.files[reply["domain"]] = path
    return Domain(reply["domain"], path, warned)


_InputReply = tuple[tuple[int, ...], tuple[int, ...], tuple[int, ...]]
"""An option's input fields, latent fields and argument marks."""


def _option_text(option: Option | str) -> str:
    return str(option)


@dataclass(eq=False)
class Domain:
    """A loaded domain: plans, closures, option terminations and the observation layout.

    Closures and layouts are cached here, so asking again costs no Prolog call; planning
    and termination checks always ask Prolog, with the facts of the moment.
    """

    name: str
    file: Path
    warnings: tuple[Problem, ...] = ()
    """The problems of kind ``warning`` that loading found (it found no error)."""
    _closures: dict[str, Closure] = field(default_factory=dict, repr=False)
    _layouts: dict[int, ObservationLayout] = field(default_factory=dict, repr=False)
    _inputs: dict[tuple[str, int], _InputReply] = field(default_factory=dict, repr=False)
    _latent_layout: ObservationLayout | None = field(default=None, repr=False)
    _hindsight: dict[tuple[str, int], Hindsight | None] = field(default_factory=dict, repr=False)
    _outside: dict[tuple[str, int], tuple[str, ...]] = field(default_factory=dict, repr=False)

    def _request(self, op: str, **fields: Any) -> dict[str, Any]:
        engine = get_engine()
        loaded = engine.files.get(self.name)
        if loaded != self.file:
            raise DomainReplacedError(
                f"domain {self.name} of {self.file} was replaced by {loaded}, loaded after it "
                f"under the same module name; load {self.file} again to use it"
            )
        return engine.request({"op": op, "domain": self.name, **fields})

    @cached_property
    def _description(self) -> dict[str, Any]:
        return self._request("describe")

    @property
    def tasks(self) -> dict[str, str]:
        """The top-level tasks, name to description."""
        return {t["name"]: t["description"] for t in self._description["tasks"]}

    def can_end(self, task: str) -> bool:
        """Whether the methods of ``task`` say when it is done (one of them has no subtasks):
        then the plan from a state where it is done is empty. Craftworld's do not (a house
        on the map is no sign that one was built), so a plan there never is."""
        return any(t["ends"] for t in self._description["tasks"] if t["name"] == task)

    @property
    def options(self) -> tuple[str, ...]:
        """The lifted options, as ``name/arity``."""
        return tuple(f"{o['name']}/{o['arity']}" for o in self._description["options"])

    @property
    def events(self) -> tuple[str, ...]:
        """The events (event/4: what the environment changes by itself), as ``name/arity``."""
        return tuple(f"{e['name']}/{e['arity']}" for e in self._description["events"])

    @property
    def default_slots(self) -> int:
        """Object slots of the domain's default observation vector."""
        return int(self._description["default_slots"])

    def solve(
        self, facts: Iterable[str], task: str, time_limit: float = 1.0, explain: bool = False
    ) -> PlanResult:
        """Plan ``task`` from ``facts``: raises NoPlanError (none exists) or PlanTimeoutError."""
        reply = self._planned("plan", facts, task, time_limit, explain=explain)
        plan = tuple(_option(o) for o in reply["plan"])
        return PlanResult(plan, tuple(reply["expansion"]), float(reply["seconds"]))

    def alternatives(
        self, facts: Iterable[str], task: str, most: int, time_limit: float = 1.0
    ) -> tuple[tuple[Alternative, ...], bool]:
        """The first ``most`` distinct plans for ``task`` from ``facts``, in the planner's order
        (the first is ``plan``'s), each with its predicted contexts; and whether they are all
        there are (False: ``most`` or ``time_limit`` cut the search). Raises NoPlanError or
        PlanTimeoutError as ``solve`` does."""
        reply = self._planned("plans", facts, task, time_limit, max=most)
        found = tuple(
            Alternative(
                tuple(map(_option, p["options"])),
                tuple(tuple(c) for c in p["contexts"]),
                tuple(tuple((int(r), int(c)) for r, c in cells) for cells in p["cells"]),
                tuple((int(r), int(c)) for r, c in p["start"]),
            )
            for p in reply["plans"]
        )
        return found, bool(reply["complete"])

    def _planned(
        self, op: str, facts: Iterable[str], task: str, time_limit: float, **fields: Any
    ) -> dict[str, Any]:
        """A planning request's reply; NoPlanError or PlanTimeoutError where it found none."""
        if not time_limit > 0:
            raise ValueError(f"time_limit must be positive, not {time_limit!r}")
        reply = self._request(op, facts=list(facts), task=task, time_limit=time_limit, **fields)
        if reply["status"] == "no_plan":
            raise NoPlanError(f"no plan for {task} in {self.name} from the given facts")
        if reply["status"] == "time_limit_exceeded":
            raise PlanTimeoutError(f"no plan for {task} in {self.name} within {time_limit} s")
        return reply

    def plan(self, facts: Iterable[str], task: str, time_limit: float = 1.0) -> tuple[Option, ...]:
        """The plan, a tuple of ground options, for ``task`` from ``facts`` (replanning is the
        same call with the facts of the moment)."""
        return self.solve(facts, task, time_limit).plan

    def terminated(self, option: Option | str, facts: Iterable[str]) -> bool:
        """Whether beta(option) holds over ``facts``."""
        reply = self._request("terminated", option=_option_text(option), facts=list(facts))
        return bool(reply["terminated"])

    def terminated_in(
        self, option: Option | str, states: Iterable[Iterable[str]]
    ) -> tuple[bool, ...]:
        """Whether beta(option) holds over each of ``states`` (one Prolog call for all)."""
        listed = [list(facts) for facts in states]
        if not listed:
            return ()
        reply = self._request("terminated_in", option=_option_text(option), states=listed)
        return tuple(map(bool, reply["terminated"]))

    def option_status(self, option: Option | str, facts: Iterable[str]) -> OptionStatus:
        """Whether beta(option) holds over ``facts``, and whether its operator still applies
        (one Prolog call, made once per environment step by the executor)."""
        reply = self._request("option_status", option=_option_text(option), facts=list(facts))
        return OptionStatus(bool(reply["terminated"]), bool(reply["applicable"]))

    def groundings(
        self, facts: Iterable[str], known: Iterable[Option | str] = ()
    ) -> dict[Option, OptionStatus]:
        """The status over ``facts`` of every ground option whose operator applies there, and
        of each ground option in ``known`` (one Prolog call)."""
        reply = self._request(
            "groundings", facts=list(facts), known=[_option_text(o) for o in known]
        )
        return {
            Option(name, tuple(args)): OptionStatus(bool(done), bool(fits))
            for name, args, done, fits in reply["groundings"]
        }

    def moved(self, facts: Iterable[str]) -> dict[str, bool]:
        """Whether primitive actions may change each fact at any step (a latent fact a
        D-FOCI statement ``any : [action, ...] +1> img:F`` names: the agent's cell)."""
        listed = list(facts)
        moved = self._request("moved", facts=listed)["moved"]
        return dict(zip(listed, map(bool, moved), strict=True))

    def explain_step(self, before: Iterable[str], after: Iterable[str]) -> StepExplanation:
        """Whether the knowledge explains the change from the facts ``before`` a step to
        those ``after`` it (prolog/dynamics.pl says the rule), and if not, what it predicted."""
        reply = self._request("explain_step", before=list(before), after=list(after))
        best = reply["best"]
        return StepExplanation(
            bool(reply["explained"]),
            None if reply["option"] is None else _option(reply["option"]),
            tuple(map(_option, reply["events"])),
            tuple(
                Change(
                    c["fact"],
                    c["pattern"],
                    c["change"] == "added",
                    tuple(map(_option, c["others"])),
                    tuple((_option(b["option"]), b["condition"]) for b in c["blocked"]),
                )
                for c in reply["changes"]
            ),
            None
            if best is None
            else Effects(_option(best["option"]), tuple(best["deletes"]), tuple(best["adds"])),
        )

    def effects_unmet(
        self, option: Option | str, start: Iterable[str], facts: Iterable[str]
    ) -> tuple[str, ...]:
        """The effects of ``option`` (its operator bound over ``start``, the facts where it
        began) that do not hold over ``facts``, each as ``adds F`` or ``deletes F``."""
        reply = self._request(
            "effects_unmet", option=_option_text(option), start=list(start), facts=list(facts)
        )
        return tuple(f"{u['effect']}s {u['fact']}" for u in reply["unmet"])

    def closure(self, option: Option | str) -> Closure:
        """The relevant literals of an option (``drop(p1)``; ``drop(P)`` for the lifted one)."""
        key = _option_text(option)
        if key not in self._closures:
            reply = self._request("closure", option=key)
            self._closures[key] = _closure(reply)
        return self._closures[key]

    def lifted_closure(self, name: str, arity: int = 1) -> Closure:
        """The closure of a lifted option; its arguments appear as ``$1``, ``$2``, ..."""
        key = f"{name}/{arity}"
        if key not in self._closures:
            reply = self._request("lifted_closure", name=name, arity=arity)
            self._closures[key] = _closure(reply)
        return self._closures[key]

    def statements(self) -> tuple[Statement, ...]:
        """The domain's D-FOCI statements, in file order."""
        reply = self._request("statements")
        return tuple(
            Statement(
                s["id"], s["option"], tuple(s["influents"]), tuple(s["resultants"]), s["timing"]
            )
            for s in reply["statements"]
        )

    def layout(self, slots: int | None = None) -> ObservationLayout:
        """The observation layout for ``slots`` object slots (default: the domain's)."""
        n = self.default_slots if slots is None else slots
        if n not in self._layouts:
            self._layouts[n] = layout_from_json(self._request("layout", slots=n))
        return self._layouts[n]

    def latent_layout(self) -> ObservationLayout:
        """How a grounding network encodes the domain's latent facts (latent_field/1 of the
        domain file; size 0 when it declares none). Its ``encode`` turns the facts of a
        state into the values the network learns to read off the image."""
        if self._latent_layout is None:
            self._latent_layout = layout_from_json(self._request("latent_layout"))
        return self._latent_layout

    def input_fields(self, option: Option | str, slots: int | None = None) -> tuple[int, ...]:
        """The observation fields that form ``option``'s structured input, role-first."""
        return self._input_reply(option, slots)[0]

    def latent_fields(self, option: Option | str) -> tuple[int, ...]:
        """The fields of ``latent_layout()`` that the ``img:`` literals of ``option``'s
        closure name (the same for every grounding of a lifted option)."""
        return self._input_reply(option, None)[1]

    def argument_marks(self, option: Option | str, slots: int | None = None) -> tuple[int, ...]:
        """One 0/1 per field that ``option``'s input selects through a template mentioning
        no argument: 1 where that field is also an argument's (observation:
        option_argument_marks/4; go_to(axe) reads every object, the axe's fields among them)."""
        return self._input_reply(option, slots)[2]

    def _input_reply(self, option: Option | str, slots: int | None) -> _InputReply:
        n = self.default_slots if slots is None else slots
        key = (_option_text(option), n)
        if key not in self._inputs:
            reply = self._request("input_fields", option=key[0], slots=n)
            self._inputs[key] = (
                tuple(reply["fields"]),
                tuple(reply["latent"]),
                tuple(reply["marks"]),
            )
        return self._inputs[key]

    def outside_input(self, option: Option | str, slots: int | None = None) -> tuple[str, ...]:
        """The texts of the literals of ``option``'s closure that the network of its lifted
        option does not see: neither its input fields nor its latent fields stand for them
        (observation:option_unseen_literals/4). One network serves every grounding, with
        the input of the lifted closure, so a literal only a statement for some groundings
        brings in (``go_to(door) : [...] -> reward``) is one; () for a lifted option."""
        n = self.default_slots if slots is None else slots
        key = (_option_text(option), n)
        if key not in self._outside:
            reply = self._request("outside_input", option=key[0], slots=n)
            self._outside[key] = tuple(reply["literals"])
        return self._outside[key]

    def hindsight(self, option: Option | str, slots: int | None = None) -> Hindsight | None:
        """How ``option``'s subgoal can be relabelled in hindsight (go_to(axe): the agent's
        latent field, the axe's instance slots); None where the domain file does not allow
        it (observation:option_hindsight/8)."""
        n = self.default_slots if slots is None else slots
        key = (_option_text(option), n)
        if key not in self._hindsight:
            reply = self._request("hindsight", option=key[0], slots=n)
            latent = reply["latent"]
            self._hindsight[key] = (
                None
                if latent is None
                else Hindsight(
                    latent,
                    tuple(reply["fields"]),
                    tuple(frozenset(c) for c in reply["unless"]),
                    frozenset(reply["only"]),
                    bool(reply["drawn"]),
                )
            )
        return self._hindsight[key]

    def fact_kinds(self, facts: Iterable[str], slots: int | None = None) -> dict[str, str]:
        """Each fact's place in the domain's vocabulary: ``structured`` (the vector encodes
        it), ``latent`` (only the image shows it), ``derived``, ``static`` or ``unknown``."""
        n = self.default_slots if slots is None else slots
        listed = list(facts)
        kinds = self._request("fact_kinds", facts=listed, slots=n)["kinds"]
        return dict(zip(listed, kinds, strict=True))


def _option(reply: dict[str, Any]) -> Option:
    return Option(reply["name"], tuple(reply["args"]))


def _closure(reply: dict[str, Any]) -> Closure:
    literals = tuple(
        Literal(lit["text"], lit["kind"], tuple(lit["fields"])) for lit in reply["literals"]
    )
    return Closure(
        reply["option"]["text"], literals, tuple(reply.get("fired", ())), reply["ground"]
    )
