"""Watching an environment's dynamics against the knowledge of its domain file.

The operators of a domain file (operator/4) are its model of what each option changes, and
the planner plans on them; an environment that does something else (a pour that also waters
a second plant) trains to a good score on a task it does not solve as the knowledge says,
and nothing would tell. :class:`DynamicsMonitor` watches every step's change of
``info["facts"]``: a step that changes only facts primitive actions move (the agent's cell)
costs two set operations and no Prolog call; any other change is sent to
prolog/dynamics.pl, whose header states what *explained* means (the events of event/4 and
one applicable operator grounding cover it). An unexplained change is a :class:`Surprise`;
repeats are counted per running option and fact pattern. Where an option's termination
condition holds, its operator's effects must hold too (:meth:`DynamicsMonitor.option_ended`).

``hdreprel check`` (hdreprel.envs.check) and every training run (hdreprel.runs) use it. No
torch here.
"""

from __future__ import annotations

from collections.abc import Sequence, Set
from dataclasses import dataclass, field

from hdreprel.knowledge import Change, Domain, Option, StepExplanation

SurpriseKey = tuple[str, tuple[tuple[str, bool], ...], str]
"""What repeats of one surprise share: the running lifted option ("" for none), the changed
facts' patterns with their signs, and the lifted option of the best-covering grounding."""


def action_text(action: int, names: Sequence[str] | None) -> str:
    """``action 5 (pour)``, or ``action 5`` where the actions have no names."""
    if names is not None and 0 <= action < len(names):
        return f"action {action} ({names[action]})"
    return f"action {action}"


@dataclass(frozen=True)
class Surprise:
    """One step whose change of facts the knowledge does not explain, where it happened."""

    seed: int | None
    step: int
    action: int
    option: Option | None
    """the option that chose the action (None: no option ran: a random walk, a flat agent)"""
    explanation: StepExplanation
    unmet: tuple[str, ...] = ()
    """for an option whose beta(o) held without its effects: each effect that did not hold
    (``adds in_taxi(p1)``); empty for an unexplained change"""

    @property
    def key(self) -> SurpriseKey:
        best = self.explanation.best
        return (
            "" if self.option is None else self.option.lifted,
            # an option ending without its effects is one kind per lifted option
            tuple(sorted((c.pattern, c.added) for c in self.explanation.changes))
            or (("beta without effects", True),),
            "" if best is None else best.option.lifted,
        )

    @property
    def what(self) -> str:
        """The kind of finding, as the check's lines name it."""
        return "effects" if self.unmet else "dynamics"

    def message(self, action_names: Sequence[str] | None = None) -> str:
        """The surprise in words: what changed, what the knowledge predicted there.

        ``watered(p2) became true, action 5 (pour); no applicable operator adds it (pour(p2)
        would, but its condition agent_at(cell(4,1)) does not hold); pour(p1) adds
        watered(p1)``"""
        running = "" if self.option is None else f", while {self.option} ran"
        if self.unmet:
            return (
                f"beta({self.option}) holds after {action_text(self.action, action_names)}, "
                f"but not its operator's effects: {', '.join(self.unmet)} (the planner "
                "assumes every effect of an option holds where it ends)"
            )
        changes = self.explanation.changes
        became = ", ".join(f"{c.fact} became {'true' if c.added else 'false'}" for c in changes)
        why = _why(changes)
        best = self.explanation.best
        if best is None:
            predicted = "no applicable operator predicts any of it"
        else:
            effects = [f"adds {', '.join(best.adds)}"] if best.adds else []
            effects += [f"deletes {', '.join(best.deletes)}"] if best.deletes else []
            predicted = f"{best.option} {' and '.join(effects)}"
        return f"{became}, {action_text(self.action, action_names)}{running}; {why}; {predicted}"


def _why(changes: Sequence[Change]) -> str:
    """Why the changed facts are unexplained, what of the knowledge names each, if anything:
    one clause per reason, the facts that share it joined (``adds holding(key) or deletes
    at(key,cell(5,6))``)."""
    reasons: dict[tuple[str, str], list[str]] = {}
    for change in changes:
        effect = f"{'adds' if change.added else 'deletes'} {change.fact}"
        if change.others:
            reason = ("other", str(change.others[0]))
        elif change.blocked:
            option, condition = change.blocked[0]
            reason = (str(option), condition)
        else:
            reason = ("nothing", "")
            effect = f"{'adds' if change.added else 'deletes'} {change.pattern}"
        reasons.setdefault(reason, []).append(effect)
    clauses = []
    for (kind, detail), effects in reasons.items():
        what = " or ".join(effects)
        if kind == "other":
            clauses.append(
                f"{detail} {what}, but not with the rest of the change: a step realises one "
                "option's effects"
            )
        elif kind == "nothing":
            clauses.append(
                f"no operator or event {what} (declare event/4 if the environment does this "
                "by itself)"
            )
        else:
            clauses.append(
                f"no applicable operator or event {what} ({kind} would, but its condition "
                f"{detail} does not hold before the step)"
            )
    return "; ".join(clauses)


@dataclass
class SurpriseRecord:
    """Every occurrence of one kind of surprise: the first, and how many there were."""

    first: Surprise
    count: int = 1


@dataclass
class DynamicsMonitor:
    """Checks each step's change of facts against the knowledge of ``domain``."""

    domain: Domain
    records: dict[SurpriseKey, SurpriseRecord] = field(default_factory=dict)
    seen: set[str] = field(default_factory=set)
    """lifted operators and events (``name/arity``) whose effects some step's change was, or
    held where the option's beta(o) came to hold"""
    surprises: int = 0
    """unexplained changes seen so far, repeats included"""
    _moved: dict[str, bool] = field(default_factory=dict, repr=False)

    def observe(
        self,
        before: Set[str],
        after: Set[str],
        action: int,
        seed: int | None,
        step: int,
        option: Option | None = None,
    ) -> Surprise | None:
        """Account for one step from the facts ``before`` to ``after``; the surprise, if
        the knowledge does not explain it (repeats are counted in ``records``)."""
        changed = before ^ after
        if not changed:
            return None
        unknown = [f for f in changed if f not in self._moved]
        if unknown:
            self._moved.update(self.domain.moved(unknown))
        if all(self._moved[f] for f in changed):
            return None
        explanation = self.domain.explain_step(sorted(before), sorted(after))
        if explanation.explained:
            if explanation.option is not None:
                self.seen.add(explanation.option.lifted)
            self.seen.update(e.lifted for e in explanation.events)
            return None
        return self._record(Surprise(seed, step, action, option, explanation))

    def option_ended(
        self,
        option: Option,
        start: Set[str],
        facts: Set[str],
        action: int,
        seed: int | None,
        step: int,
    ) -> Surprise | None:
        """Where beta(``option``) holds over ``facts`` (the option began over ``start``):
        the surprise, if its operator's effects do not all hold there."""
        unmet = self.domain.effects_unmet(option, sorted(start), sorted(facts))
        if not unmet:
            self.seen.add(option.lifted)
            return None
        return self._record(Surprise(seed, step, action, option, StepExplanation(False), unmet))

    def unchecked(self) -> tuple[str, ...]:
        """The lifted operators and events no change so far was the effect of, so that their
        effects were never compared with the environment's."""
        return tuple(n for n in (*self.domain.options, *self.domain.events) if n not in self.seen)

    def _record(self, surprise: Surprise) -> Surprise:
        self.surprises += 1
        record = self.records.get(surprise.key)
        if record is None:
            self.records[surprise.key] = SurpriseRecord(surprise)
        else:
            record.count += 1
        return surprise


__all__ = ["DynamicsMonitor", "Surprise", "SurpriseRecord", "action_text"]
