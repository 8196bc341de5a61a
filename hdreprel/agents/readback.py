"""An input vector read back: the literals its entries stand for, the opposite of selecting it.

``AbstractionInputs.select`` turns an observation into an option's input; ``option_input``
turns that input back into what it says: each structured field as the literal it says holds
(``at(p1,r)``) or the one it says does not (``in_taxi(p1)=0``), with the argument marks of
the fields of argument-free templates, and each latent literal as the grounding network read
it beside what the facts say. The baseline's input reads back as its latent front alone
(``baseline_latent``). ``hdreprel explain`` prints these for every step it traces.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from hdreprel.agents.inputs import AbstractionInputs
from hdreprel.knowledge import Field, ObservationLayout, Option
from hdreprel.learning.grounding import LatentGrounder, LatentHead

Vector = npt.NDArray[np.float32]


@dataclass(frozen=True)
class InputLiteral:
    """One observation field of an option's input, decoded: the literal it says holds
    (``at(p1,r)``), or the one it says does not (``in_taxi(p1)``, ``at(p1,_)``)."""

    field: int
    literal: str
    holds: bool
    role: bool
    """a field of the option's argument (the closure's input: its role-first part)"""
    mark: int | None = None
    """the argument mark of a field selected by an argument-free template (1: X's own)"""

    def __str__(self) -> str:
        text = self.literal if self.holds else f"{self.literal}=0"
        return text + ("*" if self.mark else "")


@dataclass(frozen=True)
class LatentReading:
    """A latent literal: what the agent's input says (the grounding network's reading; None
    where the image goes to the Q-network's CNN unread) and what the facts say."""

    literal: str
    read: str | None
    truth: str

    @property
    def agrees(self) -> bool:
        return self.read is None or self.read == self.truth

    def __str__(self) -> str:
        if self.read is None:
            return f"{self.literal}: image to the CNN, true {self.truth}"
        if self.agrees:
            return f"{self.literal}: read {self.read} = true"
        return f"{self.literal}: read {self.read} != true {self.truth}  <-- MISREAD"


InputReading = tuple[tuple[InputLiteral, ...], tuple[LatentReading, ...]]
"""An input read back: its structured literals, and its latent readings."""


def option_input(
    inputs: AbstractionInputs, option: Option, vector: Vector, facts: Iterable[str]
) -> InputReading:
    """``option``'s input ``vector`` (selected by ``inputs``) read back: its structured fields
    as literals (the closure's: role first, then the fields of argument-free templates with
    their marks; the whole observation's: every field in vector order, the argument's own as
    its role, each with its mark), and its latent literals (the grounding network's reading
    where it has one) beside the facts' values."""
    domain = inputs.domain
    layout = domain.layout(inputs.slots)
    selected = inputs.option_fields(option)
    marked = len(selected.fields) - len(selected.marks)  # the first field with a mark
    marks = inputs.marks(option)
    n_latent = len(inputs.latent_entries(option))
    latent = latent_readings(
        domain.latent_layout(),
        selected.latent,
        vector[:n_latent] if inputs.grounder is not None else None,
        facts,
    )
    literals: list[InputLiteral] = []
    offset = n_latent
    for k, (index, own) in enumerate(zip(selected.fields, selected.argument, strict=True)):
        f = layout.fields[index]
        mark = int(marks[k - marked]) if k >= marked and len(marks) else None
        literals.extend(field_literals(f, vector[offset : offset + f.width], own, mark))
        offset += f.width
    if offset + len(marks) != len(vector):
        raise RuntimeError(f"{option}'s input has {len(vector)} entries; its fields {offset}")
    return tuple(literals), latent


def baseline_latent(
    grounder: LatentGrounder | None, vector: Vector, facts: Iterable[str]
) -> tuple[LatentReading, ...]:
    """The baseline's latent readings (the front of its vector), or none without a grounding
    network."""
    if grounder is None:
        return ()
    fields = range(len(grounder.layout.fields))
    return latent_readings(grounder.layout, fields, vector[: grounder.dim], facts)


def field_literals(f: Field, block: Vector, role: bool, mark: int | None) -> list[InputLiteral]:
    """The literals one observation field's entries say hold, or the one they deny."""
    holding = sorted(f.decode(block))
    if holding:
        return [InputLiteral(f.index, lit, True, role, mark) for lit in holding]
    return [InputLiteral(f.index, f.template, False, role, mark)]


def latent_readings(
    layout: ObservationLayout,
    fields: Iterable[int],
    latent: Vector | None,
    facts: Iterable[str],
) -> tuple[LatentReading, ...]:
    """Each latent field of ``fields``: the fact its latent entries in ``latent`` stand for
    (each field's entries in the order of ``fields``, as ``LatentHead`` writes them: a cell's
    one-hot row and column, a flag's or a one-hot field's value; None: not read) beside the
    one the facts give."""
    truth = layout.encode(facts)
    readings = []
    offset = 0
    for index in fields:
        f = layout.fields[index]
        head = LatentHead(f)
        true = head.fact(head.truth_class(truth[f.offset : f.offset + f.width]))
        read = None
        if latent is not None:
            read = head.fact(head.read_class(latent[offset : offset + head.width]))
            offset += head.width
        readings.append(LatentReading("img:" + f.template, read, true))
    return tuple(readings)
