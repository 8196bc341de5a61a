"""Probing a trained agent on fresh maps: does it read the latent facts, and head for its subgoals?

Two measurements, over many (map, cell) pairs: each map is a fresh reset, and on it the agent is
put on every cell it could stand on (``GridEnv.place_agent``), the rest of the map kept.

- **Grounding accuracy**, per latent field: how often the grounding network's reading of the
  image is the cell the facts give (taxi_at, agent_at).
- **Shortest-path agreement**, per lifted option: how often the option's greedy action starts
  a shortest path to its termination condition beta(o). The distances come from a
  breadth-first search over the agent's cell with the rest of the map fixed, each edge one
  step of the environment itself (so walls, rocks and trees block as they do in play) and
  Prolog deciding where beta(o) holds; at distance 1 the right action is the one that ends
  the option (taxi's pick at the passenger's depot). Only pairs where the option's operator
  applies and beta(o) does not yet hold count. Each option is probed on the state where the
  plan reaches it, the plan being walked by this shortest-path oracle (not by the agent), so
  drop(p1) is probed with p1 aboard even when the agent never learned to pick.

Nothing here knows a domain: the environment places the agent, the domain file says where
options end.
"""

from __future__ import annotations

import copy
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import gymnasium
import numpy as np

from hdreprel.agents import Agent, Controller, greedy_actions
from hdreprel.envs.base import Cell, GridEnv
from hdreprel.knowledge import Domain, Option, OptionStatus
from hdreprel.runs.evaluate import GreedyEpisode, action_mask

Facts = frozenset[str]


@dataclass(frozen=True)
class FieldAccuracy:
    """The grounding network's readings of one latent field, against the facts."""

    field: str
    """the latent fact the field encodes, e.g. ``taxi_at(_)``"""
    pairs: int
    correct: int

    @property
    def accuracy(self) -> float:
        return self.correct / self.pairs if self.pairs else float("nan")


@dataclass(frozen=True)
class OptionAgreement:
    """How often a lifted option's greedy action starts a shortest path to beta(o)."""

    option: str
    """the lifted option, ``name/arity``"""
    pairs: int
    agree: int

    @property
    def agreement(self) -> float:
        return self.agree / self.pairs if self.pairs else float("nan")


@dataclass(frozen=True)
class ProbeResult:
    """The probe of one run's networks on ``maps`` maps (reset seeds ``seed``, ``seed + 1``,
    ...); ``grounding`` is empty without a grounding network, ``options`` for the baseline."""

    maps: int
    seed: int
    grounding: tuple[FieldAccuracy, ...]
    options: tuple[OptionAgreement, ...]

    def to_json(self) -> dict[str, Any]:
        return {
            "maps": self.maps,
            "seed": self.seed,
            "grounding": [
                {"field": g.field, "pairs": g.pairs, "correct": g.correct, "accuracy": g.accuracy}
                for g in self.grounding
            ],
            "options": [
                {"option": o.option, "pairs": o.pairs, "agree": o.agree, "agreement": o.agreement}
                for o in self.options
            ],
        }


@dataclass
class OptionGraph:
    """One option on one map: for each cell the agent can stand on, its observation there,
    the option's status there, the number of steps to beta(o) (absent: unreachable), and the
    actions that start a shortest path."""

    option: Option
    observations: dict[Cell, tuple[dict[str, Any], dict[str, Any]]]
    statuses: dict[Cell, OptionStatus]
    distances: dict[Cell, int]
    best: dict[Cell, frozenset[int]]
    facts: frozenset[Facts] = field(default_factory=frozenset)
    """the facts of the map with the agent on each cell: whether a state is this map's"""

    def probed_cells(self) -> list[Cell]:
        """The cells whose pair counts: the operator applies, beta(o) does not hold, and
        beta(o) can be reached."""
        return [
            c
            for c, s in self.statuses.items()
            if s.applicable and not s.terminated and c in self.distances
        ]


def option_graph(domain: Domain, env: GridEnv, option: Option) -> OptionGraph:
    """The shortest paths of ``option`` over the agent's cell on ``env``'s current map (env
    itself is not changed)."""
    cache: dict[Facts, OptionStatus] = {}

    def status(facts: Facts) -> OptionStatus:
        if facts not in cache:
            cache[facts] = domain.option_status(option, facts)
        return cache[facts]

    work = copy.deepcopy(env)
    cells = env.agent_cells()
    observations = {c: work.place_agent(c) for c in cells}
    facts_at = {c: frozenset(info["facts"]) for c, (_, info) in observations.items()}
    assert isinstance(env.action_space, gymnasium.spaces.Discrete)
    ending: dict[Cell, set[int]] = {c: set() for c in cells}
    successors: dict[Cell, dict[int, Cell]] = {c: {} for c in cells}
    for c in cells:
        for action in range(int(env.action_space.n)):
            work.place_agent(c)
            _, _, terminated, _, info = work.step(np.int64(action))
            after = work.agent_cell
            facts = frozenset(info["facts"])
            if terminated or status(facts).terminated:
                ending[c].add(action)
            elif after != c:
                successors[c][action] = after
            if facts != facts_at.get(after):  # the step changed the map: start from it again
                work = copy.deepcopy(env)
    distances = {c: 1 for c in cells if ending[c]}
    predecessors: dict[Cell, list[Cell]] = {}
    for c, moves in successors.items():
        for after in moves.values():
            predecessors.setdefault(after, []).append(c)
    queue = deque(distances)
    while queue:
        here = queue.popleft()
        for before in predecessors.get(here, []):
            if before not in distances:
                distances[before] = distances[here] + 1
                queue.append(before)
    best = {
        c: frozenset(ending[c])
        if d == 1
        else frozenset(a for a, n in successors[c].items() if distances.get(n) == d - 1)
        for c, d in distances.items()
    }
    return OptionGraph(
        option,
        observations,
        {c: status(facts_at[c]) for c in cells},
        distances,
        best,
        frozenset(facts_at.values()),
    )


def grounding_accuracy(agent: Agent, env: GridEnv) -> list[tuple[int, int]]:
    """Per latent field, (pairs, correct) of the grounding network's readings with the agent
    on each cell of ``env``'s current map."""
    grounder = agent.grounder
    assert grounder is not None
    work = copy.deepcopy(env)
    placed = [work.place_agent(c) for c in env.agent_cells()]
    images = np.stack([obs["image"] for obs, _ in placed])
    read = grounder.read_classes(images)
    truth = np.stack([grounder.classes(info["facts"]) for _, info in placed])
    return [(len(placed), int(n)) for n in (read == truth).sum(axis=0)]


def probe(
    agent: Agent,
    env: gymnasium.Env[Any, Any],
    maps: int,
    seed: int,
    mask_noops: bool,
    progress: Callable[[int], None] | None = None,
) -> ProbeResult:
    """Probe ``agent`` on ``maps`` fresh maps of ``env`` (reset seeds from ``seed``); the
    greedy actions keep to the action mask where ``mask_noops``."""
    base = env.unwrapped
    if not isinstance(base, GridEnv):
        raise ValueError(f"{type(base).__name__} cannot place its agent: it is not a GridEnv")
    grounder = agent.grounder
    n_fields = 0 if grounder is None else len(grounder.layout.fields)
    read = np.zeros((n_fields, 2), dtype=np.int64)
    counts = {str(lifted): [0, 0] for lifted in agent.lifted_options}
    for m in range(maps):
        episode = GreedyEpisode.start(env, agent.greedy(), seed + m, mask_noops)
        if grounder is not None:
            read += np.asarray(grounding_accuracy(agent, base), dtype=np.int64).reshape(-1, 2)
        if agent.domain is not None:
            for lifted, (pairs, agree) in _walk_plan(agent.domain, episode, base).items():
                counts[lifted][0] += pairs
                counts[lifted][1] += agree
        if progress is not None:
            progress(m + 1)
    grounding: tuple[FieldAccuracy, ...] = ()
    if grounder is not None:
        grounding = tuple(
            FieldAccuracy(f.template, int(n), int(k))
            for f, (n, k) in zip(grounder.layout.fields, read, strict=True)
        )
    options = tuple(OptionAgreement(k, v[0], v[1]) for k, v in counts.items())
    return ProbeResult(maps, seed, grounding, options)


def _walk_plan(domain: Domain, episode: GreedyEpisode, base: GridEnv) -> dict[str, tuple[int, int]]:
    """Walk the plan of ``episode``'s greedy policy from its reset state with the
    shortest-path oracle choosing the actions, probing each option where the plan reaches
    it; per lifted option, (pairs, agreeing pairs)."""
    controller = episode.controller
    probed: set[Option] = set()
    counts: dict[str, tuple[int, int]] = {}
    graph: OptionGraph | None = None
    while (running := controller.running) is not None:
        option = controller.plan[running]
        facts = frozenset(episode.info["facts"])
        if graph is None or graph.option != option or facts not in graph.facts:
            graph = option_graph(domain, base, option)
        if option not in probed:
            probed.add(option)
            pairs, agree = _agreement(controller, graph, episode.mask_noops)
            before = counts.get(option.lifted, (0, 0))
            counts[option.lifted] = (before[0] + pairs, before[1] + agree)
        best = graph.best.get(base.agent_cell)
        if not best:
            break  # beta(o) cannot be reached from here: the oracle cannot go on
        episode.step(min(best))
        if not episode.running:
            break
    return counts


def _agreement(controller: Controller, graph: OptionGraph, mask_noops: bool) -> tuple[int, int]:
    """(pairs, pairs whose greedy action is in ``graph.best``) of the option ``controller``
    runs, ``graph.option``, on one map."""
    cells = graph.probed_cells()
    if not cells:
        return 0, 0
    inputs = [controller.policy_input(graph.observations[c][0]) for c in cells]
    masks = [action_mask(graph.observations[c][1], mask_noops) for c in cells]
    dqn = inputs[0][0]  # the running option's network, the same on every cell
    actions = greedy_actions(dqn, [i for _, i, _ in inputs], [v for _, _, v in inputs], masks)
    agree = sum(int(a) in graph.best[c] for c, a in zip(cells, actions, strict=True))
    return len(cells), agree
