"""The merge module's inputs: an option's abstract state, read off a hybrid observation.

For option o the abstract state is the CNN embedding of the image, standing in for the
closure's ``img:`` literals, joined with the structured features the closure selects. Which
vector entries those are follows from the domain file alone: the lifted closure names the
literals, the observation declaration says which fields encode them, role-first
(``observation:option_input_fields/5``), so drop(p1) and drop(p3) read the same layout from
different slots and no other passenger's entries appear. Nothing here knows a domain.
The join itself happens in the option's network (hdreprel.nets.QNetwork).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

from hdreprel.prolog import Domain, Option

FloatArray = npt.NDArray[np.float32]


@dataclass(frozen=True)
class InputSpec:
    """The shape of a lifted option's abstract state: whether it sees the image, and how
    many structured entries it reads."""

    uses_image: bool
    vector_dim: int


@dataclass
class AbstractionInputs:
    """Selects each option's abstract state from observations of one layout (``slots``).

    Everything is asked of Prolog once per ground option and cached; selecting is then one
    numpy ``take`` per step.
    """

    domain: Domain
    slots: int
    _entries: dict[Option, npt.NDArray[np.int64]] = field(default_factory=dict)
    _specs: dict[str, InputSpec] = field(default_factory=dict)

    def spec(self, option: Option) -> InputSpec:
        """The input shape of ``option``'s lifted option, the same for every grounding."""
        lifted = option.lifted
        if lifted not in self._specs:
            closure = self.domain.lifted_closure(option.name, len(option.args))
            self._specs[lifted] = InputSpec(bool(closure.latent), len(self.entries(option)))
        spec = self._specs[lifted]
        if len(self.entries(option)) != spec.vector_dim:
            raise ValueError(
                f"{option} selects {len(self.entries(option))} structured entries but other "
                f"groundings of {lifted} select {spec.vector_dim}: the domain's observation "
                f"declaration gives its objects fields of different sizes"
            )
        return spec

    def entries(self, option: Option) -> npt.NDArray[np.int64]:
        """The object-vector entries that form ``option``'s structured input, role-first."""
        if option not in self._entries:
            layout = self.domain.layout(self.slots)
            self._entries[option] = layout.entries(self.domain.input_fields(option, self.slots))
        return self._entries[option]

    def select(self, option: Option, objects: FloatArray) -> FloatArray:
        """``option``'s structured features in an object vector."""
        return np.take(objects, self.entries(option))
