"""``hdreprel check``: does a domain's environment keep the contract its domain file declares?

A domain file says how the object vector encodes each structured fact (observation_field/2),
which facts the image alone shows (latent/1, latent_field/1) and what the tasks' goals are; its
environment must agree, or an agent trains on inputs that mean something else and fails
without a word (two swapped fields train to 0.05 greedy success where the right file gives
0.95). This module steps the environment with random legal actions over several seeds and
checks, at every step, what docs/environments.md specifies:

- the observation: the keys ``image`` and ``objects``, float32, the shapes of its
  ``observation_space``, the vector as long as the declaration's layout, image values that
  the replay buffers store exactly (:data:`hdreprel.envs.base.IMAGE_SCALE`);
- ``info["facts"]``: every fact in the domain's vocabulary, and each declared field decodes to
  exactly the structured facts given (this catches swapped or shifted fields);
- the latent facts: on the grid their latent_field/1 names (one pixel per cell of the
  image), and readable off the image (two equal images never carry different latent facts);
- ``info["action_mask"]``: an integer 0/1 array, one entry per action, some action legal;
- the environment pickles, and its unpickled copy steps exactly as it does (a checkpoint
  keeps it, to resume a run exactly);
- the goal: a plan exists from every reset state, and the planner has nothing left to do
  where an episode terminates (termination means success).

This module is the driver: it makes the environments, steps them, pickles a twin and runs
Gymnasium's own checker first; the per-observation checks are :mod:`hdreprel.envs.contract`'s.
Every disagreement is one :class:`Disagreement` naming the field or key, the fact, the seed
and the step. ``hdreprel train`` and ``hdreprel experiment --check`` run a short check
(:data:`PREFLIGHT_STEPS`) before anything is made, so a mismatch never trains. No torch here.
"""

from __future__ import annotations

import pickle
import time
import warnings
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import gymnasium
import numpy as np

from hdreprel.declarations import Declaration, load_declaration
from hdreprel.envs.contract import Contract, Disagreement, Findings, observation_slots
from hdreprel.envs.dynamics import DynamicsMonitor, Surprise
from hdreprel.envs.presets import action_names, make_task
from hdreprel.envs.registration import check_entry_point
from hdreprel.envs.walks import PlanWalk, RandomWalk, Walk
from hdreprel.errors import FileKeyError
from hdreprel.knowledge import Domain, load_domain
from hdreprel.train_flags import domain_presets

DEFAULT_STEPS = 10_000
"""Environment steps per task of a full ``hdreprel check``."""
PREFLIGHT_STEPS = 300
"""Environment steps of the short check that ``train`` and ``experiment --check`` run first."""
PLANNED_STEPS = 1_500
"""The most steps of a task's check that walk along the planner's plans (the first half of
them, up to this): enough for every option of a plan to run in many episodes, and the
searches that steer them cost ten times a random step."""
TWIN_AT = 5
"""The step of the first episode at which the environment is pickled (a checkpoint keeps it
that way) and its copy stepped beside it, which must then behave exactly as it does."""
TWIN_STEPS = 20
DOMAIN_FILE_WHATS = ("field ", "latent_field ", "task ", "terminated", "dynamics", "effects")
"""What a disagreement concerns where the domain file declares it (its line names that file)."""


@dataclass(frozen=True)
class TaskCheck:
    """What checking one task found."""

    task: str
    steps: int
    episodes: int
    seeds: tuple[int, ...]
    seconds: float
    disagreements: tuple[Disagreement, ...]
    unchecked: tuple[str, ...] = ()
    """lifted operators and events whose effects no step of the walk showed (so unchecked)"""


@dataclass(frozen=True)
class CheckReport:
    """What ``hdreprel check`` found for a domain: its declaration, and each task checked."""

    declaration: Declaration
    tasks: tuple[TaskCheck, ...]

    @property
    def disagreements(self) -> tuple[Disagreement, ...]:
        return tuple(d for t in self.tasks for d in t.disagreements)

    def lines(self) -> list[str]:
        """Each disagreement as one line that starts with the file to look at first: the
        domain file for what it declares (a field, a latent field, a task), else the
        declaration, which names the environment."""
        domain = self.declaration.domain_file
        return [
            f"{domain if d.what.startswith(DOMAIN_FILE_WHATS) else self.declaration.file}: {d}"
            for d in self.disagreements
        ]


class EnvironmentMismatch(FileKeyError):
    """An environment that breaks its domain's contract: each disagreement on its own line."""

    def __init__(self, report: CheckReport) -> None:
        self.report = report
        lines = report.lines()
        super().__init__(
            report.declaration.file,
            "",
            f"the environment disagrees with {report.declaration.domain_file.name} "
            f"({len(lines)} disagreement{'s' * (len(lines) != 1)}; hdreprel check "
            f"{report.declaration.domain} tells more):\n" + "\n".join(lines),
        )


def check_domain(
    domain: str | Path,
    tasks: Sequence[str] | None = None,
    steps: int = DEFAULT_STEPS,
    first_seed: int = 0,
    trusted: bool = False,
) -> CheckReport:
    """Check the environment of ``domain`` against its domain file: each task of ``tasks``
    (default: every declared task) for ``steps`` environment steps, episodes seeded
    ``first_seed``, ``first_seed + 1``, ... Raises DomainLoadError or DeclarationError for a
    domain that does not load, ValueError for an unknown task."""
    if steps < 1:
        raise ValueError(f"--steps must be at least 1, not {steps}")
    knowledge = load_domain(domain, trusted=trusted)
    declaration = load_declaration(domain)
    domain_presets(declaration.domain)  # its [train] table, as train reads it
    check_entry_point(declaration)
    names = list(declaration.tasks) if tasks is None else list(tasks)
    presets = [declaration.task(name) for name in names]  # unknown names fail before any step
    return CheckReport(
        declaration,
        tuple(_check_task(knowledge, declaration, p.task, steps, first_seed) for p in presets),
    )


def preflight(domain: str | Path, task: str) -> None:
    """The short check ``train`` runs before it builds anything: raises EnvironmentMismatch
    when the environment of ``task`` disagrees with the domain file."""
    report = check_domain(domain, [task], PREFLIGHT_STEPS)
    if report.disagreements:
        raise EnvironmentMismatch(report)


# --- one task ------------------------------------------------------------------------------


def _check_task(
    domain: Domain, declaration: Declaration, task: str, steps: int, first_seed: int
) -> TaskCheck:
    started = time.perf_counter()
    found = Findings(task)
    preset = declaration.task(task)
    if preset.goal not in domain.tasks:
        found.add(
            f"tasks.{task}.goal",
            f"{preset.goal!r} is not a task of {domain.file.name} (its tasks: "
            f"{', '.join(domain.tasks)})",
        )
        return TaskCheck(task, 0, 0, (), time.perf_counter() - started, found.result())
    env = make_task(declaration.domain, task)
    monitor = DynamicsMonitor(domain)
    names = action_names(declaration, env)
    try:
        _gymnasium_checker(declaration.domain, task, found)
        contract = Contract(domain, env, preset.goal, found)
        done, seed = 0, first_seed
        seeds: list[int] = []
        rng = np.random.default_rng(first_seed)
        twin: _Twin | None = None
        planned, random_walk = PlanWalk(domain, preset.goal, rng), RandomWalk(rng)
        while done < steps and not contract.broken:
            # the first half of the steps (at most PLANNED_STEPS) along the planner's plans,
            # the rest at random
            walk: Walk = planned if done < min(steps // 2, PLANNED_STEPS) else random_walk
            found.seed, found.step = seed, 0
            obs, info = env.reset(seed=seed)
            seeds.append(seed)
            facts = contract.reset(obs, info)
            walk.reset(env, facts)
            for step in range(1, steps - done + 1):
                if contract.broken:
                    break
                if step == TWIN_AT and twin is None:
                    twin = _Twin.of(env, found)
                running = walk.option
                action = walk.act(env, contract.legal)
                obs, reward, terminated, truncated, info = env.step(action)
                done += 1
                found.step = step
                before, facts = facts, contract.step(obs, reward, terminated, truncated, info)
                if before is not None and facts is not None:
                    _note(found, monitor.observe(before, facts, action, seed, step, running), names)
                ended = walk.stepped(facts, bool(terminated))
                if ended is not None and facts is not None:
                    _note(
                        found,
                        monitor.option_ended(ended.option, ended.start, facts, action, seed, step),
                        names,
                    )
                if twin is not None:
                    twin.step(action, (obs, reward, terminated, truncated, info))
                if terminated or truncated or contract.broken:
                    break
            seed += 1
    finally:
        env.close()
    return TaskCheck(
        task,
        done,
        len(seeds),
        tuple(seeds),
        time.perf_counter() - started,
        found.result(),
        monitor.unchecked(),
    )


def _note(found: Findings, surprise: Surprise | None, names: Sequence[str]) -> None:
    """A surprise of the dynamics monitor as a disagreement, its action named by ``names``;
    repeats are counted by what changed and what was predicted, whichever option ran (a
    walk's option is no agent's)."""
    if surprise is not None:
        found.add(surprise.what, surprise.message(names), repr(surprise.key[1:]))


class _Twin:
    """A pickled and unpickled copy of the environment, stepped with the same actions: a
    resumed run continues from such a copy, so it must go on exactly as the original."""

    def __init__(self, env: gymnasium.Env[Any, Any], found: Findings) -> None:
        self.env, self.found, self.left = env, found, TWIN_STEPS

    @classmethod
    def of(cls, env: gymnasium.Env[Any, Any], found: Findings) -> _Twin | None:
        try:
            return cls(pickle.loads(pickle.dumps(env)), found)
        except Exception as e:  # whatever pickling the user's env raises
            found.add("pickle", f"the environment cannot be pickled ({type(e).__name__}: {e}); "
                      "a checkpoint keeps it to resume a run exactly")  # fmt: skip
            return None

    def step(self, action: int, original: tuple[Any, ...]) -> None:
        if self.left <= 0:
            return
        self.left -= 1
        copy = self.env.step(action)
        same = all(_same(a, b) for a, b in zip(copy, original, strict=True))
        if not same:
            self.found.add(
                "pickle",
                "a pickled and restored copy of the environment, given the same actions, "
                "returns something else: a resumed run would not continue the same episode",
            )
            self.left = 0
        elif self.left == 0 or copy[2] or copy[3]:
            self.env.close()
            self.left = 0


def _same(a: Any, b: Any) -> bool:
    if isinstance(a, Mapping) and isinstance(b, Mapping):
        return a.keys() == b.keys() and all(_same(a[k], b[k]) for k in a)
    if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        return bool(np.array_equal(a, b))
    return bool(a == b)


def _gymnasium_checker(domain: str, task: str, found: Findings) -> None:
    """Gymnasium's env checker on a fresh env of the task: its failures and warnings."""
    from gymnasium.utils.env_checker import check_env

    env = make_task(domain, task)
    try:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            try:
                check_env(env.unwrapped, skip_render_check=True)
            except Exception as e:  # its assertions, or whatever the env raised
                found.add("gymnasium's env checker", f"{type(e).__name__}: {e}")
        for w in caught:
            found.add("gymnasium's env checker", str(w.message), str(w.message))
    finally:
        env.close()


__all__ = [
    "DEFAULT_STEPS",
    "PREFLIGHT_STEPS",
    "CheckReport",
    "Disagreement",
    "EnvironmentMismatch",
    "TaskCheck",
    "check_domain",
    "observation_slots",
    "preflight",
]
