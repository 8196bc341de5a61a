"""The contract of ``hdreprel check``, one observation at a time: what a domain's environment
must return at every reset and step for its domain file to describe it (docs/environments.md).

:class:`Contract` checks the observation, ``info["facts"]`` against the declared fields and
latent facts, the action mask and the goal; :class:`Findings` keeps the first
:class:`Disagreement` of each kind and counts the rest. Stepping the environment, pickling it
and running Gymnasium's checker are :mod:`hdreprel.envs.check`'s. No torch here.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import dataclass, replace
from typing import Any

import gymnasium
import numpy as np
from numpy.typing import NDArray

from hdreprel.envs.base import IMAGE_SCALE, image_codes
from hdreprel.knowledge import Domain, MalformedFactError, NoPlanError
from hdreprel.knowledge.errors import PlanTimeoutError
from hdreprel.knowledge.layout import Field, ObservationLayout
from hdreprel.text import counted, plural

PLAN_SECONDS = 5.0
"""The planner's time for each reset and terminal state the check plans from."""


@dataclass(frozen=True)
class Disagreement:
    """One way an environment breaks its domain's contract, where it was first seen."""

    task: str
    seed: int | None
    """the reset seed of the episode (None: before any episode)"""
    step: int | None
    """the step within that episode (0: the reset)"""
    what: str
    """the field or key it concerns: ``field 0 at(p1,_)``, ``info["facts"]``, ``image``, ..."""
    message: str
    more: int = 0
    """how many later observations (resets and steps) showed the same disagreement"""
    file: str | None = None
    """``file:line`` of the environment's code at fault, where a call of it raised, hung or
    exited (None: the domain file or the declaration is the file to look at first)"""

    def __str__(self) -> str:
        where = f"task {self.task}"
        if self.seed is not None:
            where += f", seed {self.seed}, step {self.step}"
        again = f" (and at {counted(self.more, 'later observation')})" if self.more else ""
        return f"{where}: {self.what}: {self.message}{again}"


def observation_slots(env: gymnasium.Env[Any, Any], domain: Domain) -> int:
    """The object slots of ``env``'s vector: its ``slots`` attribute where it has one (taxi's
    passengers), else the domain file's default_slots/1."""
    return int(getattr(env.unwrapped, "slots", domain.default_slots))


class Findings:
    """Disagreements of one task, the first of each ``what`` kept and the rest counted."""

    def __init__(self, task: str) -> None:
        self.task = task
        self.first: dict[tuple[str, str], Disagreement] = {}
        self.more: dict[tuple[str, str], int] = {}
        self.last: dict[tuple[str, str], tuple[int | None, int | None]] = {}
        self.seed: int | None = None
        self.step: int | None = None

    def add(self, what: str, message: str, kind: str = "", file: str | None = None) -> None:
        """Record a disagreement about ``what``; ``kind`` tells apart several about one;
        ``file`` is the user's code at fault, where it is known (``file:line``)."""
        key = (what, kind)
        if key not in self.first:
            self.first[key] = Disagreement(
                self.task, self.seed, self.step, what, message, file=file
            )
            self.last[key] = (self.seed, self.step)
        elif self.last[key] != (self.seed, self.step):
            self.last[key] = (self.seed, self.step)
            self.more[key] = self.more.get(key, 0) + 1

    def result(self) -> tuple[Disagreement, ...]:
        return tuple(replace(d, more=self.more.get(k, 0)) for k, d in self.first.items())


class Contract:
    """The checks of one task's observations, made as the episodes go."""

    def __init__(
        self, domain: Domain, env: gymnasium.Env[Any, Any], goal: str, found: Findings
    ) -> None:
        self.domain, self.goal, self.found = domain, goal, found
        self.broken = False
        """a disagreement that makes every later step meaningless (no vector, a wrong length)"""
        space = env.observation_space
        self.image_shape: tuple[int, ...] | None = None
        self.vector_shape: tuple[int, ...] | None = None
        if not (isinstance(space, gymnasium.spaces.Dict) and {"image", "objects"} <= set(space)):
            self._fatal(
                "observation_space", f"must be a Dict of 'image' and 'objects', not {space}"
            )
        else:
            self.image_shape = space["image"].shape
            self.vector_shape = space["objects"].shape
        action_space = env.action_space
        if not isinstance(action_space, gymnasium.spaces.Discrete):
            self._fatal("action_space", f"must be Discrete(n), not {action_space}")
            self.actions = 1
        else:
            self.actions = int(action_space.n)
        self.slots = observation_slots(env, domain)
        self.layout: ObservationLayout = domain.layout(self.slots)
        if self.vector_shape is not None and self.vector_shape != (self.layout.size,):
            self._fatal(
                "observation_space['objects']",
                f"has shape {self.vector_shape}, but observation_field/2 of "
                f"{domain.file.name} declares {counted(self.layout.size, 'entry', 'entries')}",
            )
        self.latent = domain.latent_layout()
        if self.image_shape is not None and len(self.image_shape) == 3:
            for f in self.latent.fields:
                if f.codec == "cell" and self.image_shape[1:] != (f.scale, f.scale):
                    self.found.add(
                        f"latent_field {f.template}",
                        f"names a {f.scale}x{f.scale} grid, one pixel per cell, but the image "
                        f"is {self.image_shape[1]}x{self.image_shape[2]}",
                    )
        self.kinds: dict[str, str] = {}
        self.legal: NDArray[np.int64] = np.arange(self.actions)
        """the actions the last mask allowed, which the next random action is drawn from"""
        self.decoded: dict[bytes, frozenset[str]] = {}
        self.masks: dict[tuple[str, tuple[int, ...], bytes], NDArray[np.int64]] = {}
        self.images: dict[bytes, tuple[frozenset[str], int | None, int | None]] = {}

    def _fatal(self, what: str, message: str) -> None:
        self.found.add(what, message)
        self.broken = True

    # -- what every observation must satisfy ---------------------------------------------------

    def reset(self, obs: Any, info: Any) -> frozenset[str] | None:
        """Check a reset's observation; its facts (None where they are not a set of texts)."""
        facts = self._observation(obs, info)
        if facts is not None:
            self._goal(facts, done=False)
        return facts

    def step(
        self, obs: Any, reward: Any, terminated: Any, truncated: Any, info: Any
    ) -> frozenset[str] | None:
        """Check a step's outcome; its facts (None where they are not a set of texts)."""
        for name, value in (("terminated", terminated), ("truncated", truncated)):
            if not isinstance(value, (bool, np.bool_)):
                self.found.add(name, f"must be a bool, not {value!r}")
        try:
            finite = np.isfinite(float(reward))
        except (TypeError, ValueError):
            finite = False
        if not finite:
            self.found.add("reward", f"must be a finite number, not {reward!r}")
        facts = self._observation(obs, info)
        if facts is not None and terminated:
            self._goal(facts, done=True)
        return facts

    def _observation(self, obs: Any, info: Any) -> frozenset[str] | None:
        if not isinstance(info, Mapping):
            self._fatal("info", f"must be a dict, not {_kind_of(info)}")
            return None
        self._mask(info.get("action_mask"))
        image, vector = self._arrays(obs)
        facts = self._facts(info.get("facts"))
        if facts is None or self.broken:
            return None
        if vector is not None:
            self._vector(vector, facts)
        if image is not None:
            self._image(image, facts)
        return facts

    def _arrays(self, obs: Any) -> tuple[NDArray[Any] | None, NDArray[Any] | None]:
        if not isinstance(obs, Mapping):
            self._fatal(
                "observation",
                f"must be a dict with the keys 'image' and 'objects', not {_kind_of(obs)}",
            )
            return None, None
        if not {"image", "objects"} <= set(obs):
            keys = ", ".join(map(repr, obs)) or "none"
            self._fatal("observation", f"must have the keys 'image' and 'objects', not {keys}")
            return None, None
        arrays = []
        for key, shape in (("image", self.image_shape), ("objects", self.vector_shape)):
            value = obs[key]
            if not isinstance(value, np.ndarray) or value.dtype != np.float32:
                kind = getattr(value, "dtype", type(value).__name__)
                self._fatal(f"observation['{key}']", f"must be a float32 array, not {kind}")
                return None, None
            if value.shape != shape:
                self._fatal(
                    f"observation['{key}']",
                    f"has shape {value.shape}, observation_space says {shape}",
                )
                return None, None
            arrays.append(value)
        return arrays[0], arrays[1]

    def _facts(self, facts: Any) -> frozenset[str] | None:
        if not isinstance(facts, (frozenset, set)) or not all(isinstance(f, str) for f in facts):
            self._fatal('info["facts"]', f"must be a frozenset of fact texts, not {facts!r}")
            return None
        new = [f for f in facts if f not in self.kinds]
        if new:
            self._learn_kinds(new)
        for fact in sorted(facts):
            kind = self.kinds[fact]
            if kind == "unknown":
                self.found.add(
                    'info["facts"]',
                    f"{fact} is in none of {self.domain.file.name}'s observation_field/2, "
                    "latent/1, derived/2 or static/1",
                    fact,
                )
            elif kind.startswith("malformed"):
                self.found.add('info["facts"]', f"{fact!r} {kind}", fact)
        return frozenset(facts)

    def _learn_kinds(self, facts: list[str]) -> None:
        try:
            self.kinds.update(self.domain.fact_kinds(facts, self.slots))
        except MalformedFactError:  # find the one at fault
            for fact in facts:
                try:
                    self.kinds.update(self.domain.fact_kinds([fact], self.slots))
                except MalformedFactError as e:
                    self.kinds[fact] = f"malformed: {e}"

    def _vector(self, vector: NDArray[Any], facts: frozenset[str]) -> None:
        structured = frozenset(f for f in facts if self.kinds[f] == "structured")
        key = vector.tobytes()  # the vector of a random walk repeats: decode each once
        decoded = self.decoded.get(key)
        if decoded is None:
            decoded = self.decoded[key] = self.layout.decode(vector)
        extra, missing = decoded - structured, structured - decoded
        if not extra and not missing:
            return
        # the vector the facts give: a field that holds another's value there looks swapped
        expected = self.layout.encode(structured)
        swapped = _swapped_pairs(self.layout, vector, expected, extra, missing)
        for a, b in swapped:
            self.found.add(f"field {a.index} {a.template}", _swap_message(a, b, vector), "swapped")
        paired = [f for pair in swapped for f in pair]
        named: set[str] = set()  # facts an extra decoding's line gives instead
        for fact in sorted(extra):
            f = _field_decoding(self.layout, vector, fact)
            if f in paired:
                continue  # said with its swap
            verb = plural(f.width, "decodes", "decode")
            instead = _given_instead(self.layout, fact, structured)
            named.update(instead)
            self.found.add(
                f"field {f.index} {f.template}",
                f"{_entries(f, vector)} {verb} {fact}{_off_grid_text(f, _block(f, vector))}, "
                'which info["facts"] does not give'
                + (f"; it gives {', '.join(instead)}" if instead else ""),
                "extra",
            )
        for fact in sorted(missing):
            if fact in named or any(fact in f.decode(_block(f, expected)) for f in paired):
                continue  # said above, as what the field should encode, or with its swap
            fields = _fields_of(self.layout, fact)
            if not fields:
                continue  # reported above as unknown
            f = fields[0]
            verb = plural(f.width, "does", "do")
            self.found.add(
                f"field {f.index} {f.template}",
                f'info["facts"] gives {fact}, but {_entries(f, vector)} {verb} not encode it',
                "missing",
            )

    def _image(self, image: NDArray[Any], facts: frozenset[str]) -> None:
        try:
            image_codes(image, IMAGE_SCALE)
        except ValueError:
            bad = image[np.rint(image * IMAGE_SCALE) / IMAGE_SCALE != image]
            bad = bad if bad.size else image[(image < 0) | (image > 255 / IMAGE_SCALE)]
            shown = ", ".join(f"{v:g}" for v in np.unique(bad)[:4])
            self.found.add(
                "observation['image']",
                f"holds {shown}: image values must be multiples of 1/{IMAGE_SCALE} in "
                f"[0, {255 / IMAGE_SCALE:g}], which the replay buffers store exactly",
            )
        latent = frozenset(f for f in facts if self.kinds[f] == "latent")
        for f in self.latent.fields:
            held = sorted(_latent_values(f, latent))
            if len(held) > 1:
                noun = "cell" if f.codec == "cell" else "value"
                self.found.add(
                    f"latent_field {f.template}",
                    f'info["facts"] gives it {counted(len(held), noun)} ({", ".join(held)}); '
                    "a grounding network reads one",
                )
            cells = [c for c in map(f.cell_of, held) if c is not None]
            for row, col in cells:
                if not (0 <= row < f.scale and 0 <= col < f.scale):
                    self.found.add(
                        f"latent_field {f.template}",
                        f"{f.cell_fact(row, col)} is off its {f.scale}x{f.scale} grid",
                    )
        key = image.tobytes()
        seen = self.images.setdefault(key, (latent, self.found.seed, self.found.step))
        if seen[0] != latent:
            was = ", ".join(sorted(seen[0])) or "none"
            now = ", ".join(sorted(latent)) or "none"
            self.found.add(
                "observation['image']",
                f"is the very image of seed {seen[1]}, step {seen[2]}, but the latent facts "
                f"differ ({now} here, {was} there): the image must show what latent/1 names",
            )

    def _mask(self, mask: Any) -> None:
        if isinstance(mask, np.ndarray):
            legal = self.masks.get((mask.dtype.str, mask.shape, mask.tobytes()))
            if legal is not None:  # a mask seen before, and found sound
                self.legal = legal
                return
        self.legal = np.arange(self.actions)  # random actions where the mask is unusable
        if mask is None:
            self.found.add('info["action_mask"]', "missing: an int8 array, 1 per legal action")
            return
        array = np.asarray(mask)
        if array.shape != (self.actions,) or array.dtype.kind not in "iub":
            self.found.add(
                'info["action_mask"]',
                f"must be an int8 array of shape ({self.actions},), not {array.dtype} "
                f"{array.shape}",
            )
        elif not np.isin(array, (0, 1)).all():
            self.found.add('info["action_mask"]', f"holds values other than 0 and 1: {array}")
        elif not array.any():
            self.found.add('info["action_mask"]', "allows no action")
        else:
            self.legal = np.flatnonzero(array)
            self.masks[(array.dtype.str, array.shape, array.tobytes())] = self.legal

    def _goal(self, facts: frozenset[str], done: bool) -> None:
        """A reset state has a plan, and not an empty one; a terminated episode (a success)
        leaves nothing to plan: an empty plan, or, where the domain's methods do not model
        the finished state (Craftworld's: the wood became a house, and a second wood may
        still lie on the map), anything."""
        known = [f for f in facts if self.kinds[f] in ("structured", "latent", "static")]
        try:
            plan = self.domain.plan(known, self.goal, PLAN_SECONDS)
        except NoPlanError:
            if not done:
                self.found.add(f"task {self.goal}", "the planner finds no plan from a reset state")
            return
        except PlanTimeoutError:
            self.found.add(f"task {self.goal}", f"no plan within {PLAN_SECONDS:g} s")
            return
        if done and plan and self.domain.can_end(self.goal):
            self.found.add(
                "terminated",
                f"the episode ended, but {self.goal} is not done by the domain's methods: they "
                f"still plan {' ; '.join(map(str, plan))} (termination must mean success)",
            )
        elif not done and not plan:
            self.found.add(
                f"task {self.goal}",
                "the planner calls it done at a reset state, but the episode goes on",
            )


# --- naming what disagrees -----------------------------------------------------------------


def _kind_of(value: Any) -> str:
    """``a list``, ``None``: what a value is, for a line that says what it should be."""
    if value is None:
        return "None"
    name = type(value).__name__
    return f"an {name}" if name[0] in "aeiou" else f"a {name}"


def _latent_values(f: Field, latent: Iterable[str]) -> list[str]:
    """The latent facts that a latent field stands for: a cell field's at any cell, a flag's
    or a one-hot field's among its entries."""
    if f.codec == "cell":
        return [x for x in latent if f.cell_of(x) is not None]
    return [x for x in latent if x in f.entries]


def _fields_of(layout: ObservationLayout, fact: str) -> list[Field]:
    """The fields that could encode ``fact``."""
    return [
        f
        for f in layout.fields
        if fact in f.entries or f.cell_of(fact) is not None or (f.held and f.held == fact)
    ]


def _block(f: Field, vector: NDArray[Any]) -> NDArray[Any]:
    """A field's entries in ``vector``."""
    return vector[f.offset : f.offset + f.width]


def _entries(f: Field, vector: NDArray[Any]) -> str:
    """``entries 5-8 (0, 1, 0, 0)``: a field's entries and their values in ``vector``."""
    first, last = f.offset, f.offset + f.width - 1
    values = ", ".join(f"{v:g}" for v in _block(f, vector))
    return f"entries {first}-{last} ({values})" if last > first else f"entry {first} ({values})"


def _value_text(f: Field, block: NDArray[Any]) -> str:
    """What a field's entries ``block`` say under its codec: its facts, or ``at(p1,_)=0``
    (the notation of ``hdreprel explain``) where they give none."""
    return ", ".join(sorted(f.decode(block))) or f"{f.template}=0"


def _off_grid(f: Field, block: NDArray[Any]) -> bool:
    """Whether a cell field's entries ``block`` decode a cell off its grid."""
    cells = [c for c in map(f.cell_of, f.decode(block)) if c is not None]
    return f.codec == "cell" and any(not (0 <= r < f.scale and 0 <= c < f.scale) for r, c in cells)


def _off_grid_text(f: Field, block: NDArray[Any]) -> str:
    return f", off its {f.scale}x{f.scale} grid" if _off_grid(f, block) else ""


def _swapped_pairs(
    layout: ObservationLayout,
    vector: NDArray[Any],
    expected: NDArray[Any],
    extra: frozenset[str],
    missing: frozenset[str],
) -> list[tuple[Field, Field]]:
    """Pairs of disagreeing fields of one width whose entries each hold the other's value of
    the facts (``expected``: the vector the facts give): they look swapped. A field is in one
    pair at most, in vector order. The disagreeing fields are those that decode a fact the
    facts do not give (``extra``), or that should encode one the vector does not
    (``missing``)."""
    suspects = [
        f
        for f in layout.fields
        if not np.array_equal(_block(f, vector), _block(f, expected))
        and (f.decode(_block(f, vector)) & extra or f.decode(_block(f, expected)) & missing)
    ]
    pairs: list[tuple[Field, Field]] = []
    taken: set[int] = set()
    for i, a in enumerate(suspects):
        for b in suspects[i + 1 :]:
            if a.index in taken or b.index in taken or a.width != b.width:
                continue
            if np.array_equal(_block(a, vector), _block(b, expected)) and np.array_equal(
                _block(b, vector), _block(a, expected)
            ):
                pairs.append((a, b))
                taken |= {a.index, b.index}
    return pairs


def _swap_message(a: Field, b: Field, vector: NDArray[Any]) -> str:
    """``looks swapped with field 2 at(p1,_): entries 0-3 (0, 0, 1, 0) hold at(p1,y), field
    2's value in info["facts"], and entries 5-8 (1, 0, 0, 0) hold dest(p1,r), field 0's``:
    both fields, and what each one's entries hold, in one line (a cell field's entries that
    decode a cell off its grid say so)."""
    parts: list[str] = []
    for x, y in ((a, b), (b, a)):
        here = _block(x, vector)
        off = _off_grid(x, here)
        where = f", a cell off its {x.scale}x{x.scale} grid," if off else ""
        whose = f"field {y.index}'s" + ("" if parts else ' value in info["facts"]')
        parts.append(
            f"{_entries(x, vector)}{where} {plural(x.width, 'holds', 'hold')} "
            f"{_value_text(y, here)}, {whose}"
        )
    return f"looks swapped with field {b.index} {b.template}: {', and '.join(parts)}"


def _field_decoding(layout: ObservationLayout, vector: NDArray[Any], fact: str) -> Field:
    """The field whose entries decode ``fact`` in ``vector``."""
    return next(f for f in layout.fields if fact in f.decode(_block(f, vector)))


def _given_instead(layout: ObservationLayout, fact: str, structured: Iterable[str]) -> list[str]:
    """What the facts say for the decoded fact's field (``at(p1,r)`` for ``at(p1,y)``), in
    order, each once."""
    fields = _fields_of(layout, fact)
    rivals = sorted(
        s for s in structured for f in fields if s in f.entries or f.cell_of(s) is not None
    )
    return list(dict.fromkeys(rivals))
