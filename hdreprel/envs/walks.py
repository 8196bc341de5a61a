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
from collections import deque
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any, Protocol

import gymnasium
import numpy as np
from numpy.typing import NDArray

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

    def reset(self, env: gymnasium.Env[Any, Any], facts: frozenset[str] | None) -> None: ...

    def act(self, env: gymnasium.Env[Any, Any], legal: NDArray[np.int64]) -> int: ...

    def stepped(self, facts: frozenset[str] | None, terminated: bool) -> Ended | None: ...


@dataclass
class RandomWalk:
    """A uniformly random legal action at every step."""

    rng: np.random.Generator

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
            self.path = shortest_actions(env, legal, lambda facts: ends(option, facts)) or []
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
    """beta(o) over facts, each asked of Prolog once: the searches of one check meet the
    same states again and again (the taxi's cells, with the passengers where they were)."""

    def __init__(self, domain: Domain) -> None:
        self.domain = domain
        self.known: dict[tuple[Option, frozenset[str]], bool] = {}

    def __call__(self, option: Option, facts: frozenset[str]) -> bool:
        key = (option, facts)
        if key not in self.known:
            self.known[key] = self.domain.terminated(option, facts)
        return self.known[key]


def shortest_actions(
    env: gymnasium.Env[Any, Any],
    legal: NDArray[np.int64],
    reached: Callable[[frozenset[str]], bool] = lambda facts: False,
    limit: int = SEARCH_STEPS,
) -> list[int] | None:
    """The shortest actions from ``env``'s state (whose mask allows ``legal``) to one where
    ``reached`` holds of the facts or the episode terminates, found breadth-first over
    pickled copies of ``env``, states told apart by their facts; None where there is none
    within ``limit`` steps of the copies, or ``env`` does not pickle. Exact for an
    environment whose facts are its whole state and whose steps are deterministic (every
    bundled one): the plan-choice report's shortest episodes are measured so."""
    try:
        root = pickle.dumps(env)
    except Exception:  # whatever the user's env raises; the contract reports it
        return None
    frontier: deque[tuple[bytes, list[int], NDArray[np.int64]]] = deque([(root, [], legal)])
    seen: set[frozenset[str]] = set()
    steps = 0
    while frontier:
        blob, path, actions = frontier.popleft()
        for action in actions:
            if steps >= limit:
                return None
            steps += 1
            copy = pickle.loads(blob)
            _, _, terminated, truncated, info = copy.step(int(action))
            given = info.get("facts") if isinstance(info, Mapping) else None
            if terminated:
                return [*path, int(action)]
            if truncated or not isinstance(given, (frozenset, set)):
                continue
            facts = frozenset(given)
            if facts in seen:
                continue
            seen.add(facts)
            if reached(facts):
                return [*path, int(action)]
            frontier.append((pickle.dumps(copy), [*path, int(action)], legal_actions(info)))
    return None


def legal_actions(info: Any, actions: int | None = None) -> NDArray[np.int64]:
    """The actions ``info["action_mask"]`` allows (all ``actions`` where it has none)."""
    mask = info.get("action_mask") if isinstance(info, Mapping) else None
    if mask is None:
        return np.arange(actions or 1)
    legal = np.flatnonzero(np.asarray(mask))
    return legal if legal.size else np.arange(len(mask))


__all__ = ["Ended", "PlanWalk", "RandomWalk", "Walk", "legal_actions", "shortest_actions"]
