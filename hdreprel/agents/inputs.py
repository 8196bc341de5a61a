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
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol

import numpy as np
import numpy.typing as npt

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
    """The entries of the latent vector (a grounding network's) that ``option``'s ``img:``
    literals name, the same for every grounding of a lifted option."""

    domain: Domain
    grounder: LatentGrounder
    _entries: dict[str, IntArray] = field(default_factory=dict)

    def entries(self, option: Option) -> IntArray:
        if option.lifted not in self._entries:
            fields = self.domain.latent_fields(option)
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
    """The object-vector entries of the fields that ``option``'s closure selects, role-first."""

    domain: Domain
    slots: int
    _entries: dict[Option, IntArray] = field(default_factory=dict)

    def entries(self, option: Option) -> IntArray:
        if option not in self._entries:
            layout = self.domain.layout(self.slots)
            self._entries[option] = layout.entries(self.domain.input_fields(option, self.slots))
        return self._entries[option]

    def width(self, option: Option) -> int:
        return len(self.entries(option))

    def take(self, option: Option, objects: FloatArray, latent: FloatArray | None) -> FloatArray:
        return np.take(objects, self.entries(option))


@dataclass
class ArgumentMarks:
    """``option``'s argument marks: constants, one 0/1 per field of an argument-free
    template, 1 where the field is the argument's."""

    domain: Domain
    slots: int
    _marks: dict[Option, FloatArray] = field(default_factory=dict)

    def marks(self, option: Option) -> FloatArray:
        if option not in self._marks:
            marks = self.domain.argument_marks(option, self.slots)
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

    The vector is three pieces, chosen once: the latent readings (with a grounder), the
    structured state, the argument marks (with ``argument_marks``). Everything is asked of
    Prolog once per ground option and cached; selecting is then one numpy ``take`` per piece.
    """

    domain: Domain
    slots: int
    grounder: LatentGrounder | None = None
    """With one, each option's vector starts with its entries of the latent vector."""
    argument_marks: bool = False
    """Each option's vector ends with its argument marks."""
    _specs: dict[str, InputSpec] = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.latent: LatentReadings | NoLatentReadings = (
            NoLatentReadings()
            if self.grounder is None
            else LatentReadings(self.domain, self.grounder)
        )
        self.structured = StructuredState(self.domain, self.slots)
        self.argument: ArgumentMarks | NoArgumentMarks = (
            ArgumentMarks(self.domain, self.slots) if self.argument_marks else NoArgumentMarks()
        )
        self.pieces: tuple[InputPiece, ...] = (self.latent, self.structured, self.argument)

    def spec(self, option: Option) -> InputSpec:
        """The input shape of ``option``'s lifted option, the same for every grounding."""
        lifted = option.lifted
        structured = self.structured.width(option) + self.argument.width(option)
        if lifted not in self._specs:
            closure = self.domain.lifted_closure(option.name, len(option.args))
            latent = self.latent.width(option)
            self._specs[lifted] = InputSpec(bool(closure.latent), latent + structured, latent)
        spec = self._specs[lifted]
        if structured != spec.vector_dim - spec.latent_dim:
            raise ValueError(
                f"{option} has {structured} structured input entries but other groundings "
                f"of {lifted} have {spec.vector_dim - spec.latent_dim}: the domain's "
                f"observation declaration gives its objects fields of different sizes"
            )
        return spec

    def latent_entries(self, option: Option) -> IntArray:
        """The latent-vector entries of ``option``'s ``img:`` literals (none without a
        grounder)."""
        return self.latent.entries(option)

    def entries(self, option: Option) -> IntArray:
        """The object-vector entries that form ``option``'s structured input, role-first."""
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
