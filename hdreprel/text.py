"""Counting words in messages: ``1 entry``, ``4 entries``, ``entry 5 does``, ``entries 5-8 do``.

One rule for every message that counts something, so that a count and its noun (and the verb
that goes with them) always agree. Plain Python, no imports of the package.
"""

from __future__ import annotations


def plural(n: int, singular: str, plural_form: str | None = None) -> str:
    """``singular`` for one, else ``plural_form`` (default ``singular + "s"``): the word
    alone, as in ``f"{n} {plural(n, 'entry', 'entries')}"``; a verb takes the same rule
    (``plural(n, "does", "do")``)."""
    if n == 1:
        return singular
    return singular + "s" if plural_form is None else plural_form


def counted(n: int, singular: str, plural_form: str | None = None) -> str:
    """``n`` and its noun: ``1 seed``, ``5 seeds``, ``1 entry``, ``10,009 entries``."""
    return f"{n:,} {plural(n, singular, plural_form)}"
