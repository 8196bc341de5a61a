"""Training throughput of every agent on taxi task 1, side by side in one sitting
(``make bench``): HDRePReL, our DQN baseline, and Stable-Baselines3's DQN and PPO.

Each agent trains ``--steps`` environment steps (past DQN's ``learning_starts`` and two PPO
rollouts) into a fresh run folder, through ``hdreprel.runs.train`` as every run does, with
evaluation only at step 0 and the end; the figure is environment steps per second of the
run's wall time less its evaluations (summary.json's ``eval`` seconds; the run's setup, its
preflight and building, stays in), so the agents compare as learners, not as evaluators.
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path

from machine import machine_line

from hdreprel.config import TrainConfig
from hdreprel.runs import train

AGENTS = ("hdreprel", "dqn", "sb3-dqn", "sb3-ppo")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--steps", type=int, default=5_000)
    args = parser.parse_args()
    print(machine_line("float32 (SB3 trains in float32; ours: --update-dtype float32)"))
    print(f"{'agent':<10} {'steps/s':>8} {'seconds':>8}  (taxi task 1, {args.steps:,} steps)")
    for agent in AGENTS:
        config = TrainConfig.for_domain(
            "taxi", task="1", agent=agent, seed=0, steps=args.steps, eval_every=args.steps,
            checkpoint_every=args.steps, update_dtype="float32",
        )  # fmt: skip
        with tempfile.TemporaryDirectory() as tmp:
            out = Path(tmp) / "run"
            t0 = time.perf_counter()
            train(config, out, progress=False)
            wall = time.perf_counter() - t0
            seconds = json.loads((out / "summary.json").read_text())["seconds"]
        training = wall - seconds["eval"]  # the run's setup (preflight, building) included
        print(f"{agent:<10} {args.steps / training:>8.0f} {wall:>8.1f}")


if __name__ == "__main__":
    main()
