"""Calls into a domain's environment code, each with a time limit, as ``hdreprel check`` and
the check before training make them.

The environment a ``.toml`` names is the user's code, and ``check`` runs it to say what is
wrong with it in one line. :class:`UserCode` makes each call (the constructor, ``reset``,
``step``, ``close``, pickling) so that whatever it does ends as a :class:`UserCodeError`
naming the call, the file and line of the user's code at fault and what happened:

- **it raises**: the exception's type and message, at the innermost frame of the traceback
  that lies in the user's code (not hdreprel's, Gymnasium's or the standard library's);
- **it does not return** within the limit: the watchdog thread sends SIGALRM to the main
  thread, whose handler raises in the call; that stops any call that comes back to the
  interpreter (a Python loop, ``time.sleep``, I/O).
  A call blocked in C code that never comes back (a foreign function with the signal masked)
  is the watchdog thread's: at the limit plus :data:`GRACE` seconds it prints the one line,
  naming the line the main thread is stuck at, and ends the process with
  :data:`HUNG_STATUS`. A call that holds the interpreter's lock in C (a regular expression
  that backtracks for ever) stops the watchdog too: then ``faulthandler``, re-armed by the
  watchdog as a dead man's switch, prints the main thread's stack and exits with status 1,
  :data:`BACKSTOP` seconds later still;
- **it exits**: ``sys.exit()`` raises SystemExit, which is caught; ``os._exit`` (and
  ``posix._exit``, the same function) is replaced, while a UserCode is entered, by one that
  raises. That catches ``os._exit(0)``, and ``from os import _exit`` in a module imported
  inside it (``hdreprel check`` imports the entry point so), but not a reference taken
  before, nor C code's own ``exit()`` (through ctypes): that ends the process with its
  status, and ``hdreprel check`` without its verdict line (docs/environments.md).

The Prolog engine is never called inside a guarded call (it must stay on the main thread,
undisturbed): the limit is armed for the environment's call alone. No torch here.
"""

from __future__ import annotations

import faulthandler
import math
import os
import posix
import signal
import sys
import sysconfig
import threading
import time
import traceback
from collections.abc import Callable, Iterable, Sequence
from pathlib import Path
from types import FrameType, TracebackType
from typing import Any, TypeVar

import gymnasium
import numpy as np

DEFAULT_CALL_LIMIT = 10.0
"""Seconds one call of the environment's code may take under ``check`` (``--call-limit``)
and the check before training: a thousand times what a step of the shipped worlds takes,
and more than their constructors and pickling need."""
GRACE = 2.0
"""Seconds after the limit before the watchdog ends a call that SIGALRM could not stop."""
BACKSTOP = 5.0
"""Seconds after that before ``faulthandler`` ends a process whose watchdog cannot run."""
POLL = 0.1
"""How often the watchdog looks at the call in progress (so a call is stopped within this
many seconds after its limit)."""
BACKSTOP_POLLS = 10
"""The watchdog's polls between two pushes of faulthandler's backstop."""
HUNG_STATUS = 3
"""The exit status of a process the watchdog ends: hdreprel's for a domain with problems
(``hdreprel.cli.EXIT_DOMAIN``)."""

T = TypeVar("T")


class UserCodeError(Exception):
    """A call of the environment's code that raised, did not return in time, or exited."""

    def __init__(self, what: str, why: str, where: str | None, raised: bool) -> None:
        self.what, self.why, self.where, self.raised = what, why, where, raised
        super().__init__(f"{where + ': ' if where else ''}{what}: {why}")


class _Overran(BaseException):
    """Raised by SIGALRM in the call that overran (no ``except Exception`` swallows it)."""


class _Exited(BaseException):
    """Raised by the stand-in for ``os._exit`` during a call."""

    def __init__(self, status: int) -> None:
        self.status = status
        super().__init__(status)


def check_call_limit(seconds: float) -> float:
    """``--call-limit``: a finite number of seconds above 0 (ValueError naming the flag)."""
    if not (math.isfinite(seconds) and seconds > 0):
        raise ValueError(f"--call-limit must be a finite number of seconds above 0, not {seconds}")
    return float(seconds)


class UserCode:
    """Calls of one environment's code, each within ``limit`` seconds; a context manager
    that installs the SIGALRM handler (on the main thread), replaces ``os._exit`` and starts
    the watchdog.

    ``roots`` are the folders of the user's code (the declaration's ``python_path`` and the
    entry point module's folder): a traceback's line is taken from the innermost frame in
    them. ``describe`` turns an error into the line the watchdog prints before it ends the
    process (the check's own line, with its task, seed and step). Exceptions of the types
    ``passing`` go through as they are (hdreprel's own, raised where a call wraps some of
    hdreprel's code: a declaration error while the environment is made)."""

    def __init__(
        self,
        limit: float = DEFAULT_CALL_LIMIT,
        roots: Iterable[Path] = (),
        describe: Callable[[UserCodeError], str] = str,
        passing: tuple[type[Exception], ...] = (),
    ) -> None:
        self.limit = check_call_limit(limit)
        self.roots = tuple(Path(r).resolve() for r in roots)
        self.describe, self.passing = describe, passing
        self._call: tuple[int, str, float] | None = None
        """the call in progress: its number, what it is, and its deadline (monotonic)"""
        self._calls = 0
        self._interrupted = -1
        """the number of the call the watchdog interrupted with SIGALRM"""
        self._stop = threading.Event()
        self._watchdog: threading.Thread | None = None
        self._alarm = False
        self._previous: Any = None
        self._main = threading.main_thread().ident

    def __enter__(self) -> UserCode:
        if threading.current_thread() is threading.main_thread():
            self._previous = signal.signal(signal.SIGALRM, self._overran)
            self._alarm = True
        os._exit = posix._exit = _refuse_exit  # type: ignore[assignment]
        self._stop.clear()
        self._backstop()
        self._watchdog = threading.Thread(target=self._watch, name="hdreprel-watchdog", daemon=True)
        self._watchdog.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        if self._watchdog is not None:
            self._watchdog.join()
            self._watchdog = None
        faulthandler.cancel_dump_traceback_later()
        os._exit = posix._exit = _REAL_EXIT
        if self._alarm:
            signal.signal(signal.SIGALRM, self._previous or signal.SIG_DFL)
            self._alarm = False

    def run(self, what: str, call: Callable[..., T], *args: Any, **kwargs: Any) -> T:
        """``call(*args, **kwargs)``, the environment's code, within the limit; raises
        UserCodeError (``what`` names the call: ``env.step(3)``) for whatever it does but
        return. KeyboardInterrupt goes through. The watchdog keeps the time (no timer to set
        per call: a check makes tens of thousands)."""
        try:
            try:
                self._calls += 1
                self._call = (self._calls, what, time.monotonic() + self.limit)
                return call(*args, **kwargs)
            finally:
                self._call = None
        except _Overran as e:
            raise self._error(what, f"did not return within {self.limit:g} s", e) from None
        except _Exited as e:
            raise self._error(what, f"called os._exit({e.status})", e) from None
        except SystemExit as e:
            raise self._error(what, f"called sys.exit({e.code!r})", e) from None
        except self.passing:
            raise
        except Exception as e:  # whatever the user's code raises
            raise self._error(what, f"raised {_exception_text(e)}", e, raised=True) from None

    def _overran(self, signum: int, frame: FrameType | None) -> None:
        """SIGALRM's handler, on the main thread: raise in the call that overran, if it is
        still the one in progress (it may have returned as the watchdog sent the signal)."""
        call = self._call
        if call is not None and call[0] == self._interrupted:
            raise _Overran

    def _error(self, what: str, why: str, e: BaseException, raised: bool = False) -> UserCodeError:
        return UserCodeError(what, why, self.line_of(_frames_of(e.__traceback__)), raised)

    def line_of(self, frames: Sequence[tuple[str, int]]) -> str | None:
        """``file:line`` of the innermost of ``frames`` (outermost first) in the user's code."""
        for filename, line in reversed(frames):
            if self._is_users(filename):
                return f"{filename}:{line}"
        return None

    def _is_users(self, filename: str) -> bool:
        path = Path(filename)
        if not path.is_absolute() or any(path.is_relative_to(d) for d in _NOT_USERS):
            return False
        return any(path.is_relative_to(r) for r in self.roots)

    def _backstop(self) -> None:
        """faulthandler's dead man's switch, pushed on while the watchdog runs: it ends the
        process (status 1, the stack printed) where the interpreter's lock is held in C code
        so long that the watchdog cannot run."""
        faulthandler.dump_traceback_later(
            self.limit + GRACE + BACKSTOP, exit=True, file=sys.__stderr__ or 2
        )

    def _watch(self) -> None:
        """The watchdog: interrupts a call at its deadline (SIGALRM to the main thread, whose
        handler raises in it), ends the process where the call outlives it by GRACE seconds
        (blocked where the handler cannot run), and pushes faulthandler's backstop on."""
        signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGALRM})  # the main thread's alone
        polls = 0
        while not self._stop.wait(POLL):
            polls += 1
            if polls % BACKSTOP_POLLS == 0:
                self._backstop()
            call = self._call
            if call is None:
                continue
            number, what, deadline = call
            now = time.monotonic()
            if now >= deadline and self._alarm and self._interrupted != number:
                self._interrupted = number
                signal.pthread_kill(self._main or 0, signal.SIGALRM)
            if now < deadline + GRACE:
                continue
            frame = sys._current_frames().get(self._main or 0)
            why = (
                f"did not return within {self.limit:g} s, nor {GRACE:g} s after it was "
                "interrupted (blocked in C code?)"
            )
            error = UserCodeError(what, why, self.line_of(_stack_of(frame)), raised=False)
            print(f"hdreprel: {self.describe(error)}", file=sys.__stderr__, flush=True)
            _REAL_EXIT(HUNG_STATUS)


_REAL_EXIT = os._exit
_NOT_USERS = tuple(
    Path(p).resolve()
    for p in (
        Path(__file__).parents[1],  # hdreprel
        Path(gymnasium.__file__).parent,
        Path(np.__file__).parent,
        sysconfig.get_paths()["stdlib"],
    )
)
"""Folders whose frames are never the user's code, even under a python_path folder."""


def _refuse_exit(status: int) -> None:
    raise _Exited(status)


def _frames_of(tb: TracebackType | None) -> list[tuple[str, int]]:
    return [(f.filename, f.lineno or 0) for f in traceback.extract_tb(tb)]


def _stack_of(frame: FrameType | None) -> list[tuple[str, int]]:
    return [(f.filename, f.lineno or 0) for f in traceback.extract_stack(frame)] if frame else []


def _exception_text(e: BaseException) -> str:
    text = str(e).strip().splitlines()
    return f"{type(e).__name__}: {text[0]}" if text else type(e).__name__


__all__ = [
    "DEFAULT_CALL_LIMIT",
    "HUNG_STATUS",
    "UserCode",
    "UserCodeError",
    "check_call_limit",
]
