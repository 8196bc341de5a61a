"""Gymnasium ids of the hdreprel envs and their idempotent registration."""

from __future__ import annotations

import gymnasium

TAXI_ID = "hdreprel/HybridTaxi-v0"
CRAFTWORLD_ID = "hdreprel/Craftworld-v0"

_ENTRY_POINTS = {
    TAXI_ID: ("hdreprel.envs.taxi:HybridTaxiEnv", 1000),
    CRAFTWORLD_ID: ("hdreprel.envs.craftworld:CraftworldEnv", 500),
}


def register_envs() -> None:
    """Register every hdreprel env id with gymnasium; calling it again changes nothing."""
    for env_id, (entry_point, max_episode_steps) in _ENTRY_POINTS.items():
        if env_id not in gymnasium.registry:
            gymnasium.register(
                id=env_id, entry_point=entry_point, max_episode_steps=max_episode_steps
            )
