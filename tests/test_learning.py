"""HDRePReL learns: a small, real training run on taxi task 1 with a fixed seed.

Full task success (≥ 95% of the greedy evaluation episodes) takes 25K-40K environment steps
with the defaults (README, "Results"); within the suite's budget of two minutes the run gets
20K. Before training the greedy agent succeeds in none of the 20 evaluation episodes; after
20K steps with the defaults, seed 0 succeeds in 65% of them with float32 updates and in 55%
with bfloat16 ones (``update_dtype`` auto picks bfloat16 where the CPU has AMX units). The
test asks for 20%: seeds 1 and 2 measured 90% and 35% (float32), 50% and 40% (bfloat16).

An earlier version of this test trained 15K steps with ε decaying over 8K and asked how often
the greedy pick(p1) boarded its passenger: 0-40% over three seeds and both dtypes, seed 0 at
exactly the threshold. The faster decay also learned slower: 10-45% task success at 25K.
"""

from __future__ import annotations

import csv
from pathlib import Path

from hdreprel.config import TrainConfig
from hdreprel.runs.loop import train

CONFIG = TrainConfig.of(
    steps=20_000,
    seed=0,
    eval_every=20_000,
    eval_episodes=20,
    checkpoint_every=20_000,
)


def test_hdreprel_learns_taxi_task_1(tmp_path: Path) -> None:
    train(CONFIG, tmp_path / "run", progress=False)
    with (tmp_path / "run" / "metrics.csv").open() as f:
        rows = list(csv.DictReader(f))
    assert [int(r["step"]) for r in rows] == [0, 20_000]
    before, after = (float(r["eval_success"]) for r in rows)
    assert before == 0.0
    assert after >= 0.2, f"greedy success {after:.0%} after 20K steps (untrained: 0%)"
