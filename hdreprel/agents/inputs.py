"""The merge module's inputs: an option's abstract state, read off a hybrid observation.

For option o the abstract state is the CNN embedding of the image, standing in for the
closure's ``img:`` literals, joined with the structured features the closure selects. Which
vector entries those are follows from the domain file alone: the lifted closure names the
literals, the observation declaration says which fields encode them, role-first
(``observation:option_input_fields/5``), so drop(p1) and drop(p3) read the same layout from
different slots and no other passenger's entries appear. Nothing here knows a domain.
The join itself happens in the option's network (hdreprel.learning.nets.QNetwork).

With a grounding network (hdreprel.learning.grounding), the structured input starts with the latent
entries that the closure's ``img:`` literals name (``observation:option_latent_fields/3``):
the true values in stored transitions, the network's reading of the image when acting.

With argument marks, it ends with one constant 0/1 per field selected by a template that
mentions no argument, 1 where that field is the argument's own
(``observation:option_argument_marks/4``): Craftworld's go_to(X) reads every object's cell,
and only the marks say which of them is X's. Taxi's options have none.

Which fields, latent entries and image an option gets is its *selection*, chosen once for the
agent (``AgentConfig.abstraction``, ``input_selection``): ``ClosureSelection`` (the default,
as above) or ``WholeObservation``, the planner-only ablation, where every option gets the
image, the whole latent vector and the whole object vector in vector order, its argument's
fields told apart by marks over the whole vector.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol

import numpy as np
import numpy.typing as npt

from hdreprel.agents.options import LiftedOption
from hdreprel.config import ABSTRACTIONS
from hdreprel.knowledge import Domain, Option
from hdreprel.learning.grounding import LatentGrounder

FloatArray = npt.NDArray[np.float32]
IntArray = npt.NDArray[np.int64]


@dataclass(frozen=True)
class InputSpec:
    """The shape of a lifted option's abstract state: whether it sees the image, how many
    entries its vector has, and how many of them (the first) are grounded latent values."""

    uses_image: bool
    vector_dim: int
    latent_dim: int = 0


@dataclass(frozen=True)
class OptionFields:
    """What of an observation one ground option's input holds, field by field."""

    fields: tuple[int, ...]
    """the object-vector fields, in input order"""
    argument: tuple[bool, ...]
    """for each of ``fields``: whether it is read as the argument's own (the role part)"""
    marks: tuple[int, ...]
    """the argument marks (0/1) of the last ``len(marks)`` of ``fields``"""
    latent: tuple[int, ...]
    """the fields of the latent layout (``Domain.latent_layout``) it reads"""


class InputSelection(Protocol):
    """Which parts of an observation each option's input holds (the abstraction)."""

    def sees_image(self, lifted: LiftedOption) -> bool:
        """Whether the network of ``lifted`` gets the image (through its CNN)."""
        ...

    def option_fields(self, option: Option) -> OptionFields:
        """The fields, marks and latent fields of ``option``'s input."""
        ...


@dataclass(frozen=True)
class ClosureSelection:
    """The closure's selection (``abstraction = "closure"``): the fields its lifted closure's
    templates select, role-first, the marks of the fields of argument-free templates, the
    latent fields its ``img:`` literals name, the image where it has one."""

    domain: Domain
    slots: int

    def sees_image(self, lifted: LiftedOption) -> bool:
        return bool(self.domain.lifted_closure(lifted.name, lifted.arity).latent)

    def option_fields(self, option: Option) -> OptionFields:
        fields = self.domain.input_fields(option, self.slots)
        marks = self.domain.argument_marks(option, self.slots)
        role = len(fields) - len(marks)
        argument = tuple(k < role for k in range(len(fields)))
        return OptionFields(fields, argument, marks, self.domain.latent_fields(option))


@dataclass(frozen=True)
class WholeObservation:
    """The planner-only ablation (``abstraction = "full"``): every option's input is the whole
    observation, the image, every latent field and every field of the object vector in
    vector order, as the baseline's is. Its groundings (pick(p1), pick(p2)) then read the same
    entries, so each field is marked 1 where it is the argument's own: one of the fields the
    closure's templates that mention the argument select (its role part), the one thing of
    D-FOCI the ablation keeps (the marks are off with ``argument_marks`` off)."""

    domain: Domain
    slots: int

    def sees_image(self, lifted: LiftedOption) -> bool:
        return True

    def option_fields(self, option: Option) -> OptionFields:
        closure = ClosureSelection(self.domain, self.slots).option_fields(option)
        own = {f for f, mine in zip(closure.fields, closure.argument, strict=True) if mine}
        fields = tuple(f.index for f in self.domain.layout(self.slots).fields)
        argument = tuple(f in own for f in fields)
        latent = tuple(f.index for f in self.domain.latent_layout().fields)
        return OptionFields(fields, argument, tuple(map(int, argument)), latent)


def input_selection(abstraction: str, domain: Domain, slots: int) -> InputSelection:
    """The selection of ``abstraction`` (``AgentConfig.abstraction``: closure or full)."""
    if abstraction == "closure":
        return ClosureSelection(domain, slots)
    if abstraction == "full":
        return WholeObservation(domain, slots)
    raise ValueError(f"abstraction {abstraction!r}: expected one of {', '.join(ABSTRACTIONS)}")


class InputPiece(Protocol):
    """One piece of an option's input vector, read off an observation."""

    def width(self, option: Option) -> int:
        """How many entries the piece gives ``option``."""
        ...

    def take(self, option: Option, objects: FloatArray, latent: FloatArray | None) -> FloatArray:
        """``option``'s entries, from the object vector and the latent vector."""
        ...


@dataclass
class LatentReadings:
    """The entries of the latent vector (a grounding network's) of ``option``'s latent fields
    (the closure's: those its ``img:`` literals name), the same for every grounding of a
    lifted option."""

    selection: InputSelection
    grounder: LatentGrounder
    _entries: dict[str, IntArray] = field(default_factory=dict)

    def entries(self, option: Option) -> IntArray:
        if option.lifted not in self._entries:
            fields = self.selection.option_fields(option).latent
            self._entries[option.lifted] = self.grounder.entries(fields)
        return self._entries[option.lifted]

    def width(self, option: Option) -> int:
        return len(self.entries(option))

    def take(self, option: Option, objects: FloatArray, latent: FloatArray | None) -> FloatArray:
        if latent is None:
            raise ValueError(f"{option}: grounded inputs need the latent vector")
        return np.take(latent, self.entries(option))


class NoLatentReadings:
    """No grounding network: no latent entries."""

    def entries(self, option: Option) -> IntArray:
        return np.zeros(0, dtype=np.int64)

    def width(self, option: Option) -> int:
        return 0

    def take(self, option: Option, objects: FloatArray, latent: FloatArray | None) -> FloatArray:
        return np.zeros(0, dtype=np.float32)


@dataclass
class StructuredState:
    """The object-vector entries of ``option``'s fields (the closure's: those it selects,
    role-first)."""

    domain: Domain
    slots: int
    selection: InputSelection
    _entries: dict[Option, IntArray] = field(default_factory=dict)

    def entries(self, option: Option) -> IntArray:
        if option not in self._entries:
            layout = self.domain.layout(self.slots)
            fields = self.selection.option_fields(option).fields
            self._entries[option] = layout.entries(fields)
        return self._entries[option]

    def width(self, option: Option) -> int:
        return len(self.entries(option))

    def take(self, option: Option, objects: FloatArray, latent: FloatArray | None) -> FloatArray:
        return np.take(objects, self.entries(option))


@dataclass
class ArgumentMarks:
    """``option``'s argument marks: constants, one 0/1 per marked field (the closure's: each
    field of an argument-free template), 1 where the field is the argument's."""

    selection: InputSelection
    _marks: dict[Option, FloatArray] = field(default_factory=dict)

    def marks(self, option: Option) -> FloatArray:
        if option not in self._marks:
            marks = self.selection.option_fields(option).marks
            self._marks[option] = np.asarray(marks, dtype=np.float32)
        return self._marks[option]

    def width(self, option: Option) -> int:
        return len(self.marks(option))

    def take(self, option: Option, objects: FloatArray, latent: FloatArray | None) -> FloatArray:
        return self.marks(option)


class NoArgumentMarks:
    """Argument marks switched off: none."""

    def marks(self, option: Option) -> FloatArray:
        return np.zeros(0, dtype=np.float32)

    def width(self, option: Option) -> int:
        return 0

    def take(self, option: Option, objects: FloatArray, latent: FloatArray | None) -> FloatArray:
        return self.marks(option)


@dataclass
class AbstractionInputs:
    """Selects each option's abstract state from observations of one layout (``slots``).

    The selection (``abstraction``: what of the observation each option gets) and the vector's
    three pieces are chosen once: the latent readings (with a grounder), the structured
    state, the argument marks (with ``argument_marks``). Everything is asked of Prolog once
    per ground option and cached; selecting is then one numpy ``take`` per piece.
    """

    domain: Domain
    slots: int
    grounder: LatentGrounder | None = None
    """With one, each option's vector starts with its entries of the latent vector."""
    argument_marks: bool = False
    """Each option's vector ends with its argument marks."""
    abstraction: str = "closure"
    """What each option's input holds: its closure's selection, or (``full``) the whole
    observation (``input_selection``)."""
    _specs: dict[str, InputSpec] = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.selection = input_selection(self.abstraction, self.domain, self.slots)
        self.latent: LatentReadings | NoLatentReadings = (
            NoLatentReadings()
            if self.grounder is None
            else LatentReadings(self.selection, self.grounder)
        )
        self.structured = StructuredState(self.domain, self.slots, self.selection)
        self.argument: ArgumentMarks | NoArgumentMarks = (
            ArgumentMarks(self.selection) if self.argument_marks else NoArgumentMarks()
        )
        self.pieces: tuple[InputPiece, ...] = (self.latent, self.structured, self.argument)

    def spec(self, option: Option) -> InputSpec:
        """The input shape of ``option``'s lifted option, the same for every grounding."""
        lifted = option.lifted
        structured = self.structured.width(option) + self.argument.width(option)
        if lifted not in self._specs:
            image = self.selection.sees_image(LiftedOption.of(option))
            latent = self.latent.width(option)
            self._specs[lifted] = InputSpec(image, latent + structured, latent)
        spec = self._specs[lifted]
        if structured != spec.vector_dim - spec.latent_dim:
            raise ValueError(
                f"{option} has {structured} structured input entries but other groundings "
                f"of {lifted} have {spec.vector_dim - spec.latent_dim}: the domain's "
                f"observation declaration gives its objects fields of different sizes"
            )
        return spec

    def option_fields(self, option: Option) -> OptionFields:
        """The fields, marks and latent fields of ``option``'s input (its selection's)."""
        return self.selection.option_fields(option)

    def latent_entries(self, option: Option) -> IntArray:
        """The latent-vector entries of ``option``'s latent fields (none without a
        grounder)."""
        return self.latent.entries(option)

    def entries(self, option: Option) -> IntArray:
        """The object-vector entries that form ``option``'s structured input (the closure's:
        role-first)."""
        return self.structured.entries(option)

    def marks(self, option: Option) -> FloatArray:
        """``option``'s argument marks (none without ``argument_marks``)."""
        return self.argument.marks(option)

    def select(
        self, option: Option, objects: FloatArray, latent: FloatArray | None = None
    ) -> FloatArray:
        """``option``'s vector: its entries of the latent vector ``latent`` (with a grounder),
        its structured features in the object vector, then its argument marks."""
        return np.concatenate([piece.take(option, objects, latent) for piece in self.pieces])
