"""Making a domain's task: its declared preset (domains/NAME.toml) over the gymnasium id, and
the names of its actions."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import gymnasium

from hdreprel.declarations import Declaration, DeclarationError, load_declaration
from hdreprel.envs.base import ACTION_NAMES
from hdreprel.envs.registration import check_entry_point, register_declaration
from hdreprel.text import counted


def make_task(domain: str | Path, task: str | int, **overrides: Any) -> gymnasium.Env[Any, Any]:
    """Make the env of a task of ``domain`` (a bundled name or a domain file's path);
    ``overrides`` replace constructor arguments or ``max_episode_steps`` (e.g.
    ``render_mode="rgb_array"``, ``passengers=5``). A DeclarationError names ``env.actions``
    where the declaration names another number of actions than the environment has."""
    declaration = load_declaration(domain)
    preset = declaration.task(task)
    check_entry_point(declaration)
    env_id = register_declaration(declaration)
    kwargs = {**preset.kwargs, **overrides}
    max_episode_steps = kwargs.pop("max_episode_steps", preset.max_episode_steps)
    env = gymnasium.make(env_id, max_episode_steps=max_episode_steps, **kwargs)
    try:
        action_names(declaration, env)
    except DeclarationError:
        env.close()
        raise
    return env


def action_names(declaration: Declaration, env: gymnasium.Env[Any, Any]) -> tuple[str, ...]:
    """The name of each action of ``env``, an environment of ``declaration``: its
    ``env.actions``, else the shared grid worlds' names (``ACTION_NAMES``: up, down, left,
    right, pick, drop) and, past them, the action's number. A DeclarationError names
    ``env.actions`` where it names another number of actions than ``env``'s ``Discrete``
    action space has, or the space is no ``Discrete`` one."""
    space = env.action_space
    n = int(space.n) if isinstance(space, gymnasium.spaces.Discrete) else None
    declared = declaration.actions
    if declared is None:
        count = n or 0  # hdreprel check names a space that is not Discrete(n)
        return tuple(ACTION_NAMES[a] if a < len(ACTION_NAMES) else str(a) for a in range(count))
    if n != len(declared):
        has = f"Discrete({n})" if n is not None else f"{space}, not Discrete(n)"
        raise DeclarationError(
            declaration.file,
            "env.actions",
            f"names {counted(len(declared), 'action')} ({', '.join(declared)}), but the "
            f"environment's action space is {has}",
        )
    return declared
