"""The bridge to SWI-Prolog: the only module that imports pyswip.

One embedded Prolog engine serves the whole process (pyswip allows no other), started on first
use and driven only from the thread that started it. Every call is one JSON request through
``bridge:handle/2`` (prolog/bridge.pl), made with string buffers released and the query closed
in all cases, so no call leaks memory or leaves a query open, and no Prolog error reaches the
tracer. Results come back as the small frozen dataclasses below.

    >>> taxi = load_domain("taxi")
    >>> taxi.plan(["at(p1,r)", "dest(p1,g)"], "deliver_all")
    (Option(name='pick', args=('p1',)), Option(name='drop', args=('p1',)))
"""

from __future__ import annotations

import ctypes
import json
import threading
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np
import numpy.typing as npt

from hdreprel.domains import domain_file
from hdreprel.paths import prolog_dir

# --- errors --------------------------------------------------------------------------------


class PrologError(RuntimeError):
    """A request to the Prolog knowledge layer failed."""


class DomainReplacedError(PrologError):
    """A Domain handle whose module was since loaded from another file."""


class DomainLoadError(PrologError):
    """A domain file has syntax errors, undefined predicates or inconsistent knowledge."""

    def __init__(self, file: str, problems: Sequence[Problem]) -> None:
        self.file = file
        self.problems = tuple(problems)
        lines = "\n".join(f"  {p}" for p in self.problems)
        super().__init__(f"domain file {file} has {len(self.problems)} problem(s):\n{lines}")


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


class QueryTimeoutError(PrologError):
    """A request (loading included) that ran past the engine's query time limit."""


_ERROR_TYPES: dict[str, type[PrologError]] = {
    "unknown_option": UnknownOptionError,
    "unknown_task": UnknownTaskError,
    "malformed_fact": MalformedFactError,
    "time_limit": QueryTimeoutError,
}

# --- values --------------------------------------------------------------------------------


@dataclass(frozen=True)
class Problem:
    """One problem a domain file has, where it is."""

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
    """Where an option's subgoal lives, for hindsight relabelling (hdreprel.hindsight)."""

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
class Field:
    """One field of an observation vector, as its domain file declares it."""

    index: int
    offset: int
    width: int
    codec: str
    entries: tuple[str, ...]
    held: str = ""

    @property
    def scale(self) -> int:
        return int(self.entries[1]) if self.codec == "cell" else 1

    def decode(self, block: npt.ArrayLike) -> frozenset[str]:
        """The facts this field's entries ``block`` (``width`` values) say hold."""
        b = np.asarray(block, dtype=np.float64)
        if self.codec in ("flag", "one_hot"):
            return frozenset(e for e, x in zip(self.entries, b, strict=True) if x > 0.5)
        if self.codec == "cell":
            if np.all(b < 0):
                return frozenset({self.held})
            if np.any(b > 0):
                r, c = (round(float(x) * self.scale) - 1 for x in b)
                return frozenset({self.entries[0].replace("'$CELL'", f"cell({r},{c})")})
        return frozenset()


@dataclass(frozen=True)
class ObservationLayout:
    """How a domain's object vector encodes its structured facts (domain file's
    observation_field/2), usable with no further Prolog call: decode a vector into facts,
    encode facts into a vector, and turn field indices into vector entry indices."""

    size: int
    fields: tuple[Field, ...]

    def entries(self, field_indices: Iterable[int]) -> npt.NDArray[np.int64]:
        """The vector entries of the given fields, in the given order."""
        idx = [
            i
            for f in field_indices
            for i in range(self.fields[f].offset, self.fields[f].offset + self.fields[f].width)
        ]
        return np.asarray(idx, dtype=np.int64)

    def decode(self, vector: npt.ArrayLike) -> frozenset[str]:
        """The structured facts a vector encodes (canonical text, ``at(p1,r)``)."""
        v = np.asarray(vector, dtype=np.float64)
        if v.shape != (self.size,):
            raise ValueError(f"vector of shape {v.shape} for a layout of size {self.size}")
        facts: set[str] = set()
        for f in self.fields:
            facts |= f.decode(v[f.offset : f.offset + f.width])
        return frozenset(facts)

    def encode(self, facts: Iterable[str]) -> npt.NDArray[np.float32]:
        """The vector of the given facts (facts the layout does not encode are ignored);
        instances of a cell field are filled in sorted order of their facts."""
        pending = set(facts)
        v = np.zeros(self.size, dtype=np.float32)
        for f in self.fields:
            if f.codec in ("flag", "one_hot"):
                for k, e in enumerate(f.entries):
                    if e in pending:
                        v[f.offset + k] = 1.0
            elif f.codec == "cell":
                prefix = f.entries[0].split("'$CELL'")[0]
                if f.held in pending:
                    pending.discard(f.held)
                    v[f.offset : f.offset + 2] = -1.0
                    continue
                mine = sorted(x for x in pending if x.startswith(prefix + "cell("))
                if mine:
                    pending.discard(mine[0])
                    r, c = (int(n) for n in mine[0][len(prefix) + 5 : -2].split(","))
                    v[f.offset] = (r + 1) / f.scale
                    v[f.offset + 1] = (c + 1) / f.scale
        return v


# --- the engine --------------------------------------------------------------------------------


class _Engine:
    """The process's one embedded Prolog engine. Not for use outside this module."""

    def __init__(self) -> None:
        from pyswip import Prolog, core

        self._core = core
        self._thread = threading.get_ident()
        self.files: dict[str, Path] = {}
        """The file each domain module was last loaded from."""
        self.query_limit = DEFAULT_QUERY_LIMIT
        """Seconds any one request may take (set_query_time_limit)."""
        prolog = Prolog()
        mark_t = ctypes.c_void_p
        lib = core._lib
        self._mark_t = mark_t
        self._mark = lib.PL_mark_string_buffers
        self._mark.argtypes = [ctypes.POINTER(mark_t)]
        self._mark.restype = None
        self._release = lib.PL_release_string_buffers_from_mark
        self._release.argtypes = [mark_t]
        self._release.restype = None
        self._get_nchars = lib.PL_get_nchars
        self._get_nchars.argtypes = [
            core.term_t,
            ctypes.POINTER(ctypes.c_size_t),
            ctypes.POINTER(ctypes.c_char_p),
            ctypes.c_uint,
        ]
        self._get_nchars.restype = ctypes.c_int
        # The first calls set up the engine: the path goes as an argument, never inside code.
        bridge = str(prolog_dir() / "bridge.pl")
        for goal in (
            "set_prolog_flag(debug_on_error, false)",
            f"use_module({_quote_atom(bridge)})",
            "bridge:bridge_setup",
        ):
            if not list(prolog.query(goal)):
                raise PrologError(f"could not start the Prolog bridge ({goal} failed)")
        self._handle = core.PL_predicate(b"handle", 2, b"bridge")

    def request(self, payload: dict[str, Any]) -> dict[str, Any]:
        """Send one request to bridge:handle/2 and return its decoded reply."""
        if threading.get_ident() != self._thread:
            raise PrologError(
                "the Prolog engine may only be used from the thread that started it "
                "(pyswip is not thread-safe); use a process per worker instead"
            )
        c = self._core
        data = json.dumps({**payload, "query_limit": self.query_limit}).encode()
        mark = self._mark_t()
        self._mark(ctypes.byref(mark))
        fid = c.PL_open_foreign_frame()
        try:
            args = c.PL_new_term_refs(2)
            c.PL_put_chars(args, c.PL_STRING | c.REP_UTF8, len(data), data)
            qid = c.PL_open_query(None, c.PL_Q_CATCH_EXCEPTION | c.PL_Q_NODEBUG, self._handle, args)
            try:
                if not c.PL_next_solution(qid):
                    raise PrologError(f"bridge:handle/2 failed on {payload.get('op')!r}")
                text = ctypes.c_char_p()
                length = ctypes.c_size_t()
                flags = c.CVT_STRING | c.REP_UTF8 | c.BUF_STACK
                if not self._get_nchars(args + 1, ctypes.byref(length), ctypes.byref(text), flags):
                    raise PrologError("bridge:handle/2 did not reply with a string")
                reply_text = ctypes.string_at(text, length.value).decode()
            finally:
                c.PL_cut_query(qid)
        finally:
            c.PL_discard_foreign_frame(fid)
            self._release(mark)
        reply: dict[str, Any] = json.loads(reply_text)
        error = reply.get("error")
        if error is not None:
            cls = _ERROR_TYPES.get(error["type"], PrologError)
            raise cls(error["message"])
        return reply


def _quote_atom(text: str) -> str:
    """``text`` written as a quoted Prolog atom (safe for any path, apostrophes included)."""
    return "'" + text.replace("\\", "\\\\").replace("'", "\\'") + "'"


_engine: _Engine | None = None

DEFAULT_QUERY_LIMIT = 30.0


def set_query_time_limit(seconds: float) -> None:
    """Bound every later request to the engine (loading a domain, a closure, a termination
    check) to ``seconds``; past it the request raises QueryTimeoutError. A plan request gets
    its planner time limit on top. The default is DEFAULT_QUERY_LIMIT."""
    if not (isinstance(seconds, (int, float)) and 0 < seconds < float("inf")):
        raise ValueError(
            f"the query time limit must be a positive number of seconds, not {seconds!r}"
        )
    _get_engine().query_limit = float(seconds)


def _get_engine() -> _Engine:
    # pyswip embeds one engine per process; this is that one, started on first use.
    global _engine
    if _engine is None:
        _engine = _Engine()
    return _engine


# --- domains --------------------------------------------------------------------------------------


def load_domain(domain: str | Path, trusted: bool = False) -> Domain:
    """Load a domain file (a bundled domain's name, or a path) and return its handle.

    Loading a file that declares the same module as one loaded before replaces it, and the
    old handle then refuses to answer (DomainReplacedError); a module name of the engine's is
    refused. Raises
    DomainLoadError, naming each file and line at fault, when the file does not load cleanly
    or its knowledge is inconsistent. Untrusted (the default), a file with a directive, a
    clause of another module or an expansion hook is refused before any of it loads, and a
    clause body or ``{Goal}`` condition that library(sandbox) finds unsafe (``shell/1``,
    ``halt``) is refused once loaded; ``trusted=True`` lifts both for a file the user vouches
    for (prolog/domain.pl).
    """
    path = domain_file(domain)
    request: dict[str, Any] = {"op": "load", "file": str(path)}
    if trusted:
        request["trusted"] = True
    reply = _get_engine().request(request)
    problems = [Problem(**p) for p in reply["problems"]]
    if problems:
        raise DomainLoadError(str(path), problems)
    engine = _get_engine()
    engine.files[reply["domain"]] = path
    return Domain(reply["domain"], path)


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
    _closures: dict[str, Closure] = field(default_factory=dict, repr=False)
    _layouts: dict[int, ObservationLayout] = field(default_factory=dict, repr=False)
    _inputs: dict[tuple[str, int], _InputReply] = field(default_factory=dict, repr=False)
    _latent_layout: ObservationLayout | None = field(default=None, repr=False)
    _hindsight: dict[tuple[str, int], Hindsight | None] = field(default_factory=dict, repr=False)

    def _request(self, op: str, **fields: Any) -> dict[str, Any]:
        engine = _get_engine()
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

    @property
    def options(self) -> tuple[str, ...]:
        """The lifted options, as ``name/arity``."""
        return tuple(f"{o['name']}/{o['arity']}" for o in self._description["options"])

    @property
    def default_slots(self) -> int:
        """Object slots of the domain's default observation vector."""
        return int(self._description["default_slots"])

    def solve(
        self, facts: Iterable[str], task: str, time_limit: float = 1.0, explain: bool = False
    ) -> PlanResult:
        """Plan ``task`` from ``facts``: raises NoPlanError (none exists) or PlanTimeoutError."""
        if not time_limit > 0:
            raise ValueError(f"time_limit must be positive, not {time_limit!r}")
        reply = self._request(
            "plan", facts=list(facts), task=task, time_limit=time_limit, explain=explain
        )
        if reply["status"] == "no_plan":
            raise NoPlanError(f"no plan for {task} in {self.name} from the given facts")
        if reply["status"] == "time_limit_exceeded":
            raise PlanTimeoutError(f"no plan for {task} in {self.name} within {time_limit} s")
        plan = tuple(Option(o["name"], tuple(o["args"])) for o in reply["plan"])
        return PlanResult(plan, tuple(reply["expansion"]), float(reply["seconds"]))

    def plan(self, facts: Iterable[str], task: str, time_limit: float = 1.0) -> tuple[Option, ...]:
        """The plan, a tuple of ground options, for ``task`` from ``facts`` (replanning is the
        same call with the facts of the moment)."""
        return self.solve(facts, task, time_limit).plan

    def terminated(self, option: Option | str, facts: Iterable[str]) -> bool:
        """Whether beta(option) holds over ``facts``."""
        reply = self._request("terminated", option=_option_text(option), facts=list(facts))
        return bool(reply["terminated"])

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
            self._layouts[n] = _layout(self._request("layout", slots=n))
        return self._layouts[n]

    def latent_layout(self) -> ObservationLayout:
        """How a grounding network encodes the domain's latent facts (latent_field/1 of the
        domain file; size 0 when it declares none). Its ``encode`` turns the facts of a
        state into the values the network learns to read off the image."""
        if self._latent_layout is None:
            self._latent_layout = _layout(self._request("latent_layout"))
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


def _layout(reply: dict[str, Any]) -> ObservationLayout:
    fields = tuple(
        Field(
            f["index"],
            f["offset"],
            f["width"],
            f["codec"],
            tuple(str(e) for e in f["entries"]),
            f["held"],
        )
        for f in reply["fields"]
    )
    return ObservationLayout(int(reply["size"]), fields)


def _closure(reply: dict[str, Any]) -> Closure:
    literals = tuple(
        Literal(lit["text"], lit["kind"], tuple(lit["fields"])) for lit in reply["literals"]
    )
    return Closure(
        reply["option"]["text"], literals, tuple(reply.get("fired", ())), reply["ground"]
    )
