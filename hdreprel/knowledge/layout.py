"""How a domain's observation vector encodes its facts, as the domain file declares it.

The fields come from Prolog once (observation:observation_layout/3, sent by the bridge as
structured JSON: the facts a flag or one-hot field stands for, and for a cell field the text
of its fact before and after the ``cell(R,C)`` value, its held fact and its scale); after that,
decoding a vector into facts and encoding facts into a vector need no Prolog call.
"""

from __future__ import annotations

import re
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

_CELL = re.compile(r"cell\((-?\d+),(-?\d+)\)")


@dataclass(frozen=True)
class Field:
    """One field of an observation vector, as its domain file declares it (observation.pl).

    ``codec`` is ``flag`` (one entry), ``one_hot`` (one entry per value) or ``cell`` (two
    entries, ((R+1)/scale, (C+1)/scale) where its fact holds at cell(R, C), (-1, -1) where
    ``held`` holds, (0, 0) where neither)."""

    index: int
    offset: int
    width: int
    codec: str
    entries: tuple[str, ...] = ()
    """flag, one_hot: the fact each entry stands for, in entry order"""
    cell: tuple[str, str] = ("", "")
    """cell: the text of its fact before and after the ``cell(R,C)`` value"""
    held: str = ""
    """cell: the fact whose truth the entries (-1, -1) encode ("" for a latent field)"""
    scale: int = 1
    """cell: the grid size the entries are scaled by"""

    @property
    def template(self) -> str:
        """The fact the field's entries instantiate, its value left open: ``at(rock,_)``,
        ``at(p1,_)`` (a one-hot field's entries with what they share kept), ``in_taxi(p1)``."""
        if self.codec == "cell":
            return f"{self.cell[0]}_{self.cell[1]}"
        if len(self.entries) == 1:
            return self.entries[0]
        prefix = _common_prefix(self.entries)
        suffix = _common_prefix([e[len(prefix) :][::-1] for e in self.entries])[::-1]
        return f"{prefix}_{suffix}"

    def cell_fact(self, row: int, col: int) -> str:
        """The text of the cell field's fact at ``cell(row, col)``."""
        return f"{self.cell[0]}cell({row},{col}){self.cell[1]}"

    def cell_of(self, fact: str) -> tuple[int, int] | None:
        """The cell of ``fact`` if it is this cell field's fact at some cell, else None."""
        before, after = self.cell
        if not (fact.startswith(before) and fact.endswith(after)):
            return None
        match = _CELL.fullmatch(fact[len(before) : len(fact) - len(after)])
        return None if match is None else (int(match[1]), int(match[2]))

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
                return frozenset({self.cell_fact(r, c)})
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
                if f.held and f.held in pending:
                    pending.discard(f.held)
                    v[f.offset : f.offset + 2] = -1.0
                    continue
                mine = sorted(x for x in pending if f.cell_of(x) is not None)
                if mine:
                    pending.discard(mine[0])
                    r, c = f.cell_of(mine[0])  # type: ignore[misc]
                    v[f.offset] = (r + 1) / f.scale
                    v[f.offset + 1] = (c + 1) / f.scale
        return v


def _common_prefix(texts: Sequence[str]) -> str:
    n = 0
    while all(len(t) > n and t[n] == texts[0][n] for t in texts):
        n += 1
    return texts[0][:n]


def layout_from_json(reply: dict[str, Any]) -> ObservationLayout:
    """The layout of the bridge's ``layout`` or ``latent_layout`` reply."""
    fields = tuple(
        Field(
            f["index"],
            f["offset"],
            f["width"],
            f["codec"],
            tuple(f["entries"]),
            (f["cell"][0], f["cell"][1]) if f["codec"] == "cell" else ("", ""),
            f["held"],
            int(f["scale"]),
        )
        for f in reply["fields"]
    )
    return ObservationLayout(int(reply["size"]), fields)
