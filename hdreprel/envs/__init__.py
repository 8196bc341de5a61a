"""The hybrid grid worlds of Hybrid Deep RePReL, registered with gymnasium on import.

- ``hdreprel/HybridTaxi-v0`` (:class:`HybridTaxiEnv`): ``passengers=N`` taxi passengers.
- ``hdreprel/Craftworld-v0`` (:class:`CraftworldEnv`): ``task="make_bread" | "build_house" |
  "break_rock"``.

:func:`make_task` builds the paper's six tasks from :data:`TASKS`.
"""

from hdreprel.envs.craftworld import CraftworldEnv
from hdreprel.envs.presets import TASKS, TaskPreset, make_task, preset_for_goal, task_preset
from hdreprel.envs.registration import CRAFTWORLD_ID, TAXI_ID, register_envs
from hdreprel.envs.taxi import HybridTaxiEnv

register_envs()

__all__ = [
    "CRAFTWORLD_ID",
    "TASKS",
    "TAXI_ID",
    "CraftworldEnv",
    "HybridTaxiEnv",
    "TaskPreset",
    "make_task",
    "preset_for_goal",
    "register_envs",
    "task_preset",
]
