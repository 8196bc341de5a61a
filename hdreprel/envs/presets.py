"""Making a domain's task: its declared preset (domains/NAME.toml) over the gymnasium id."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import gymnasium

from hdreprel.declarations import load_declaration
from hdreprel.envs.registration import check_entry_point, register_declaration


def make_task(domain: str | Path, task: str | int, **overrides: Any) -> gymnasium.Env[Any, Any]:
    """Make the env of a task of ``domain`` (a bundled name or a domain file's path);
    ``overrides`` replace constructor arguments or ``max_episode_steps`` (e.g.
    ``render_mode="rgb_array"``, ``passengers=5``)."""
    declaration = load_declaration(domain)
    preset = declaration.task(task)
    check_entry_point(declaration)
    env_id = register_declaration(declaration)
    kwargs = {**preset.kwargs, **overrides}
    max_episode_steps = kwargs.pop("max_episode_steps", preset.max_episode_steps)
    return gymnasium.make(env_id, max_episode_steps=max_episode_steps, **kwargs)
