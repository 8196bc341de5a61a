"""Checkpoints written before the agent was composed of parts (commit 6c70963) still load,
and resume as that code resumed them.

``tests/data/old-checkpoint`` is a tiny Craftworld run (every part of ours on: grounding
network, other groundings, hindsight, argument marks) that the code of 6c70963 trained to
step 150 and checkpointed; ``resumed_metrics.csv`` is what the same code wrote when it
resumed the run to step 300 (``make.py`` says how it was made)."""

from __future__ import annotations

import gzip
import hashlib
import shutil
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import torch

from hdreprel.config import TrainConfig
from hdreprel.learning.dqn import configure_torch
from hdreprel.runs.build import build_agent, make_env
from hdreprel.runs.folder import RunFolder
from hdreprel.runs.loop import train

FIXTURE = Path(__file__).parent / "data" / "old-checkpoint"
OLD_KEYS = {
    "learners", "statuses", "groundings", "executor", "grounding", "hindsight", "facts",
    "reach_rewards",
}  # fmt: skip


def float_kernels(threads: int) -> str:
    """A digest of this machine's float32 arithmetic in torch, set up as training sets it up
    (``threads``): a convolution, a matmul and a backward pass of the fixture's shapes. Where
    it differs from the recording machine's, training there rounds differently, and no
    recorded curve can be reproduced."""
    configure_torch(threads)
    g = torch.Generator().manual_seed(0)
    images = torch.rand(32, 1, 10, 10, generator=g)
    kernel = torch.randn(2, 1, 4, 4, generator=g, requires_grad=True)
    weights = torch.randn(2 * 7 * 7, 16, generator=g, requires_grad=True)
    out = torch.relu(torch.nn.functional.conv2d(images, kernel)).flatten(1) @ weights
    out.square().sum().backward()  # type: ignore[no-untyped-call]
    values = [out, kernel.grad, weights.grad]
    return hashlib.sha256(b"".join(v.detach().numpy().tobytes() for v in values)).hexdigest()


def same(a: Any, b: Any, path: str = "") -> list[str]:
    """Where two checkpoint states differ (tensors and arrays exactly, lists and tuples alike)."""
    if isinstance(a, torch.Tensor | np.ndarray):
        ok = type(a) is type(b) and a.shape == b.shape and a.dtype == b.dtype
        equal = torch.equal if isinstance(a, torch.Tensor) else np.array_equal
        return [] if ok and equal(a, b) else [path]
    if isinstance(a, dict):
        if not isinstance(b, dict) or a.keys() != b.keys():
            return [f"{path}: keys"]
        return [d for k in a for d in same(a[k], b[k], f"{path}/{k}")]
    if isinstance(a, list | tuple):
        if not isinstance(b, list | tuple) or len(a) != len(b):
            return [f"{path}: length"]
        return [
            d for i, (x, y) in enumerate(zip(a, b, strict=True)) for d in same(x, y, f"{path}[{i}]")
        ]
    return [] if a == b else [f"{path}: {a!r} != {b!r}"]


@pytest.fixture
def old_run(tmp_path: Path) -> Path:
    """A copy of the fixture's run folder, its checkpoint unpacked."""
    run = tmp_path / "old"
    (run / "checkpoints").mkdir(parents=True)
    for name in ("config.json", "metrics.csv"):
        shutil.copy(FIXTURE / name, run / name)
    with gzip.open(FIXTURE / "latest.pt.gz") as packed:
        (run / "checkpoints" / "latest.pt").write_bytes(packed.read())
    return run


def test_an_old_checkpoint_loads_whole(old_run: Path) -> None:
    """Every entry of the old agent state finds its part: saved again, it is the same."""
    config = TrainConfig.load(old_run / "config.json")
    state = RunFolder(old_run).load_checkpoint()["agent"]
    assert set(state) == OLD_KEYS
    assert state["hindsight"]["steps"] and state["statuses"]  # the fixture exercises them
    agent = build_agent(config, make_env(config))
    agent.load_state_dict(state)
    again = agent.state_dict()
    # Each learner's state holds its config for the record, which no load reads: the learner
    # config has since gained the fields a run kept elsewhere (buffer_size, n_step,
    # bound_targets); every value the old record holds is still there.
    for lifted, learner in state["learners"].items():
        old, new = learner["dqn"]["config"], again["learners"][lifted]["dqn"]["config"]
        assert old.items() <= new.items(), lifted
        assert new.keys() - old.keys() == {"buffer_size", "n_step", "bound_targets"}
        learner["dqn"]["config"] = new
    # A hindsight step has since gained the next state's action mask, None where not kept.
    old_steps = [tuple(s[:-1]) for s in again["hindsight"]["steps"]]
    assert same(old_steps, state["hindsight"]["steps"]) == []
    assert {s[-1] for s in again["hindsight"]["steps"]} == {None}
    state["hindsight"]["steps"] = again["hindsight"]["steps"]
    assert same(state, again) == []


def test_an_old_checkpoint_resumes_as_the_old_code_resumed_it(old_run: Path) -> None:
    config = TrainConfig.load(old_run / "config.json")
    if float_kernels(config.run.threads) != (FIXTURE / "float_kernels.txt").read_text().strip():
        pytest.skip("torch rounds differently here than where the fixture was recorded")
    train(
        TrainConfig.from_json({**config.to_json(), "steps": 300}),
        old_run,
        resume=True,
        progress=False,
    )
    assert (old_run / "metrics.csv").read_text() == (FIXTURE / "resumed_metrics.csv").read_text()
