"""The paper's six tasks (Kokel et al. 2022, §IV) as named presets over the registered ids."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from types import MappingProxyType
from typing import Any

import gymnasium

from hdreprel.envs.registration import CRAFTWORLD_ID, TAXI_ID, register_envs


@dataclass(frozen=True)
class TaskPreset:
    """One task of the paper: which env, built with which arguments, for how long."""

    domain: str
    """Domain name: ``"taxi"`` or ``"craftworld"``."""
    task: str
    """Task name within the domain: ``"1"``, ``"2"``, ``"3"`` (passengers) or a Craftworld task."""
    env_id: str
    """The gymnasium id the task is made from."""
    kwargs: Mapping[str, Any]
    """Constructor arguments of the env (read-only)."""
    max_episode_steps: int
    """Truncation limit (paper Table I)."""
    goal: str
    """The top-level task the domain file's planner is given (its task/2)."""


def _preset(
    domain: str, task: str, env_id: str, steps: int, kwargs: Mapping[str, Any], goal: str
) -> TaskPreset:
    return TaskPreset(domain, task, env_id, MappingProxyType(dict(kwargs)), steps, goal)


TASKS: Mapping[tuple[str, str], TaskPreset] = MappingProxyType(
    {
        (p.domain, p.task): p
        for p in (
            _preset("taxi", "1", TAXI_ID, 500, {"passengers": 1}, "deliver_all"),
            _preset("taxi", "2", TAXI_ID, 1000, {"passengers": 2}, "deliver_all"),
            _preset("taxi", "3", TAXI_ID, 1000, {"passengers": 3}, "deliver_all"),
            *(
                _preset("craftworld", t, CRAFTWORLD_ID, 500, {"task": t}, t)
                for t in ("make_bread", "build_house", "break_rock")
            ),
        )
    }
)
"""The paper's tasks keyed by ``(domain, task)``, e.g. ``("taxi", "2")``."""


def task_preset(domain: str, task: str | int) -> TaskPreset:
    """The preset of ``(domain, task)``; a ValueError lists the known names otherwise.

    ``task`` may be an int for taxi (``1`` means ``"1"``).
    """
    domains = sorted({d for d, _ in TASKS})
    if domain not in domains:
        raise ValueError(f"unknown domain {domain!r}; known domains: {', '.join(domains)}")
    preset = TASKS.get((domain, str(task)))
    if preset is None:
        known = [t for d, t in TASKS if d == domain]
        raise ValueError(f"unknown {domain} task {task!r}; known tasks: {', '.join(known)}")
    return preset


def make_task(domain: str, task: str | int, **overrides: Any) -> gymnasium.Env[Any, Any]:
    """Make the env of a paper task; ``overrides`` replace constructor arguments or
    ``max_episode_steps`` (e.g. ``render_mode="rgb_array"``, ``passengers=5``)."""
    preset = task_preset(domain, task)
    register_envs()
    kwargs = {**preset.kwargs, **overrides}
    max_episode_steps = kwargs.pop("max_episode_steps", preset.max_episode_steps)
    return gymnasium.make(preset.env_id, max_episode_steps=max_episode_steps, **kwargs)


def preset_for_goal(domain: str, goal: str) -> TaskPreset:
    """The first preset of ``domain`` whose planner goal is ``goal``."""
    for preset in TASKS.values():
        if preset.domain == domain and preset.goal == goal:
            return preset
    known = sorted({(p.domain, p.goal) for p in TASKS.values()})
    raise ValueError(
        f"no environment preset for domain {domain!r} and goal {goal!r}; known: "
        + ", ".join(f"{d}/{g}" for d, g in known)
    )
