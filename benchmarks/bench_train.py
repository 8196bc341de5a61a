"""Training throughput of both agents on taxi task 1 at the default cadence (``make bench``).

Trains each agent for a short run past ``learning_starts`` and prints environment steps/s,
updates/s, and where the time went: the environment, Prolog (plans, closures, option status
checks), action selection (forward passes), the grounding network (its reads while acting and
its updates), storing transitions, the double-DQN updates, and the watch on the environment's
dynamics (its Prolog calls included; target: under 5% of a training step). ``--update-dtype`` and
``--updates-per-step`` override the defaults (to compare).
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path
from typing import Any

from machine import machine_line, update_dtypes

from hdreprel.config import TrainConfig
from hdreprel.knowledge import Domain
from hdreprel.knowledge.engine import Engine
from hdreprel.learning.grounding import LatentGrounder
from hdreprel.runs import session as training  # where evaluate_and_log calls evaluate
from hdreprel.runs.folder import RunFolder
from hdreprel.runs.loop import train

STEPS = 6_000


def _timed(owner: Any, name: str, seconds: list[float]) -> None:
    """Add the time spent in ``owner.name`` to ``seconds[0]``."""
    method = getattr(owner, name)

    def timed(self: Any, *args: Any, **kwargs: Any) -> Any:
        t0 = time.perf_counter()
        try:
            return method(self, *args, **kwargs)
        finally:
            seconds[0] += time.perf_counter() - t0

    setattr(owner, name, timed)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--update-dtype", default=None)
    parser.add_argument("--updates-per-step", type=float, default=None)
    args = parser.parse_args()
    overrides = {
        k: v
        for k, v in (
            ("update_dtype", args.update_dtype),
            ("updates_per_step", args.updates_per_step),
        )
        if v is not None
    }
    prolog_seconds, read_seconds, ground_seconds = [0.0], [0.0], [0.0]
    watch_prolog = [0.0]
    _timed(Engine, "request", prolog_seconds)
    for request in ("moved", "explain_step", "effects_unmet"):  # the watch's alone
        _timed(Domain, request, watch_prolog)
    _timed(LatentGrounder, "read_one", read_seconds)
    _timed(LatentGrounder, "update", ground_seconds)
    evaluate = training.evaluate

    def untimed_evaluate(*args: Any, **kwargs: Any) -> Any:
        # evaluation's Prolog calls are not training's: keep them out of the split
        before = prolog_seconds[0], read_seconds[0]
        try:
            return evaluate(*args, **kwargs)
        finally:
            prolog_seconds[0], read_seconds[0] = before

    training.evaluate = untimed_evaluate  # type: ignore[assignment]
    base = TrainConfig.of(**overrides)
    print(machine_line(f"{base.learner.update_dtype} updates ({update_dtypes()})"))
    print(
        f"training throughput, taxi task 1, {STEPS} env steps, {base.run.updates_per_step} "
        f"updates per step, {base.learner.update_dtype} updates, {base.run.threads} torch thread(s)"
    )
    for agent in ("hdreprel", "dqn"):
        prolog_seconds[0] = read_seconds[0] = ground_seconds[0] = watch_prolog[0] = 0.0
        config = TrainConfig.of(
            agent=agent, steps=STEPS, eval_every=STEPS, eval_episodes=5, **overrides
        )
        with tempfile.TemporaryDirectory() as tmp:
            out = Path(tmp) / agent
            t0 = time.perf_counter()
            train(config, out, progress=False)
            wall = time.perf_counter() - t0
            summary = json.loads((out / "summary.json").read_text())
            updates = int(RunFolder(out).metric_rows()[-1]["updates"])
        seconds = dict(summary["seconds"])
        train_wall = wall - seconds.get("eval", 0.0)
        split = {
            "env": seconds.get("env", 0.0),
            "prolog": prolog_seconds[0] - watch_prolog[0],
            "act": seconds.get("act", 0.0) - read_seconds[0],
            "grounding": read_seconds[0] + ground_seconds[0],
            "store": seconds.get("observe", 0.0)
            - (prolog_seconds[0] if agent == "hdreprel" else 0.0),
            "updates": seconds.get("update", 0.0) - ground_seconds[0],
            "dynamics watch": seconds.get("dynamics", 0.0),
        }
        print(
            f"  {agent:<9} {STEPS / train_wall:7.0f} env steps/s  "
            f"{updates / split['updates']:6.0f} updates/s  ({updates} updates)"
        )
        print(
            "            time split: "
            + ", ".join(f"{k} {v / train_wall:.0%}" for k, v in split.items())
        )
        watch = split["dynamics watch"] / train_wall
        print(
            f"            dynamics watch {watch:.2%} of training time "
            f"({'ok' if watch < 0.05 else 'MISSED'}: target < 5%)"
        )


if __name__ == "__main__":
    main()
