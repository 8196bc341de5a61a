"""The embedded SWI-Prolog engine: the only module of hdreprel that imports pyswip.

One engine serves the whole process (pyswip allows no other), started on first use and
driven only from the thread that started it. Every call is one JSON request through
``bridge:handle/2`` (prolog/bridge.pl), made with string buffers released and the query closed
in all cases, so no call leaks memory or leaves a query open, and no Prolog error reaches the
tracer; every request is bounded in time (set_query_time_limit).

pyswip starts the engine with ``--nosignals``, and with signals goes SWI-Prolog's C-stack
guard (a SIGSEGV handler on an alternate stack): C recursion past the 8 MB stack, such as
reading a term nested some 14,000 brackets deep, ends the process with SIGSEGV instead of
raising ``resource_error(c_stack)``. So no term nested deeper than 1,000 crosses the bridge
either way (prolog/source.pl): prolog/domain.pl refuses one in a domain file before it loads,
the bridge one in a request's text before it reads it (MalformedFactError), and one that a
domain rule builds while planning before it writes it into a reply (DeepTermError). The
replies are JSON text, so pyswip never converts a Prolog term.
"""

from __future__ import annotations

import ctypes
import json
import threading
from pathlib import Path
from typing import Any

from hdreprel.knowledge.errors import ERROR_TYPES, MalformedFactError, PrologError
from hdreprel.paths import prolog_dir

DEFAULT_QUERY_LIMIT = 30.0
"""Seconds one request may take unless set_query_time_limit says otherwise."""


class Engine:
    """The process's one embedded Prolog engine (get_engine); requests go through
    ``request`` alone."""

    def __init__(self) -> None:
        from pyswip import Prolog, core

        self._core = core
        self._thread = threading.get_ident()
        self.files: dict[str, Path] = {}
        """The file each domain module was last loaded from."""
        self.query_limit = DEFAULT_QUERY_LIMIT
        """Seconds any one request may take (set_query_time_limit)."""
        prolog = Prolog()
        mark_t = ctypes.c_void_p
        lib = core._lib
        self._mark_t = mark_t
        self._mark = lib.PL_mark_string_buffers
        self._mark.argtypes = [ctypes.POINTER(mark_t)]
        self._mark.restype = None
        self._release = lib.PL_release_string_buffers_from_mark
        self._release.argtypes = [mark_t]
        self._release.restype = None
        self._get_nchars = lib.PL_get_nchars
        self._get_nchars.argtypes = [
            core.term_t,
            ctypes.POINTER(ctypes.c_size_t),
            ctypes.POINTER(ctypes.c_char_p),
            ctypes.c_uint,
        ]
        self._get_nchars.restype = ctypes.c_int
        # The first calls set up the engine: the path goes as an argument, never inside code.
        bridge = str(prolog_dir() / "bridge.pl")
        for goal in (
            "set_prolog_flag(debug_on_error, false)",
            f"use_module({quote_atom(bridge)})",
            "bridge:bridge_setup",
        ):
            if not list(prolog.query(goal)):
                raise PrologError(f"could not start the Prolog bridge ({goal} failed)")
        self._handle = core.PL_predicate(b"handle", 2, b"bridge")

    def request(self, payload: dict[str, Any]) -> dict[str, Any]:
        """Send one request to bridge:handle/2 and return its decoded reply."""
        if threading.get_ident() != self._thread:
            raise PrologError(
                "the Prolog engine may only be used from the thread that started it "
                "(pyswip is not thread-safe); use a process per worker instead"
            )
        c = self._core
        data = request_bytes({**payload, "query_limit": self.query_limit})
        mark = self._mark_t()
        self._mark(ctypes.byref(mark))
        fid = c.PL_open_foreign_frame()
        try:
            args = c.PL_new_term_refs(2)
            c.PL_put_chars(args, c.PL_STRING | c.REP_UTF8, len(data), data)
            qid = c.PL_open_query(None, c.PL_Q_CATCH_EXCEPTION | c.PL_Q_NODEBUG, self._handle, args)
            try:
                if not c.PL_next_solution(qid):
                    raise PrologError(f"bridge:handle/2 failed on {payload.get('op')!r}")
                text = ctypes.c_char_p()
                length = ctypes.c_size_t()
                flags = c.CVT_STRING | c.REP_UTF8 | c.BUF_STACK
                if not self._get_nchars(args + 1, ctypes.byref(length), ctypes.byref(text), flags):
                    raise PrologError("bridge:handle/2 did not reply with a string")
                # surrogatepass: a lone surrogate a domain file wrote as '\uD83D' comes back
                reply_text = ctypes.string_at(text, length.value).decode("utf-8", "surrogatepass")
            finally:
                c.PL_cut_query(qid)
        finally:
            c.PL_discard_foreign_frame(fid)
            self._release(mark)
        reply: dict[str, Any] = json.loads(reply_text)
        error = reply.get("error")
        if error is not None:
            cls = ERROR_TYPES.get(error["type"], PrologError)
            raise cls(error["message"])
        return reply


def request_bytes(payload: dict[str, Any]) -> bytes:
    """``payload`` as the UTF-8 JSON text of a request.

    Characters go as themselves, not as ``\\u`` escapes: SWI-Prolog's JSON reader takes the
    escaped UTF-16 halves of a character outside the basic plane (🚕 is ``\\ud83d\\ude95``)
    as two characters, where UTF-8 carries it whole. A lone surrogate (a file name Python
    decoded with ``surrogateescape``) is no character Prolog can hold: a MalformedFactError.
    allow_nan=False: an infinite or NaN number is a ValueError here, not bad JSON there."""
    text = json.dumps(payload, allow_nan=False, ensure_ascii=False)
    try:
        return text.encode()
    except UnicodeEncodeError as e:
        bad = e.object[e.start : e.end]
        raise MalformedFactError(
            f"the {payload.get('op')!r} request holds {bad!a}, half of a UTF-16 pair and no "
            "character: text for Prolog must be valid Unicode"
        ) from None


def quote_atom(text: str) -> str:
    """``text`` written as a quoted Prolog atom (safe for any path, apostrophes included)."""
    return "'" + text.replace("\\", "\\\\").replace("'", "\\'") + "'"


_engine: Engine | None = None


def set_query_time_limit(seconds: float) -> None:
    """Bound every later request to the engine (loading a domain, a closure, a termination
    check) to ``seconds``; past it the request raises QueryTimeoutError. A plan request gets
    its planner time limit on top. The default is DEFAULT_QUERY_LIMIT."""
    if not (isinstance(seconds, (int, float)) and 0 < seconds < float("inf")):
        raise ValueError(
            f"the query time limit must be a positive number of seconds, not {seconds!r}"
        )
    get_engine().query_limit = float(seconds)


def get_engine() -> Engine:
    # pyswip embeds one engine per process; this is that one, started on first use.
    global _engine
    if _engine is None:
        _engine = Engine()
    return _engine
