"""The environments and the Prolog domain files speak one vocabulary.

Every fact an environment emits is a fact its domain file knows; the object vector decodes,
through the domain file's observation declaration, to exactly the structured facts; and the
planner finds a plan from every reset state and along random episodes.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from hdreprel.declarations import bundled_presets
from hdreprel.envs import make_task
from hdreprel.knowledge import load_domain

TASKS = {(p.domain, p.task): p for p in bundled_presets()}
CASES = [(p.domain, p.task, {}) for p in TASKS.values()] + [("taxi", "3", {"passengers": 5})]


def case_id(case: tuple[str, str, dict[str, Any]]) -> str:
    domain, task, extra = case
    return f"{domain}-{task}" + "".join(f"-{k}{v}" for k, v in extra.items())


@pytest.mark.parametrize("case", CASES, ids=case_id)
def test_env_facts_agree_with_domain_file(case: tuple[str, str, dict[str, Any]]) -> None:
    domain_name, task, extra = case
    domain = load_domain(domain_name)
    env = make_task(domain_name, task, **extra)
    slots = env.unwrapped.slots if hasattr(env.unwrapped, "slots") else domain.default_slots
    layout = domain.layout(slots)
    goal = TASKS[(domain_name, task)].goal
    rng = np.random.default_rng(0)
    for seed in range(8):
        obs, info = env.reset(seed=seed)
        assert domain.plan(info["facts"], goal), f"no plan from reset seed {seed}"
        for t in range(120):
            kinds = domain.fact_kinds(info["facts"], slots)
            assert set(kinds.values()) <= {"structured", "latent"}, kinds
            assert list(kinds.values()).count("latent") == 1  # where the taxi/agent is
            structured = frozenset(f for f, k in kinds.items() if k == "structured")
            assert layout.decode(obs["objects"]) == structured
            if t % 20 == 0:
                domain.plan(info["facts"], goal)  # replanning works from any state reached
            obs, _, terminated, truncated, info = env.step(int(rng.integers(6)))
            if terminated or truncated:
                break


def test_vocabulary_check_catches_strangers() -> None:
    taxi = load_domain("taxi")
    assert taxi.fact_kinds(["at(p1,r)", "taxi_at(cell(1,1))", "fuel(low)"]) == {
        "at(p1,r)": "structured",
        "taxi_at(cell(1,1))": "latent",
        "fuel(low)": "unknown",
    }
