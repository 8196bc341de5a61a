"""Checkpoint format versions: what the package writes, and ``migrate``, each of its steps on
its own, on the old-checkpoint fixture, and refusing a version newer than this code's."""

from __future__ import annotations

import copy
import gzip
import io
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import torch
from test_old_checkpoints import FIXTURE, same

from hdreprel.config import TrainConfig
from hdreprel.errors import CheckpointError
from hdreprel.learning.replay import ReplayBuffer
from hdreprel.runs.checkpoints import CHECKPOINT_VERSION, MIGRATIONS, VERSION_KEY, migrate
from hdreprel.runs.evaluate import EvalResult
from hdreprel.runs.folder import RunFolder

WHERE = Path("run/checkpoints/latest.pt")


def buffer_state(reward_max: bool = True) -> dict[str, Any]:
    buffer = ReplayBuffer(4, None, 2)
    buffer.add(None, np.ones(2, np.float32), 0, 1.0, None, np.zeros(2, np.float32), True)
    state = buffer.state_dict()
    if not reward_max:
        del state["reward_max"]
    return state


def unversioned(agent: dict[str, Any] | None = None) -> dict[str, Any]:
    """A ``latest.pt`` of version 0 as the earliest runs wrote it: no version, no
    ``network_names``, no ``seconds``; ``agent`` its agent state."""
    state: dict[str, Any] = {"step": 10, "networks": {"q": {}}, "config": {}}
    if agent is not None:
        state["agent"] = agent
    return state


def hdreprel_agent(**entries: Any) -> dict[str, Any]:
    """An HDRePReL agent state of before all_groundings and hindsight, and ``entries``."""
    learner = {"dqn": {}, "buffer": buffer_state(), "window": []}
    return {"learners": {"go_to/1": learner}, "groundings": {}, "executor": {}, **entries}


# --- what the package writes --------------------------------------------------------------


def test_every_checkpoint_written_holds_the_version_and_every_key(tmp_path: Path) -> None:
    folder = RunFolder(tmp_path / "run")
    (folder.path / "checkpoints").mkdir(parents=True)
    latest = {"config": {"seed": 0}, "step": 7, "networks": {"q": {}}, "agent": {}, "rng": {}}
    folder.save_checkpoint(latest, 7)
    folder.save_best({"q": {}}, TrainConfig(), 7, EvalResult(2, 1.0, 0.5, 3.0))
    added = {"network_names": ["q"], VERSION_KEY: CHECKPOINT_VERSION}
    wanted = {
        "latest": {**latest, **added},
        "step_7": {"step": 7, "config": {"seed": 0}, "networks": {"q": {}}, **added},
        "best": {"step": 7, "config": TrainConfig().to_json(), "networks": {"q": {}}, **added},
    }
    for name, keys in wanted.items():
        path = folder.checkpoint_path(name)
        raw = torch.load(path, weights_only=False)
        assert set(raw) == set(keys) | ({"eval"} if name == "best" else set()), name
        assert {k: raw[k] for k in keys} == keys, name
        assert folder.load_checkpoint(path) == raw, name  # the current format: no change


# --- migrate, step by step ----------------------------------------------------------------


def test_there_is_one_step_per_version() -> None:
    assert len(MIGRATIONS) == CHECKPOINT_VERSION


def test_an_unversioned_checkpoint_names_its_networks() -> None:
    state = migrate(unversioned(), WHERE)
    assert state["network_names"] == ["q"] and state[VERSION_KEY] == 1
    assert "seconds" not in state  # a networks-only checkpoint (step_<N>, best) has no time


def test_an_unversioned_latest_spent_no_seconds() -> None:
    assert migrate(unversioned({"learners": {}, "grounding": None}), WHERE)["seconds"] == {}
    timed = {**unversioned({"learners": {}, "grounding": None}), "seconds": {"act": 2.5}}
    assert migrate(timed, WHERE)["seconds"] == {"act": 2.5}


def test_an_agent_from_before_all_groundings_has_no_statuses() -> None:
    agent = migrate(unversioned(hdreprel_agent()), WHERE)["agent"]
    assert agent["statuses"] == []
    kept = [("go_to", ("axe",), (True, False, False))]
    assert migrate(unversioned(hdreprel_agent(statuses=kept)), WHERE)["agent"]["statuses"] == kept


def test_an_agent_from_before_hindsight_has_an_empty_segment() -> None:
    agent = migrate(unversioned(hdreprel_agent()), WHERE)["agent"]
    assert agent["hindsight"] == {"steps": []}
    assert agent["facts"] == [] and agent["reach_rewards"] == []
    segment = {"steps": [(1, 2)]}
    mine = hdreprel_agent(hindsight=segment, facts=["a"], reach_rewards=[("go_to", (), [], 1.0)])
    assert migrate(unversioned(mine), WHERE)["agent"] == {**mine, "statuses": []}


def test_the_baseline_gains_no_part_of_hdreprel() -> None:
    agent = {"learners": {"q": {"dqn": {}, "buffer": buffer_state()}}, "grounding": None}
    assert migrate(unversioned(agent), WHERE)["agent"] == agent


def test_a_buffer_from_before_bound_targets_has_seen_no_reward() -> None:
    old = hdreprel_agent()
    old["learners"]["go_to/1"]["buffer"] = buffer_state(reward_max=False)
    buffer = migrate(unversioned(old), WHERE)["agent"]["learners"]["go_to/1"]["buffer"]
    assert buffer["reward_max"] == [-np.inf, -np.inf]
    resumed = ReplayBuffer(4, None, 2)
    resumed.load_state_dict(buffer)
    assert resumed.return_bound() is None and len(resumed) == 1
    kept = migrate(unversioned(hdreprel_agent()), WHERE)["agent"]["learners"]["go_to/1"]
    assert kept["buffer"]["reward_max"] == buffer_state()["reward_max"]


def test_migrate_leaves_the_state_it_is_given_as_it_was() -> None:
    old = unversioned(hdreprel_agent())
    old["agent"]["learners"]["go_to/1"]["buffer"] = buffer_state(reward_max=False)
    before = copy.deepcopy(old)
    migrate(old, WHERE)
    assert same(old, before) == []


def test_a_current_checkpoint_passes_unchanged() -> None:
    state = {**unversioned(hdreprel_agent()), "network_names": ["q"], VERSION_KEY: 1}
    assert migrate(state, WHERE) is state


def test_the_old_fixture_gains_only_the_version_and_its_seconds() -> None:
    with gzip.open(FIXTURE / "latest.pt.gz") as packed:
        raw = torch.load(io.BytesIO(packed.read()), weights_only=False)
    assert VERSION_KEY not in raw and "seconds" not in raw
    state = migrate(raw, WHERE)
    assert same(state, {**raw, VERSION_KEY: 1, "seconds": {}}) == []


# --- versions this code cannot read -------------------------------------------------------


@pytest.mark.parametrize(
    ("version", "says"),
    [
        (CHECKPOINT_VERSION + 1, f"newer than this hdreprel's {CHECKPOINT_VERSION}"),
        ("1", "has format version '1', which no hdreprel writes"),
        (-1, "has format version -1, which no hdreprel writes"),
    ],
)
def test_a_version_this_code_cannot_read_is_refused(
    tmp_path: Path, version: Any, says: str
) -> None:
    folder = RunFolder(tmp_path / "run")
    (folder.path / "checkpoints").mkdir(parents=True)
    torch.save({"networks": {"q": {}}, VERSION_KEY: version}, folder.latest)
    with pytest.raises(CheckpointError) as refused:
        folder.load_checkpoint()
    message = str(refused.value)
    assert message.startswith(f"checkpoint {folder.latest} has format version {version!r}")
    assert says in message


def test_a_future_version_names_both_versions(tmp_path: Path) -> None:
    path = tmp_path / "latest.pt"
    with pytest.raises(CheckpointError, match="newer") as refused:
        migrate({"networks": {}, VERSION_KEY: 7}, path)
    assert str(refused.value) == (
        f"checkpoint {path} has format version 7, newer than this hdreprel's "
        f"{CHECKPOINT_VERSION} (a newer hdreprel wrote it: update hdreprel to load it)"
    )


def test_an_unversioned_checkpoint_with_a_part_missing_is_named(tmp_path: Path) -> None:
    damaged = unversioned({"executor": {}})  # an agent state without its learners
    with pytest.raises(CheckpointError, match="not a whole checkpoint of format version 0"):
        migrate(damaged, tmp_path / "latest.pt")
