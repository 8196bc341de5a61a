"""Registering the environments that domain declarations name with gymnasium, idempotently."""

from __future__ import annotations

import importlib

import gymnasium

from hdreprel.domains import Declaration, DeclarationError, bundled_domains, load_declaration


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


def check_entry_point(declaration: Declaration) -> None:
    """Import the environment ``declaration`` names; a DeclarationError says why it cannot."""
    module_name, attribute = declaration.entry_point.split(":")
    try:
        target: object = importlib.import_module(module_name)
    except ImportError as e:
        raise DeclarationError(
            declaration.file, "env.entry_point", f"cannot import {module_name}: {e}"
        ) from e
    for part in attribute.split("."):
        if not hasattr(target, part):
            raise DeclarationError(
                declaration.file, "env.entry_point", f"{module_name} has no {attribute}"
            )
        target = getattr(target, part)
    if not callable(target):
        raise DeclarationError(
            declaration.file, "env.entry_point", f"{declaration.entry_point} is not callable"
        )


def register_envs() -> None:
    """Register every bundled domain's environment; calling it again changes nothing."""
    for name in bundled_domains():
        register_declaration(load_declaration(name))
