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

With subgoal offsets and a grounding network, an option whose subgoal is a cell
(``observation:option_subgoal_cell/5``: go_to(X) ends where the agent's cell is an X's) ends
its vector with three entries: 1 and the (row, column) offset from the agent's cell to the
argument's first instance, in the vector's units (cells / scale), or three zeros where
either is not on the map. The value of walking there is nearly a function of that offset
alone, which the network then need not work out from a one-hot cell and two scalars.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

from hdreprel.grounding import LatentGrounder
from hdreprel.prolog import Domain, Option

FloatArray = npt.NDArray[np.float32]

_OFFSET_ENTRIES = ("on the map", "rows", "columns")
"""The entries of a subgoal offset."""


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
    subgoal_offsets: bool = False
    """(With a grounder) the vector of an option whose subgoal is a cell ends with its offset."""
    _entries: dict[Option, npt.NDArray[np.int64]] = field(default_factory=dict)
    _marks: dict[Option, FloatArray] = field(default_factory=dict)
    _subgoals: dict[Option, tuple[slice, slice, int] | None] = field(default_factory=dict)
    _latent: dict[str, npt.NDArray[np.int64]] = field(default_factory=dict)
    _specs: dict[str, InputSpec] = field(default_factory=dict)

    def spec(self, option: Option) -> InputSpec:
        """The input shape of ``option``'s lifted option, the same for every grounding."""
        lifted = option.lifted
        structured = len(self.entries(option)) + len(self.marks(option))
        structured += 0 if self.subgoal(option) is None else len(_OFFSET_ENTRIES)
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

    def subgoal(self, option: Option) -> tuple[slice, slice, int] | None:
        """Where ``option``'s vector ends with a subgoal offset: the latent-vector slice of
        the agent's cell (a one-hot row, then a one-hot column), the object-vector slice of
        the argument's first instance, and their scale; else None."""
        if option not in self._subgoals:
            found = None
            cell = self.domain.subgoal_cell(option, self.slots)
            if self.subgoal_offsets and self.grounder is not None and cell is not None:
                agent = self.grounder.entries([cell.latent])  # consecutive entries
                target = self.domain.layout(self.slots).fields[cell.fields[0]]
                found = (
                    slice(int(agent[0]), int(agent[-1]) + 1),
                    slice(target.offset, target.offset + target.width),
                    self.grounder.scales[cell.latent],
                )
            self._subgoals[option] = found
        return self._subgoals[option]

    def offset(self, option: Option, objects: FloatArray, latent: FloatArray) -> FloatArray:
        """``option``'s subgoal offset: (1, rows, columns) from the agent's cell in
        ``latent`` to the argument's first instance in ``objects``, over the scale; zeros
        where either is not on the map."""
        found = self.subgoal(option)
        assert found is not None
        agent_entries, target, scale = found
        agent = latent[agent_entries]
        goal = objects[target]  # a cell codec: ((row + 1) / scale, (column + 1) / scale)
        row = int(agent[:scale].argmax())
        if goal[0] <= 0 or agent[row] == 0:  # the instance is held or absent, or no cell read
            return np.zeros(len(_OFFSET_ENTRIES), dtype=np.float32)
        col = int(agent[scale:].argmax())
        goal_row = round(float(goal[0]) * scale) - 1
        goal_col = round(float(goal[1]) * scale) - 1
        return np.array((1.0, (goal_row - row) / scale, (goal_col - col) / scale), dtype=np.float32)

    def select(
        self, option: Option, objects: FloatArray, latent: FloatArray | None = None
    ) -> FloatArray:
        """``option``'s vector: its entries of the latent vector ``latent`` (with a grounder),
        its structured features in the object vector, its argument marks, then its subgoal
        offset."""
        parts = [np.take(objects, self.entries(option)), self.marks(option)]
        if self.grounder is not None:
            if latent is None:
                raise ValueError(f"{option}: grounded inputs need the latent vector")
            parts.insert(0, np.take(latent, self.latent_entries(option)))
            if self.subgoal(option) is not None:
                parts.append(self.offset(option, objects, latent))
        return np.concatenate(parts)
