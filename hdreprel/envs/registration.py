"""Registering the environments that domain declarations name with gymnasium, idempotently."""

from __future__ import annotations

import importlib
import inspect
import sys
import traceback
from typing import Any

import gymnasium

from hdreprel.declarations import Declaration, DeclarationError, bundled_domains, load_declaration


def register_declaration(declaration: Declaration) -> str:
    """Register the environment of ``declaration`` under its id (once) and return the id.

    An id registered before for another entry point is a DeclarationError (the declaration
    must name another id), not a silent replacement.
    """
    env_id = declaration.env_id
    if env_id in gymnasium.registry:
        registered = gymnasium.registry[env_id].entry_point
        if registered != declaration.entry_point:
            raise DeclarationError(
                declaration.file,
                "env.id",
                f"{env_id} is registered already, for {registered!r}; declare another id",
            )
        return env_id
    gymnasium.register(
        id=env_id,
        entry_point=declaration.entry_point,
        max_episode_steps=declaration.max_episode_steps,
    )
    return env_id


def check_entry_point(declaration: Declaration) -> type[gymnasium.Env[Any, Any]]:
    """Import the environment class ``declaration`` names (after putting its ``python_path``
    folders on ``sys.path``) and check its constructor takes every argument the declaration
    gives it, calling nothing of it; a DeclarationError says what is wrong."""
    for folder in reversed(declaration.python_path):
        if str(folder) not in sys.path:
            sys.path.insert(0, str(folder))
    module_name, attribute = declaration.entry_point.split(":")
    try:
        target: object = importlib.import_module(module_name)
    except Exception as e:  # a user's module may raise anything while it is imported
        why = _why(e)
        if isinstance(e, ModuleNotFoundError) and e.name == module_name.split(".")[0]:
            where = ", ".join(map(str, declaration.python_path)) or "none"
            why += f" (env.python_path names the folders that hold it; now: {where})"
        raise DeclarationError(
            declaration.file, "env.entry_point", f"cannot import {module_name}: {why}"
        ) from e
    for part in attribute.split("."):
        if not hasattr(target, part):
            raise DeclarationError(
                declaration.file, "env.entry_point", f"{module_name} has no {attribute}"
            )
        target = getattr(target, part)
    if not (isinstance(target, type) and issubclass(target, gymnasium.Env)):
        raise DeclarationError(
            declaration.file,
            "env.entry_point",
            f"{declaration.entry_point} is not a gymnasium.Env class (hdreprel.envs.GridEnv "
            "is the base to start from)",
        )
    _check_arguments(declaration, target)
    return target


def _check_arguments(declaration: Declaration, cls: type[gymnasium.Env[Any, Any]]) -> None:
    """Every task's ``kwargs`` and the ``size`` parameter name an argument of ``cls``."""
    parameters = inspect.signature(cls.__init__).parameters
    if any(p.kind is inspect.Parameter.VAR_KEYWORD for p in parameters.values()):
        return
    known = [n for n, p in parameters.items() if n != "self" and p.kind is not p.VAR_POSITIONAL]
    takes = f"{cls.__name__} takes {', '.join(known) or 'no arguments'}"
    if declaration.size is not None and declaration.size not in known:
        raise DeclarationError(
            declaration.file, "env.size", f"{declaration.size!r} is no argument: {takes}"
        )
    for preset in declaration.tasks.values():
        for name in preset.kwargs:
            if name not in known:
                raise DeclarationError(
                    declaration.file,
                    f"tasks.{preset.task}.kwargs.{name}",
                    f"{cls.__name__} has no argument {name!r}: {takes}",
                )


def _why(error: BaseException) -> str:
    """An import failure in one line, with the file and line of the user's code at fault."""
    if isinstance(error, SyntaxError) and error.filename:
        return f"{error.filename}:{error.lineno}: {error.msg}"
    frames = traceback.extract_tb(error.__traceback__)
    ours = [f for f in frames if "importlib" not in f.filename]
    where = f"{ours[-1].filename}:{ours[-1].lineno}: " if ours else ""
    return f"{where}{type(error).__name__}: {error}"


def register_envs() -> None:
    """Register every bundled domain's environment; calling it again changes nothing."""
    for name in bundled_domains():
        register_declaration(load_declaration(name))
