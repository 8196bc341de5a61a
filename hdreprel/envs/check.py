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
Gymnasium's own checker (after the walk, its findings said first); the per-observation checks
are :mod:`hdreprel.envs.contract`'s.
Every disagreement is one :class:`Disagreement` naming the field or key, the fact, the seed
and the step. Every call of the environment's code goes through :class:`UserCode`
(:mod:`hdreprel.envs.calls`), with a time limit: one that raises, hangs or exits is one
disagreement naming the call and the file and line of the user's code, and ends that task's
check. ``hdreprel train`` and ``hdreprel experiment --check`` run a short check
(:data:`PREFLIGHT_STEPS`) before anything is made, so a mismatch never trains. No torch here.
"""

from __future__ import annotations

import contextlib
import functools
import pickle
import sys
import time
import warnings
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import gymnasium
import numpy as np

from hdreprel.config_checks import SEED_LIMIT
from hdreprel.declarations import Declaration, DeclarationError, load_declaration
from hdreprel.envs.calls import DEFAULT_CALL_LIMIT, UserCode, UserCodeError, check_call_limit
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
MAX_STEPS = 1_000_000
"""The most ``--steps`` a check takes: a thousand random steps take about a second on the
shipped worlds, so this is a quarter of an hour per task at most."""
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
        return [disagreement_line(self.declaration, d) for d in self.disagreements]


def disagreement_line(declaration: Declaration, d: Disagreement) -> str:
    """A disagreement as one line that starts with the file to look at first: the user's
    code at fault (its file and line) where a call of it raised, hung or exited, the domain
    file for what it declares (a field, a latent field, a task), else the declaration, which
    names the environment."""
    if d.file is not None:
        return f"{d.file}: {d}"
    domain = declaration.domain_file
    return f"{domain if d.what.startswith(DOMAIN_FILE_WHATS) else declaration.file}: {d}"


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
    call_limit: float = DEFAULT_CALL_LIMIT,
) -> CheckReport:
    """Check the environment of ``domain`` against its domain file: each task of ``tasks``
    (default: every declared task) for ``steps`` environment steps, episodes seeded
    ``first_seed``, ``first_seed + 1``, ..., each call of the environment's code within
    ``call_limit`` seconds. Raises DomainLoadError or DeclarationError for a domain that
    does not load, ValueError for an unknown task or a number out of range
    (:func:`check_arguments`)."""
    check_arguments(steps, first_seed, call_limit)
    knowledge = load_domain(domain, trusted=trusted)
    declaration = load_declaration(domain)
    domain_presets(declaration.domain)  # its [train] table, as train reads it
    entry = _import_entry_point(declaration, call_limit)
    names = list(declaration.tasks) if tasks is None else list(tasks)
    presets = [declaration.task(name) for name in names]  # unknown names fail before any step
    roots = _code_folders(declaration, entry)
    return CheckReport(
        declaration,
        tuple(
            _check_task(knowledge, declaration, p.task, steps, first_seed, call_limit, roots)
            for p in presets
        ),
    )


def check_arguments(steps: int, first_seed: int, call_limit: float) -> None:
    """``--steps`` in [1, MAX_STEPS]; ``--seed`` such that every episode's seed, ``--seed +
    i`` for up to one episode a step, stays in [0, SEED_LIMIT) (as ``eval``'s seeds must);
    ``--call-limit`` a finite number of seconds above 0. ValueError names the flag."""
    if not 1 <= steps <= MAX_STEPS:
        raise ValueError(f"--steps must be in [1, {MAX_STEPS:,}], not {steps:,}")
    largest = SEED_LIMIT - steps
    if not 0 <= first_seed <= largest:
        raise ValueError(
            f"--seed {first_seed} is out of range: a check of {steps:,} steps resets up to "
            f"{steps:,} episodes, seeded --seed + i, and seeds are integers in "
            f"[0, {SEED_LIMIT - 1:,}]; the largest --seed for --steps {steps:,} is {largest:,}"
        )
    check_call_limit(call_limit)


def preflight(domain: str | Path, task: str, call_limit: float = DEFAULT_CALL_LIMIT) -> None:
    """The short check ``train`` runs before it builds anything: raises EnvironmentMismatch
    when the environment of ``task`` disagrees with the domain file (a call of its code
    that raises, hangs or exits is one such disagreement)."""
    report = check_domain(domain, [task], PREFLIGHT_STEPS, call_limit=call_limit)
    if report.disagreements:
        raise EnvironmentMismatch(report)


def _import_entry_point(declaration: Declaration, call_limit: float) -> type[Any]:
    """The environment class, imported (its module's code run) within ``call_limit``: a
    module that hangs or exits while it is imported is a DeclarationError of ``env.entry_point``,
    as one that raises is (``check_entry_point``)."""
    module = declaration.entry_point.split(":")[0]
    with UserCode(call_limit, declaration.python_path, passing=(DeclarationError,)) as code:
        try:
            return code.run(f"import {module}", check_entry_point, declaration)
        except UserCodeError as e:
            where = f"{e.where}: " if e.where else ""
            raise DeclarationError(
                declaration.file, "env.entry_point", f"{where}{e.what}: {e.why}"
            ) from None


def _code_folders(declaration: Declaration, entry: type[Any]) -> tuple[Path, ...]:
    """Where the environment's code lies: the ``python_path`` folders and the entry point
    module's folder (a traceback's line is taken from the innermost frame in them)."""
    module = sys.modules.get(entry.__module__)
    file = getattr(module, "__file__", None)
    return (*declaration.python_path, *([Path(file).parent] if file else []))


# --- one task ------------------------------------------------------------------------------


def _check_task(
    domain: Domain,
    declaration: Declaration,
    task: str,
    steps: int,
    first_seed: int,
    call_limit: float,
    roots: Sequence[Path],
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
    monitor = DynamicsMonitor(domain)
    progress = _Progress()
    checker = Findings(task)  # gymnasium's, said first

    def described(e: UserCodeError) -> str:  # the watchdog's line, as the report's would be
        line = Disagreement(task, found.seed, found.step, e.what, e.why, file=e.where)
        return disagreement_line(declaration, line)

    with UserCode(call_limit, roots, described, (DeclarationError,)) as code:
        try:
            broken = _walk(
                domain, declaration, task, steps, first_seed, code, found, monitor, progress
            )
        except UserCodeError as e:  # the task's check ends: the environment's state is unknown
            found.add(e.what, e.why, file=e.where)
            broken = True
        if not broken:  # else its findings would repeat what broke the contract
            try:
                _gymnasium_checker(declaration.domain, task, checker, code)
            except UserCodeError as e:
                checker.add(f"{e.what}, called by gymnasium's env checker", e.why, file=e.where)
    return TaskCheck(
        task,
        progress.steps,
        len(progress.seeds),
        tuple(progress.seeds),
        time.perf_counter() - started,
        checker.result() + found.result(),
        () if broken else monitor.unchecked(),
    )


@dataclass
class _Progress:
    """How far a task's walk came: its steps and its episodes' seeds (kept where a call of
    the environment's code ends it)."""

    steps: int = 0
    seeds: list[int] = field(default_factory=list)


def _walk(
    domain: Domain,
    declaration: Declaration,
    task: str,
    steps: int,
    first_seed: int,
    code: UserCode,
    found: Findings,
    monitor: DynamicsMonitor,
    progress: _Progress,
) -> bool:
    """Step the environment of ``task`` for ``steps`` steps, episode after episode, checking
    each observation; each call of its code through ``code``. Whether the contract broke
    (an observation that makes every later check meaningless)."""
    preset = declaration.task(task)
    env = code.run("the constructor", make_task, declaration.domain, task, disable_env_checker=True)
    try:
        names = action_names(declaration, env)
        contract = Contract(domain, env, preset.goal, found)
        done, seed = 0, first_seed
        rng = np.random.default_rng(first_seed)
        twin: _Twin | None = None
        planned, random_walk = PlanWalk(domain, preset.goal, rng, code=code), RandomWalk(rng)
        while done < steps and not contract.broken:
            # the first half of the steps (at most PLANNED_STEPS) along the planner's plans,
            # the rest at random
            walk: Walk = planned if done < min(steps // 2, PLANNED_STEPS) else random_walk
            found.seed, found.step = seed, 0
            progress.seeds.append(seed)
            obs, info = code.run(f"env.reset(seed={seed})", env.reset, seed=seed)
            facts = contract.reset(obs, info)
            walk.reset(env, facts)
            for step in range(1, steps - done + 1):
                if contract.broken:
                    break
                found.step = step  # a search for its action, or its call, that fails says so
                if step == TWIN_AT and twin is None:
                    twin = _Twin.of(env, found, code)
                running = walk.option
                action = walk.act(env, contract.legal)
                obs, reward, terminated, truncated, info = code.run(
                    f"env.step({action})", env.step, action
                )
                done += 1
                progress.steps = done
                before, facts = facts, contract.step(obs, reward, terminated, truncated, info)
                if before is not None and facts is not None:
                    _note(found, monitor.observe(before, facts, action, seed, step, running), names)
                ended = walk.stepped(facts, _true(terminated))
                if ended is not None and facts is not None:
                    _note(
                        found,
                        monitor.option_ended(ended.option, ended.start, facts, action, seed, step),
                        names,
                    )
                if twin is not None:
                    twin.step(action, (obs, reward, terminated, truncated, info))
                if _true(terminated) or _true(truncated) or contract.broken:
                    break
            seed += 1
    except BaseException:
        _close_quietly(code, env)
        raise
    code.run("env.close()", env.close)
    return contract.broken


def _true(flag: Any) -> bool:
    """Whether ``terminated`` or ``truncated`` is True (a value of another type, which the
    contract reports, ends no episode: ``bool()`` of an array would raise)."""
    return isinstance(flag, (bool, np.bool_)) and bool(flag)


def _close_quietly(code: UserCode, env: gymnasium.Env[Any, Any]) -> None:
    """Close an environment whose check ends with an error: an error of ``close`` would
    hide the one that ended it."""
    with contextlib.suppress(UserCodeError):
        code.run("env.close()", env.close)


def _note(found: Findings, surprise: Surprise | None, names: Sequence[str]) -> None:
    """A surprise of the dynamics monitor as a disagreement, its action named by ``names``;
    repeats are counted by what changed and what was predicted, whichever option ran (a
    walk's option is no agent's)."""
    if surprise is not None:
        found.add(surprise.what, surprise.message(names), repr(surprise.key[1:]))


class _Twin:
    """A pickled and unpickled copy of the environment, stepped with the same actions: a
    resumed run continues from such a copy, so it must go on exactly as the original."""

    def __init__(self, env: gymnasium.Env[Any, Any], found: Findings, code: UserCode) -> None:
        self.env, self.found, self.code, self.left = env, found, code, TWIN_STEPS

    @classmethod
    def of(cls, env: gymnasium.Env[Any, Any], found: Findings, code: UserCode) -> _Twin | None:
        try:
            blob = code.run("pickle.dumps(env)", pickle.dumps, env)
            return cls(code.run("pickle.loads(pickle.dumps(env))", pickle.loads, blob), found, code)
        except UserCodeError as e:
            if not e.raised:  # it hung or exited: the task's check ends
                raise
            why = e.why.removeprefix("raised ")
            found.add(
                "pickle",
                f"the environment cannot be pickled ({why}); a checkpoint keeps it to resume "
                "a run exactly",
                file=e.where,
            )
            return None

    def step(self, action: int, original: tuple[Any, ...]) -> None:
        if self.left <= 0:
            return
        self.left -= 1
        copy = self.code.run(f"env.step({action}) of its pickled copy", self.env.step, action)
        same = all(_same(a, b) for a, b in zip(copy, original, strict=True))
        if not same:
            self.found.add(
                "pickle",
                "a pickled and restored copy of the environment, given the same actions, "
                "returns something else: a resumed run would not continue the same episode",
            )
            self.left = 0
        elif self.left == 0 or copy[2] or copy[3]:
            self.code.run("env.close() of its pickled copy", self.env.close)
            self.left = 0


def _same(a: Any, b: Any) -> bool:
    if isinstance(a, Mapping) and isinstance(b, Mapping):
        return a.keys() == b.keys() and all(_same(a[k], b[k]) for k in a)
    if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        return bool(np.array_equal(a, b))
    return bool(a == b)


def _gymnasium_checker(domain: str, task: str, found: Findings, code: UserCode) -> None:
    """Gymnasium's env checker on a fresh env of the task: its failures and warnings. Its
    calls of ``reset`` and ``step`` go through ``code`` (a UserCodeError for one that raises,
    hangs or exits)."""
    from gymnasium.utils.env_checker import check_env

    env = code.run("the constructor", make_task, domain, task, disable_env_checker=True)
    raw = env.unwrapped
    for name in ("reset", "step"):  # on this instance only, which is never pickled
        setattr(raw, name, _guarded(code, name, getattr(raw, name)))
    try:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            try:
                check_env(raw, skip_render_check=True)
            except UserCodeError:
                raise
            except Exception as e:  # its assertions
                found.add("gymnasium's env checker", f"{type(e).__name__}: {e}")
        for w in caught:
            found.add("gymnasium's env checker", str(w.message), str(w.message))
    except BaseException:
        _close_quietly(code, env)
        raise
    code.run("env.close()", env.close)


def _guarded(code: UserCode, name: str, method: Callable[..., Any]) -> Callable[..., Any]:
    """``method`` (the env's ``reset`` or ``step``) called through ``code``; its signature
    kept, which the checker reads."""

    @functools.wraps(method)
    def guarded(*args: Any, **kwargs: Any) -> Any:
        shown = ", ".join([*map(_text, args), *(f"{k}={_text(v)}" for k, v in kwargs.items())])
        return code.run(f"env.{name}({shown})", method, *args, **kwargs)

    return guarded


def _text(value: Any) -> str:
    """An argument as a call's text shows it (``3`` for numpy's ``np.int64(3)``)."""
    return repr(value.item() if isinstance(value, np.generic) else value)


__all__ = [
    "DEFAULT_CALL_LIMIT",
    "DEFAULT_STEPS",
    "MAX_STEPS",
    "PREFLIGHT_STEPS",
    "CheckReport",
    "Disagreement",
    "EnvironmentMismatch",
    "TaskCheck",
    "check_arguments",
    "check_domain",
    "observation_slots",
    "preflight",
]
