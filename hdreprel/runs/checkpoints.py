"""The format of a run's checkpoints, and ``migrate``: the one place that reads an older one.

Every checkpoint the package writes (``latest.pt``, ``step_<N>.pt``, ``best.pt``) holds
``format_version``, the version of its format below. ``RunFolder.load_checkpoint`` hands each
loaded checkpoint to ``migrate``, which brings one of any older version to the current one,
a step at a time; the loaders after it (the run loop, the agent's parts, the replay buffers)
read the current format only. A change to what a checkpoint holds adds a version and a step
here, with a test in tests/test_checkpoints.py.

Versions:

- 0, no ``format_version``: every checkpoint written before 2026-12-24. What such a file
  holds depends on when it was written; each gap in it is filled as the code of its day
  loaded it (``_unversioned_to_1``).
- 1 (2026-12-24): the version in the file; otherwise as the last unversioned ones: a
  ``latest.pt`` holds ``seconds`` and every part's entries, every checkpoint
  ``network_names``, every replay buffer ``reward_max``.

An old run's config (in config.json and in a checkpoint's ``config``) is not migrated here:
``TrainConfig.from_json`` fills the fields it lacks (``hdreprel.config.LEGACY_DEFAULTS``),
for every reader of a config, most of which never open a checkpoint.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

from hdreprel.errors import CheckpointError

CHECKPOINT_VERSION = 1
"""The format version of the checkpoints this code writes."""
VERSION_KEY = "format_version"
"""The key of a checkpoint that holds its format version."""


def migrate(state: dict[str, Any], path: Path) -> dict[str, Any]:
    """The checkpoint ``state`` (loaded from ``path``) in the current format: each migration
    step from its version up applied in turn. The state given is left as it was. A
    CheckpointError names the file where its version is newer than this code's, or no
    version at all that hdreprel wrote."""
    version = state.get(VERSION_KEY, 0)  # the one place a checkpoint may lack a key
    if isinstance(version, bool) or not isinstance(version, int) or version < 0:
        raise CheckpointError(
            f"checkpoint {path} has format version {version!r}, which no hdreprel writes"
        )
    if version > CHECKPOINT_VERSION:
        raise CheckpointError(
            f"checkpoint {path} has format version {version}, newer than this hdreprel's "
            f"{CHECKPOINT_VERSION} (a newer hdreprel wrote it: update hdreprel to load it)"
        )
    for step in MIGRATIONS[version:]:
        try:
            state = step(state)
        except (KeyError, TypeError, AttributeError) as e:  # a part of it is not there
            raise CheckpointError(
                f"checkpoint {path} is not a whole checkpoint of format version {version}: "
                f"{type(e).__name__} {e}"
            ) from e
    return state


def _unversioned_to_1(state: dict[str, Any]) -> dict[str, Any]:
    """Version 0 (no version) to 1: what the loaders of the day filled in for a checkpoint
    written before the part that saves it existed, filled in here instead.

    - ``network_names``: the names of the networks a checkpoint holds, kept since
      2026-12-17 (46814e7) so that a loader notices one gone missing; an older one is taken
      to hold what it names.
    - ``seconds`` (``latest.pt``): the seconds spent per part of training, kept since
      2026-12-18 (460d30a) so that a resumed run's summary.json counts its whole time; an
      older run's time before its checkpoint is unknown, and counts as none.
    - ``statuses`` (an HDRePReL agent's): each grounding's status in the current state,
      kept since all_groundings existed (2026-12-14, 455dcc2); an older one has none, as a
      newly built agent.
    - ``hindsight``, ``facts``, ``reach_rewards`` (an HDRePReL agent's): the hindsight
      segment, the current facts and the rewards for really reached subgoals, kept since
      hindsight existed (2026-12-14, 2e8d08f and f95fd72); an older one has an empty
      segment, no facts and no rewards, as a newly built agent.
    - ``reward_max`` (each learner's replay buffer): the largest terminal and non-terminal
      reward stored, kept since --bound-targets (2026-12-14, 878b90f); an older buffer has
      seen none, and bounds no target until it stores a new transition.
    """
    state = {**state, VERSION_KEY: 1}
    networks = state.get("networks")
    if "network_names" not in state and isinstance(networks, dict):
        state["network_names"] = sorted(networks)
    if "agent" in state:
        state.setdefault("seconds", {})
        agent = state["agent"] = dict(state["agent"])
        if "executor" in agent:  # an HDRePReL agent (the baseline keeps no plan)
            agent.setdefault("statuses", [])
            if "hindsight" not in agent:
                agent.update(hindsight={"steps": []}, facts=[], reach_rewards=[])
        learners = agent["learners"] = dict(agent["learners"])
        for name, learner in learners.items():
            if "reward_max" not in learner["buffer"]:
                seen_none = [-float("inf"), -float("inf")]
                buffer = {**learner["buffer"], "reward_max": seen_none}
                learners[name] = {**learner, "buffer": buffer}
    return state


MIGRATIONS: tuple[Callable[[dict[str, Any]], dict[str, Any]], ...] = (_unversioned_to_1,)
"""The migration steps, in order: the one at index v brings version v to version v + 1 (one
per version before the current one)."""
