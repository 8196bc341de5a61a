"""A lifted option as a value: ``pick/1`` is the operator ``pick`` with one argument.

The Prolog bridge names lifted options as ``name/arity`` text (``Domain.options``,
``Option.lifted``), and that text stays the key of a learner wherever it is saved (a
checkpoint's ``learners`` and ``networks``). Inside the agent the text is parsed once into a
``LiftedOption``, so nothing cuts strings on ``/``.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

from hdreprel.knowledge import Option

_LIFTED = re.compile(r"([a-z]\w*)/(0|[1-9]\d*)")


class MalformedOptionError(ValueError):
    """Text that is not a lifted option's ``name/arity``; ``text`` is what was given."""

    def __init__(self, text: str) -> None:
        super().__init__(f"{text!r} is not a lifted option: expected name/arity, e.g. pick/1")
        self.text = text


@dataclass(frozen=True, order=True)
class LiftedOption:
    """A lifted option: the name of its operator and its number of arguments. One learner
    serves all its groundings (``pick(p1)``, ``pick(p2)``: ``pick/1``)."""

    name: str
    arity: int

    @classmethod
    def parse(cls, text: str) -> LiftedOption:
        """The lifted option of ``name/arity`` text; raises MalformedOptionError for any
        other text (``pick``, ``pick/``, ``pick/x``, ``/1``, ``pick/01``)."""
        match = _LIFTED.fullmatch(text)
        if match is None:
            raise MalformedOptionError(text)
        return cls(match[1], int(match[2]))

    @classmethod
    def of(cls, option: Option) -> LiftedOption:
        """The lifted option ``option`` grounds."""
        return cls(option.name, len(option.args))

    def __str__(self) -> str:
        """``name/arity``: the key of its learner in checkpoints (``Option.lifted``)."""
        return f"{self.name}/{self.arity}"
