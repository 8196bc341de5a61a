"""A run's watch on its environment's dynamics: each change of facts the knowledge does not
explain, recorded in the run folder as training goes.

``hdreprel train``'s pre-flight check refuses an environment whose shallow steps the domain
file does not predict; a bug that only deep states reach (the pour of the fourth plant)
shows only while training. :class:`DynamicsWatch` puts every training step through the
check's own :class:`~hdreprel.envs.dynamics.DynamicsMonitor`: each unexplained change is
counted per running option and fact pattern (its count, and the step and seed where it was
first seen) in ``dynamics.json``; the first is a warning on the console; metrics.csv's
``unexplained`` column counts them all so far. ``--no-watch-dynamics`` builds
:class:`NoWatch` instead, and the run has no such column and no such file.
"""

from __future__ import annotations

import json
import sys
from collections.abc import Mapping, Sequence, Set
from dataclasses import dataclass, field
from typing import Any, Protocol

from hdreprel.agents.executor import OptionEnd, OptionStep
from hdreprel.envs.dynamics import DynamicsMonitor, Surprise, SurpriseRecord
from hdreprel.knowledge import Domain, Option
from hdreprel.runs.folder import RunFolder

DYNAMICS_FILE = "dynamics.json"
COLUMN = "unexplained"
"""metrics.csv's column: the unexplained changes of facts so far, repeats included."""


class Watch(Protocol):
    """What the training drivers tell of each step, and what the run folder keeps of it."""

    columns: tuple[str, ...]
    """metrics.csv's columns it adds"""

    def step(
        self,
        before: Mapping[str, Any],
        after: Mapping[str, Any],
        action: int,
        option_step: OptionStep | None,
        terminated: bool,
        step: int,
    ) -> None: ...

    def row(self) -> dict[str, Any]: ...

    def write(self) -> None: ...

    def state_dict(self) -> dict[str, Any]: ...

    def load_state_dict(self, state: Mapping[str, Any] | None) -> None: ...


@dataclass
class NoWatch:
    """No watch on the dynamics (``--no-watch-dynamics``)."""

    columns: tuple[str, ...] = ()

    def step(
        self,
        before: Mapping[str, Any],
        after: Mapping[str, Any],
        action: int,
        option_step: OptionStep | None,
        terminated: bool,
        step: int,
    ) -> None:
        pass

    def row(self) -> dict[str, Any]:
        return {}

    def write(self) -> None:
        pass

    def state_dict(self) -> dict[str, Any]:
        return {}

    def load_state_dict(self, state: Mapping[str, Any] | None) -> None:
        pass


@dataclass
class DynamicsWatch:
    """Every training step of a run of seed ``seed`` checked against ``domain``'s knowledge."""

    domain: Domain
    folder: RunFolder
    seed: int
    action_names: tuple[str, ...] = ()
    columns: tuple[str, ...] = (COLUMN,)
    monitor: DynamicsMonitor = field(init=False)
    warned: bool = False
    _option: Option | None = None
    _start: Set[str] = frozenset()

    def __post_init__(self) -> None:
        self.monitor = DynamicsMonitor(self.domain)

    def step(
        self,
        before: Mapping[str, Any],
        after: Mapping[str, Any],
        action: int,
        option_step: OptionStep | None,
        terminated: bool,
        step: int,
    ) -> None:
        """One training step, from the info ``before`` it to the info ``after`` it;
        ``option_step`` is what it meant to the running option (None: no option ran)."""
        facts0, facts = _facts(before), _facts(after)
        if facts0 is None or facts is None:
            return
        option = None if option_step is None else option_step.option
        if option != self._option:
            self._option, self._start = option, facts0
        surprise = self.monitor.observe(facts0, facts, action, self.seed, step, option)
        if (
            option is not None
            and option_step is not None
            and option_step.end is OptionEnd.SUBGOAL
            and not terminated
        ):
            ended = self.monitor.option_ended(option, self._start, facts, action, self.seed, step)
            surprise = surprise or ended
            self._option = None
        if surprise is not None and not self.warned:
            self.warned = True
            message = surprise.message(self.action_names)
            print(
                f"hdreprel: warning: {self.domain.file}: the environment did what the domain "
                f"file does not predict at step {step:,}: {message}; every such change is "
                f"counted in {self.folder.path / DYNAMICS_FILE}",
                file=sys.stderr,
            )

    def row(self) -> dict[str, Any]:
        return {COLUMN: self.monitor.surprises}

    def write(self) -> None:
        """``dynamics.json``: what the watch found so far."""
        report = {
            "unexplained": self.monitor.surprises,
            "kinds": [_record_json(r, self.action_names) for r in self.monitor.records.values()],
            "unchecked": list(self.monitor.unchecked()),
        }
        self.folder.write_atomic(
            self.folder.path / DYNAMICS_FILE, json.dumps(report, indent=2) + "\n"
        )

    def state_dict(self) -> dict[str, Any]:
        """What a checkpoint keeps, for a resume to go on counting where it left off."""
        monitor = self.monitor
        return {
            "surprises": monitor.surprises,
            "records": list(monitor.records.values()),
            "seen": sorted(monitor.seen),
            "warned": self.warned,
        }

    def load_state_dict(self, state: Mapping[str, Any] | None) -> None:
        """Restore ``state_dict``'s (None: a checkpoint from before the watch, counted anew)."""
        if not state:
            return
        monitor = self.monitor
        monitor.surprises = int(state["surprises"])
        monitor.records = {r.first.key: r for r in state["records"]}
        monitor.seen = set(state["seen"])
        self.warned = bool(state["warned"])


def _facts(info: Mapping[str, Any]) -> Set[str] | None:
    facts = info.get("facts") if isinstance(info, Mapping) else None
    return facts if isinstance(facts, (frozenset, set)) else None


def _record_json(record: SurpriseRecord, action_names: Sequence[str]) -> dict[str, Any]:
    first: Surprise = record.first
    option, changes, predicted = first.key
    return {
        "option": option or None,
        "changes": [{"pattern": p, "became": "true" if added else "false"} for p, added in changes],
        "predicted_by": predicted or None,
        "count": record.count,
        "first": {
            "seed": first.seed,
            "step": first.step,
            "action": first.action,
            "message": first.message(action_names),
        },
    }


__all__ = ["COLUMN", "DYNAMICS_FILE", "DynamicsWatch", "NoWatch", "Watch"]
