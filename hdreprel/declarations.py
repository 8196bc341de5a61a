"""What tells one domain from another: its knowledge file and, beside it, its environment's
declaration.

A domain is two files side by side: ``NAME.pl``, the knowledge that hdreprel.knowledge loads
(tasks, methods, options, D-FOCI statements, the observation's encoding), and ``NAME.toml``,
which says what environment supplies the facts and how each task is built from it:

    [env]
    entry_point = "hdreprel.envs.taxi:HybridTaxiEnv"  # module:callable, imported to make one
    id = "hdreprel/HybridTaxi-v0"        # optional; default <top package>/<class less Env>-v0
    max_episode_steps = 1000             # optional: the registered id's time limit
    size = "passengers"                  # optional: the argument that scales the object vector
    python_path = "."                    # optional: folders (relative to this file) that hold
                                         # the environment's code, for a domain of your own
    actions = ["up", "down", "left", "right", "pick", "drop"]
                                         # optional: the name of each action (explain's trace)

    [tasks.1]                            # task names as `hdreprel train --task` takes them
    goal = "deliver_all"                 # the domain file's task/2 the planner is given
    max_episode_steps = 500              # optional where env.max_episode_steps gives one
    kwargs = { passengers = 1 }          # the environment's constructor arguments

    [train]                              # optional: the domain's departures from the training
    gamma = 0.95                         # defaults, for new runs (flags override them)

A domain is named by a bundled name (a pair of files in domains/) or by the path of its ``.pl``
file; a run records the name as given, or the path made absolute (:func:`domain_key`).
Reading a declaration imports nothing it names (hdreprel.envs imports the environment when it
makes one), no torch, and starts no Prolog; every mistake in it is a DeclarationError naming
the file and the key.
"""

from __future__ import annotations

import re
import sys
from collections.abc import Mapping
from dataclasses import dataclass
from functools import cache
from pathlib import Path
from types import MappingProxyType
from typing import Any

from hdreprel.errors import FileKeyError
from hdreprel.paths import domains_dir
from hdreprel.tomlcheck import TomlFile, is_int

DECLARATION_KEYS = ("env", "tasks", "train")
ENV_KEYS = ("entry_point", "id", "max_episode_steps", "size", "python_path", "actions")
TASK_KEYS = ("goal", "max_episode_steps", "kwargs")
_ENTRY_POINT = re.compile(r"[A-Za-z_]\w*(\.[A-Za-z_]\w*)*:[A-Za-z_]\w*(\.[A-Za-z_]\w*)*")
_ENV_ID = re.compile(r"([\w:.-]+/)?[\w:.-]+-v\d+")
_IDENTIFIER = re.compile(r"[A-Za-z_]\w*")
MAX_OBJECTS = 10_000
"""The most objects a domain's size parameter may give an environment (a task's kwargs,
``--size``, ``--passengers``): a million taxi passengers made a 35 MB planner request."""


class DeclarationError(FileKeyError):
    """A domain's environment declaration that cannot be used: names the file and the key."""


@dataclass(frozen=True)
class TaskPreset:
    """One task of a domain: which env, built with which arguments, for how long."""

    domain: str
    """The domain as a run records it: a bundled name, or the absolute path of its file."""
    task: str
    """Task name within the domain, e.g. ``"1"`` (taxi) or ``"make_bread"``."""
    env_id: str
    """The gymnasium id the task is made from."""
    kwargs: Mapping[str, Any]
    """Constructor arguments of the env (read-only)."""
    max_episode_steps: int
    """Truncation limit (the paper's Table I for its tasks)."""
    goal: str
    """The top-level task the domain file's planner is given (its task/2)."""


@dataclass(frozen=True)
class Resize:
    """A request to run a domain's environment with another number of objects: what
    ``--size N`` asks (``parameter`` None: the declared size parameter, whatever its name), or
    ``--passengers N`` (``parameter`` ``"passengers"``: only a domain that declares that one)."""

    count: int
    parameter: str | None = None

    @property
    def flag(self) -> str:
        """The command-line flag that asked for it."""
        return "--size" if self.parameter is None else "--" + self.parameter.replace("_", "-")


@dataclass(frozen=True)
class Declaration:
    """A domain's environment declaration, read and checked."""

    file: Path
    """The ``.toml`` file."""
    domain: str
    """The domain as a run records it (:func:`domain_key`)."""
    domain_file: Path
    """The ``.pl`` file beside it."""
    entry_point: str
    """``module:callable`` of the environment, the form gymnasium registers."""
    env_id: str
    """The gymnasium id the environment is registered under."""
    max_episode_steps: int | None
    """The registered id's time limit (None: none)."""
    size: str | None
    """The constructor argument that scales the object vector (None: the domain has none)."""
    python_path: tuple[Path, ...]
    """Folders that hold the environment's code (``env.python_path``, absolute): put first on
    ``sys.path`` before the entry point is imported, and shipped to a grid's Ray workers."""
    tasks: Mapping[str, TaskPreset]
    """The task presets in file order (read-only)."""
    train: Mapping[str, Any]
    """Training flags of new runs on this domain, as written (checked by hdreprel.config)."""
    actions: tuple[str, ...] | None = None
    """The name of each action, in action order (``env.actions``); None where the
    declaration names none (hdreprel.envs.action_names gives the default names then). That
    there are as many as the environment's actions is checked where it is made."""

    @property
    def name(self) -> str:
        """The domain's name in messages: the file's stem (``taxi``)."""
        return self.domain_file.stem

    @property
    def imports_own_python(self) -> bool:
        """Whether making the environment imports Python of the domain's own, not hdreprel's:
        an entry point outside the hdreprel package, or any ``python_path`` (folders put
        first on ``sys.path``). Such code runs unsandboxed, as the user running it."""
        package = self.entry_point.split(":")[0].split(".")[0]
        return package != "hdreprel" or bool(self.python_path)

    @property
    def default_task(self) -> str:
        """The task a new run trains without ``--task``: the first one the file declares."""
        return next(iter(self.tasks))

    def task(self, name: str | int) -> TaskPreset:
        """The preset of task ``name`` (an int for a numbered task: ``1`` means ``"1"``); a
        ValueError lists the known names otherwise."""
        preset = self.tasks.get(str(name))
        if preset is None:
            raise ValueError(
                f"unknown {self.name} task {str(name)!r}; known tasks: {', '.join(self.tasks)}"
            )
        return preset

    def task_for_goal(self, goal: str) -> TaskPreset:
        """The first preset whose planner goal is ``goal``."""
        for preset in self.tasks.values():
            if preset.goal == goal:
                return preset
        goals = ", ".join(dict.fromkeys(p.goal for p in self.tasks.values()))
        raise ValueError(
            f"{self.file} declares no task with the goal {goal!r} (its goals: {goals}), so "
            "there is no environment to reset for it; plan from --facts instead"
        )

    def resized(self, resize: Resize) -> dict[str, Any]:
        """The constructor arguments that run the environment with ``resize.count`` objects,
        and the time limit of the preset with as many (else of the largest one); a
        ValueError, naming the flag, where the domain has no such parameter or the count is
        not 1 to MAX_OBJECTS."""
        if resize.count < 1:
            raise ValueError(f"{resize.flag} must be at least 1, not {resize.count}")
        if resize.count > MAX_OBJECTS:
            raise ValueError(
                f"{resize.flag} must be at most {MAX_OBJECTS:,} objects, not {resize.count}"
            )
        asked = resize.parameter
        if self.size is None or (asked is not None and asked != self.size):
            has = (
                f"its size parameter is {self.size!r} (--size)"
                if self.size is not None
                else "it declares no size parameter ([env] size)"
            )
            what = "objects" if asked is None else asked
            raise ValueError(
                f"{resize.flag}: the {self.name} environment has no {what} to change: "
                f"{has} in {self.file}"
            )
        limits = {
            int(p.kwargs[self.size]): p.max_episode_steps
            for p in self.tasks.values()
            if isinstance(p.kwargs.get(self.size), int)
        }
        arguments: dict[str, Any] = {self.size: resize.count}
        if limits:
            arguments["max_episode_steps"] = limits.get(resize.count, limits[max(limits)])
        return arguments


# --- naming domains ---------------------------------------------------------------------------


def is_domain_path(domain: str | Path) -> bool:
    """Whether ``domain`` names a file (a path) rather than a bundled domain."""
    text = str(domain)
    return "/" in text or text.endswith(".pl")


def bundled_domains() -> tuple[str, ...]:
    """The names of the domains that ship with hdreprel: the ``.pl`` files in domains/ with
    their ``.toml`` beside them. A ``.pl`` there without one (a copy of taxi.pl being edited
    in place) is no bundled domain: it is skipped with a warning, so that no other domain's
    command depends on it, and refused only where it is asked for by name."""
    names = []
    for path in sorted(domains_dir().glob("*.pl")):
        if path.with_suffix(".toml").is_file():
            names.append(path.stem)
        else:
            _warn_skipped(path)
    return tuple(names)


@cache
def _warn_skipped(path: Path) -> None:
    """Say once a process, on stderr as every command's warnings are, that the domain file
    ``path`` of domains/ has no declaration beside it and is skipped."""
    print(
        f"hdreprel: {path}: warning: no {path.stem}.toml beside it, so it is no bundled domain "
        "and is skipped (add its declaration, or move it out of the folder and name it by its "
        "path)",
        file=sys.stderr,
    )


def domain_key(domain: str | Path) -> str:
    """How a run records ``domain``: a bundled name as given, a path made absolute (so that
    ``--resume``, ``eval`` and the grid find the file from any folder)."""
    if is_domain_path(domain):
        return str(Path(domain).expanduser().resolve())
    return str(domain)


def domain_file(domain: str | Path) -> Path:
    """The knowledge file of a bundled domain's name or a path to a domain file."""
    text = str(domain)
    if is_domain_path(text):
        path = Path(text).expanduser()
        if not path.is_file():
            raise FileNotFoundError(f"domain file {text} does not exist")
        return path.resolve()
    path = domains_dir() / f"{text}.pl"
    known = ", ".join(bundled_domains())
    if not path.is_file():
        raise ValueError(f"unknown domain {text!r}; known domains: {known} (or give a path)")
    if not path.with_suffix(".toml").is_file():
        raise ValueError(
            f"unknown domain {text!r}: {path} has no {text}.toml beside it, so it is no "
            f"bundled domain (known domains: {known}); add its declaration, or move it out of "
            "the folder and name it by its path"
        )
    return path


# --- reading a declaration ------------------------------------------------------------------


def load_declaration(domain: str | Path) -> Declaration:
    """The declaration beside the file of ``domain`` (``NAME.pl`` -> ``NAME.toml``), checked.

    Raises ValueError or FileNotFoundError for an unknown domain, DeclarationError (naming the
    file and the key) for a missing or broken declaration.
    """
    knowledge = domain_file(domain)
    toml = TomlFile(knowledge.with_suffix(".toml"), DeclarationError)
    if not toml.path.exists():
        toml.fail(
            "",
            f"no environment declaration beside the domain file {knowledge} (copy one from "
            f"{domains_dir()}, e.g. taxi.toml, and edit it)",
        )
    return _declaration(toml, domain_key(domain), knowledge, toml.read("it"))


def bundled_presets() -> tuple[TaskPreset, ...]:
    """Every task preset of every bundled domain, domains in name order."""
    return tuple(
        preset for name in bundled_domains() for preset in load_declaration(name).tasks.values()
    )


def _declaration(toml: TomlFile, domain: str, knowledge: Path, data: dict[str, Any]) -> Declaration:
    toml.keys("", data, DECLARATION_KEYS)
    env = toml.table("env", data.get("env"))
    toml.keys("env", env, ENV_KEYS, {"entry_point": "the environment as module:callable"})
    entry_point = env["entry_point"]
    toml.expect(
        "env.entry_point",
        entry_point,
        isinstance(entry_point, str) and _ENTRY_POINT.fullmatch(entry_point) is not None,
        "module:callable (hdreprel.envs.taxi:HybridTaxiEnv)",
    )
    env_id = env.get("id", _derived_id(entry_point))
    toml.expect(
        "env.id",
        env_id,
        isinstance(env_id, str) and _ENV_ID.fullmatch(env_id) is not None,
        "a gymnasium id (namespace/Name-v0)",
    )
    env_limit = env.get("max_episode_steps")
    if env_limit is not None:
        toml.count("env.max_episode_steps", env_limit)
    size = env.get("size")
    toml.expect(
        "env.size",
        size,
        size is None or (isinstance(size, str) and _IDENTIFIER.fullmatch(size) is not None),
        "a constructor argument's name",
    )
    python_path = _python_path(toml, env.get("python_path", []))
    actions = _actions(toml, env.get("actions"))
    tasks_table = toml.table("tasks", data.get("tasks"))
    if not tasks_table:
        toml.fail("tasks", "the domain declares no task")
    tasks = {
        name: _task(toml, domain, name, spec, env_id, env_limit)
        for name, spec in tasks_table.items()
    }
    if size is not None:
        for name, preset in tasks.items():
            _check_size(toml, f"tasks.{name}.kwargs.{size}", preset.kwargs.get(size))
    train = toml.table("train", data.get("train", {}))
    return Declaration(
        toml.path, domain, knowledge, entry_point, env_id, env_limit, size, python_path,
        MappingProxyType(tasks), MappingProxyType(dict(train)), actions,
    )  # fmt: skip


def _task(
    toml: TomlFile, domain: str, name: str, spec: Any, env_id: str, env_limit: int | None
) -> TaskPreset:
    where = f"tasks.{name}"
    spec = toml.table(where, spec)
    toml.keys(where, spec, TASK_KEYS, {"goal": "the domain file's task/2 to plan"})
    goal = spec["goal"]
    toml.expect(
        f"{where}.goal",
        goal,
        isinstance(goal, str) and _IDENTIFIER.fullmatch(goal) is not None,
        "a task's name",
    )
    limit = spec.get("max_episode_steps", env_limit)
    if limit is None:
        toml.fail(f"{where}.max_episode_steps", "missing, and env.max_episode_steps gives none")
    toml.count(f"{where}.max_episode_steps", limit)
    kwargs = toml.table(f"{where}.kwargs", spec.get("kwargs", {}))
    for key in kwargs:
        if not _IDENTIFIER.fullmatch(key):
            toml.fail(f"{where}.kwargs.{key}", "not a constructor argument's name")
    return TaskPreset(domain, name, env_id, MappingProxyType(dict(kwargs)), int(limit), goal)


def _python_path(toml: TomlFile, value: Any) -> tuple[Path, ...]:
    """``env.python_path``: a folder or a list of folders, relative to the declaration."""
    key = "env.python_path"
    folders = [value] if isinstance(value, str) else value
    toml.expect(
        key,
        value,
        isinstance(folders, list) and all(isinstance(f, str) for f in folders),
        "a folder or a list of folders",
    )
    paths = []
    for folder in folders:
        path = (toml.path.parent / folder).resolve()
        if not path.is_dir():
            toml.fail(key, f"{folder!r} is no folder (looked for {path})")
        paths.append(path)
    return tuple(paths)


def _actions(toml: TomlFile, value: Any) -> tuple[str, ...] | None:
    """``env.actions``: a list of distinct names, each with something besides spaces (None:
    none declared)."""
    if value is None:
        return None
    key = "env.actions"
    toml.expect(
        key,
        value,
        isinstance(value, list) and bool(value) and all(isinstance(a, str) for a in value),
        "a list of action names, one per action",
    )
    for i, name in enumerate(value):
        if not name.strip():
            toml.fail(key, f"action {i} has an empty name ({name!r})")
    repeated = sorted({a for a in value if value.count(a) > 1})
    if repeated:
        twice = ", ".join(map(repr, repeated))
        toml.fail(key, f"names {twice} more than once: each action needs a name of its own")
    return tuple(value)


def _derived_id(entry_point: str) -> str:
    """``hdreprel.envs.taxi:HybridTaxiEnv`` -> ``hdreprel/HybridTaxi-v0``."""
    module, attribute = entry_point.split(":")
    name = attribute.rsplit(".", 1)[-1]
    return f"{module.split('.')[0]}/{name.removesuffix('Env') or name}-v0"


def _check_size(toml: TomlFile, key: str, value: Any) -> None:
    """A task's number of objects of the size parameter (None: the constructor's default)."""
    if is_int(value) and not 1 <= value <= MAX_OBJECTS:
        toml.fail(key, f"expected 1 to {MAX_OBJECTS:,} objects, not {value}")
