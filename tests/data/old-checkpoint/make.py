"""Make the old-checkpoint fixture of tests/test_old_checkpoints.py with the code of commit
6c70963, the last whose agent kept every switch as a branch:

    mkdir /tmp/old && git archive 6c70963 | tar -x -C /tmp/old
    PYTHONPATH=/tmp/old python tests/data/old-checkpoint/make.py

A tiny Craftworld run trains to step 150 (its config.json, metrics.csv and gzipped
latest.pt are the fixture), then resumes to step 300 (its metrics.csv: resumed_metrics.csv);
float_kernels.txt says how this machine's torch rounds.
"""

from __future__ import annotations

import gzip
import shutil
import sys
import tempfile
from pathlib import Path

from hdreprel.config import TrainConfig
from hdreprel.runs.loop import train

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent.parent))
from test_old_checkpoints import float_kernels  # noqa: E402

TINY = dict(
    task="make_bread",
    steps=150,
    collect_steps=50,
    learning_starts=100,
    batch_size=32,
    buffer_size=200,
    eval_every=150,
    eval_episodes=2,
    checkpoint_every=1000,
    epsilon_decay_steps=300,
    hidden=(16,),
    channels=(2, 2),
)

with tempfile.TemporaryDirectory() as tmp:
    run = Path(tmp) / "run"
    train(TrainConfig.for_domain("craftworld", **TINY), run, progress=False)
    for name in ("config.json", "metrics.csv"):
        shutil.copy(run / name, HERE / name)
    with gzip.open(HERE / "latest.pt.gz", "wb", compresslevel=9) as packed:
        packed.write((run / "checkpoints" / "latest.pt").read_bytes())
    longer = TrainConfig.for_domain("craftworld", **{**TINY, "steps": 300})
    train(longer, run, resume=True, progress=False)
    shutil.copy(run / "metrics.csv", HERE / "resumed_metrics.csv")
(HERE / "float_kernels.txt").write_text(float_kernels(longer.threads) + "\n")
