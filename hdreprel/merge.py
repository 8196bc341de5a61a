"""The merge module's inputs: an option's abstract state, read off a hybrid observation.

For option o the abstract state is the CNN embedding of the image, standing in for the
closure's ``img:`` literals, joined with the structured features the closure selects. Which
vector entries those are follows from the domain file alone: the lifted closure names the
literals, the observation declaration says which fields encode them, role-first
(``observation:option_input_fields/5``), so drop(p1) and drop(p3) read the same layout from
different slots and no other passenger's entries appear. Nothing here knows a domain.
The join itself happens in the option's network (hdreprel.nets.QNetwork).

With a grounding network (hdreprel.grounding), the structured input starts with the latent
entries that the closure's ``img:`` literals name (``observation:option_latent_fields/3``):
the true values in stored transitions, the network's reading of the image when acting.

With argument marks, it ends with one constant 0/1 per field selected by a template that
mentions no argument, 1 where that field is the argument's own
(``observation:option_argument_marks/4``): Craftworld's go_to(X) reads every object's cell,
and only the marks say which of them is X's. Taxi's options have none.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

from hdreprel.grounding import LatentGrounder
from hdreprel.knowledge import Domain, Option

FloatArray = npt.NDArray[np.float32]


@dataclass(frozen=True)
class InputSpec:
    """The shape of a lifted option's abstract state: whether it sees the image, how many
    entries its vector has, and how many of them (the first) are grounded latent values."""

    uses_image: bool
    vector_dim: int
    latent_dim: int = 0


@dataclass
class AbstractionInputs:
    """Selects each option's abstract state from observations of one layout (``slots``).

    Everything is asked of Prolog once per ground option and cached; selecting is then one
    numpy ``take`` per step.
    """

    domain: Domain
    slots: int
    grounder: LatentGrounder | None = None
    """With one, each option's vector starts with its entries of the latent vector."""
    argument_marks: bool = False
    """Each option's vector ends with its argument marks."""
    _entries: dict[Option, npt.NDArray[np.int64]] = field(default_factory=dict)
    _marks: dict[Option, FloatArray] = field(default_factory=dict)
    _latent: dict[str, npt.NDArray[np.int64]] = field(default_factory=dict)
    _specs: dict[str, InputSpec] = field(default_factory=dict)

    def spec(self, option: Option) -> InputSpec:
        """The input shape of ``option``'s lifted option, the same for every grounding."""
        lifted = option.lifted
        structured = len(self.entries(option)) + len(self.marks(option))
        if lifted not in self._specs:
            closure = self.domain.lifted_closure(option.name, len(option.args))
            latent = len(self.latent_entries(option))
            self._specs[lifted] = InputSpec(bool(closure.latent), latent + structured, latent)
        spec = self._specs[lifted]
        if structured != spec.vector_dim - spec.latent_dim:
            raise ValueError(
                f"{option} has {structured} structured input entries but other groundings "
                f"of {lifted} have {spec.vector_dim - spec.latent_dim}: the domain's "
                f"observation declaration gives its objects fields of different sizes"
            )
        return spec

    def latent_entries(self, option: Option) -> npt.NDArray[np.int64]:
        """The latent-vector entries of ``option``'s ``img:`` literals (none without a
        grounder)."""
        lifted = option.lifted
        if lifted not in self._latent:
            if self.grounder is None:
                self._latent[lifted] = np.zeros(0, dtype=np.int64)
            else:
                self._latent[lifted] = self.grounder.entries(self.domain.latent_fields(option))
        return self._latent[lifted]

    def entries(self, option: Option) -> npt.NDArray[np.int64]:
        """The object-vector entries that form ``option``'s structured input, role-first."""
        if option not in self._entries:
            layout = self.domain.layout(self.slots)
            self._entries[option] = layout.entries(self.domain.input_fields(option, self.slots))
        return self._entries[option]

    def marks(self, option: Option) -> FloatArray:
        """``option``'s argument marks (none without ``argument_marks``)."""
        if option not in self._marks:
            marks = self.domain.argument_marks(option, self.slots) if self.argument_marks else ()
            self._marks[option] = np.asarray(marks, dtype=np.float32)
        return self._marks[option]

    def select(
        self, option: Option, objects: FloatArray, latent: FloatArray | None = None
    ) -> FloatArray:
        """``option``'s vector: its entries of the latent vector ``latent`` (with a grounder),
        its structured features in the object vector, then its argument marks."""
        parts = [np.take(objects, self.entries(option)), self.marks(option)]
        if self.grounder is not None:
            if latent is None:
                raise ValueError(f"{option}: grounded inputs need the latent vector")
            parts.insert(0, np.take(latent, self.latent_entries(option)))
        return np.concatenate(parts)
