"""How ``hdreprel check`` chooses its actions: random legal ones, or along the planner's plans.

Random legal walks cover the shallow states well and rarely reach the deep ones: the taxi
seldom carries a passenger to its destination, the Craftworld agent seldom brings the axe
to the wheat. :class:`PlanWalk` drives each episode along the planner's own plan instead:
each option is stepped until its termination condition beta(o) holds, along the shortest
sequence of actions that a breadth-first search over copies of the environment finds (the
contract requires that it pickles; states are told apart by their facts). So every operator
of a task fires, and its effects meet the environment's (hdreprel.envs.dynamics). Where the
search finds no way, the walk goes on at random. No torch here.
"""

from __future__ import annotations

import pickle
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, Protocol

import gymnasium
import numpy as np
from numpy.typing import NDArray

from hdreprel.envs.calls import UserCode, UserCodeError
from hdreprel.knowledge import Domain, NoPlanError, Option, PlanTimeoutError

SEARCH_STEPS = 4_000
"""Environment steps (on copies) one search for an option's way to beta(o) may take."""
OPTION_STEPS = 100
"""Steps an option of the plan may run before the walk plans again from where it stands."""
PLAN_SECONDS = 5.0


@dataclass(frozen=True)
class Ended:
    """An option whose beta(o) came to hold: the facts where it began."""

    option: Option
    start: frozenset[str]


class Walk(Protocol):
    """Chooses each action of the check's episodes."""

    @property
    def option(self) -> Option | None:
        """The option the walk runs (None: none)."""
        ...

    def reset(self, env: gymnasium.Env[Any, Any], facts: frozenset[str] | None) -> None: ...

    def act(self, env: gymnasium.Env[Any, Any], legal: NDArray[np.int64]) -> int: ...

    def stepped(self, facts: frozenset[str] | None, terminated: bool) -> Ended | None: ...


@dataclass
class RandomWalk:
    """A uniformly random legal action at every step."""

    rng: np.random.Generator

    @property
    def option(self) -> Option | None:
        return None

    def reset(self, env: gymnasium.Env[Any, Any], facts: frozenset[str] | None) -> None:
        pass

    def act(self, env: gymnasium.Env[Any, Any], legal: NDArray[np.int64]) -> int:
        return int(self.rng.choice(legal))

    def stepped(self, facts: frozenset[str] | None, terminated: bool) -> Ended | None:
        return None


@dataclass
class PlanWalk:
    """Each option of the plan for ``goal``, from the reset state, stepped until beta(o)."""

    domain: Domain
    goal: str
    rng: np.random.Generator
    plan: list[Option] = field(default_factory=list)
    start: frozenset[str] = frozenset()
    facts: frozenset[str] = frozenset()
    path: list[int] = field(default_factory=list)
    option_steps: int = 0
    code: UserCode | None = None
    """how the searches call the environment's code (None: directly)"""
    terminated: _Terminations = field(init=False)

    def __post_init__(self) -> None:
        self.terminated = _Terminations(self.domain)

    @property
    def option(self) -> Option | None:
        """The option the walk runs (None: none, it walks at random)."""
        return self.plan[0] if self.plan else None

    def reset(self, env: gymnasium.Env[Any, Any], facts: frozenset[str] | None) -> None:
        self.facts = facts or frozenset()
        self._plan()

    def act(self, env: gymnasium.Env[Any, Any], legal: NDArray[np.int64]) -> int:
        option = self.option
        if option is not None and not self.path:
            ends = self.terminated
            way = shortest_actions(
                env, legal, lambda states: ends.many(option, states), code=self.code
            )
            self.path = way or []
            if not self.path:
                self.plan = []  # no way to its subgoal: random from here on
        return self.path.pop(0) if self.path else int(self.rng.choice(legal))

    def stepped(self, facts: frozenset[str] | None, terminated: bool) -> Ended | None:
        option = self.option
        if facts is None or terminated or option is None:
            self.plan = []
            return None
        self.facts, self.option_steps = facts, self.option_steps + 1
        if self.terminated(option, facts):
            ended = Ended(option, self.start)
            self.plan.pop(0)
            self._next_option()
            return ended
        if self.option_steps >= OPTION_STEPS:
            self._plan()
        return None

    def _plan(self) -> None:
        try:
            self.plan = list(self.domain.plan(self.facts, self.goal, PLAN_SECONDS))
        except (NoPlanError, PlanTimeoutError):  # the contract reports a reset without plan
            self.plan = []
        self._next_option()

    def _next_option(self) -> None:
        """Skip the options whose subgoal already holds, and start the next."""
        while self.plan and self.terminated(self.plan[0], self.facts):
            self.plan.pop(0)
        self.start, self.path, self.option_steps = self.facts, [], 0


class _Terminations:
    """beta(o) over facts, each asked of Prolog once, and a search's whole layer in one
    call: the searches of one check meet the same states again and again (the taxi's cells,
    with the passengers where they were)."""

    def __init__(self, domain: Domain) -> None:
        self.domain = domain
        self.known: dict[tuple[Option, frozenset[str]], bool] = {}

    def __call__(self, option: Option, facts: frozenset[str]) -> bool:
        return self.many(option, [facts])[0]

    def many(self, option: Option, states: Sequence[frozenset[str]]) -> list[bool]:
        asked = [f for f in dict.fromkeys(states) if (option, f) not in self.known]
        for facts, done in zip(asked, self.domain.terminated_in(option, asked), strict=True):
            self.known[(option, facts)] = done
        return [self.known[(option, f)] for f in states]


Reached = Callable[[Sequence[frozenset[str]]], Sequence[bool]]
"""Whether each of several states (their facts) is one a search looks for."""


def shortest_actions(
    env: gymnasium.Env[Any, Any],
    legal: NDArray[np.int64],
    reached: Reached | None = None,
    limit: int = SEARCH_STEPS,
    code: UserCode | None = None,
) -> list[int] | None:
    """The shortest actions from ``env``'s state (whose mask allows ``legal``) to one where
    the episode terminates or, given ``reached``, that it holds of, found breadth-first over
    pickled copies of ``env``, states told apart by their facts, a layer at a time (so that
    ``reached`` is asked once a layer); None where there is none within ``limit`` steps of
    the copies, or ``env`` does not pickle. Exact for an environment whose facts are its
    whole state and whose steps are deterministic (every bundled one): the plan-choice
    report's shortest episodes are measured so. ``code`` makes each call of the environment's
    code (a UserCodeError for one that raises, hangs or exits, but for pickling ``env``
    raising: the twin of ``hdreprel check`` reports that)."""
    run = _direct if code is None else code.run
    try:  # the environment itself: its wrappers' state (a time limit) is no part of a way
        root = run("pickle.dumps(env.unwrapped)", pickle.dumps, env.unwrapped)
    except UserCodeError as e:
        if not e.raised:
            raise
        return None
    except Exception:  # whatever the user's env raises; the contract reports it
        return None
    layer: list[tuple[bytes, list[int], NDArray[np.int64]]] = [(root, [], legal)]
    seen: set[frozenset[str]] = set()
    steps = 0
    while layer:
        found: list[tuple[Any, list[int], frozenset[str], NDArray[np.int64]]] = []
        for blob, path, actions in layer:
            for action in actions:
                if steps >= limit:
                    return None
                steps += 1
                copy = run("pickle.loads(pickle.dumps(env.unwrapped))", pickle.loads, blob)
                _, _, terminated, truncated, info = run(
                    f"env.step({action}) of a pickled copy (the planned walk's search)",
                    copy.step,
                    int(action),
                )
                if terminated:
                    return [*path, int(action)]
                given = info.get("facts") if isinstance(info, Mapping) else None
                if truncated or not isinstance(given, (frozenset, set)):
                    continue
                facts = frozenset(given)
                if facts not in seen:
                    seen.add(facts)
                    found.append((copy, [*path, int(action)], facts, legal_actions(info)))
        if reached is not None and found:
            hits = reached([facts for _, _, facts, _ in found])
            for hit, (_, path, _, _) in zip(hits, found, strict=True):
                if hit:
                    return path
        layer = [
            (run("pickle.dumps(env.unwrapped)", pickle.dumps, copy), path, actions)
            for copy, path, _, actions in found
        ]
    return None


def _direct(what: str, call: Callable[..., Any], *args: Any) -> Any:
    """A call of the environment's code as it is, ``what`` unused (no UserCode given)."""
    return call(*args)


def legal_actions(info: Any, actions: int | None = None) -> NDArray[np.int64]:
    """The actions ``info["action_mask"]`` allows (all ``actions`` where it has none)."""
    mask = info.get("action_mask") if isinstance(info, Mapping) else None
    if mask is None:
        return np.arange(actions or 1)
    legal = np.flatnonzero(np.asarray(mask))
    return legal if legal.size else np.arange(len(mask))


__all__ = ["Ended", "PlanWalk", "RandomWalk", "Walk", "legal_actions", "shortest_actions"]
