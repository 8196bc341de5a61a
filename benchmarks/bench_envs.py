"""Raw env steps per second of both domains under random actions.

Usage: ``python benchmarks/bench_envs.py [--seconds 3]``. For each task it times the unwrapped
env and the ``gymnasium.make``'d one (with its TimeLimit, OrderEnforcing and checker wrappers),
resetting whenever an episode ends. Actions are drawn up front so the timing is the env's.
"""

from __future__ import annotations

import argparse
import time
from typing import Any

import gymnasium
import numpy as np
from machine import machine_line

from hdreprel.envs import make_task

_BENCHMARKS = (("taxi", "1"), ("taxi", "3"), ("craftworld", "make_bread"))
_ACTIONS = 1 << 16
_CLOCK_EVERY = 1 << 12


def steps_per_second(env: gymnasium.Env[Any, Any], seconds: float, limit: int | None) -> float:
    """Steps per second of ``env`` under uniform random actions over about ``seconds``.

    ``limit`` resets an env that never truncates by itself (the unwrapped one) as often as its
    time limit would.
    """
    actions = np.random.default_rng(0).integers(0, 6, size=_ACTIONS).tolist()
    env.reset(seed=0)
    steps = 0
    episode_steps = 0
    start = time.perf_counter()
    deadline = start + seconds
    while time.perf_counter() < deadline:
        # Check the clock once per block of steps, not per step.
        block = actions[steps % _ACTIONS : steps % _ACTIONS + _CLOCK_EVERY]
        for action in block:
            _, _, terminated, truncated, _ = env.step(action)
            episode_steps += 1
            if terminated or truncated or episode_steps == limit:
                env.reset()
                episode_steps = 0
        steps += len(block)
    return steps / (time.perf_counter() - start)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=3.0, help="time per measurement")
    args = parser.parse_args()
    print(machine_line("none (no torch)"))
    print(f"{'task':<24} {'unwrapped':>12} {'make()':>12}   steps/s")
    for domain, task in _BENCHMARKS:
        made = make_task(domain, task)
        limit = made.spec.max_episode_steps if made.spec is not None else None
        raw = steps_per_second(made.unwrapped, args.seconds, limit)
        wrapped = steps_per_second(made, args.seconds, None)
        print(f"{domain + ' ' + task:<24} {raw:>12,.0f} {wrapped:>12,.0f}")
        made.close()


if __name__ == "__main__":
    main()
