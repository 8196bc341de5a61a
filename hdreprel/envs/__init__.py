"""The hybrid grid worlds of Hybrid Deep RePReL, registered with gymnasium on import.

- ``hdreprel/HybridTaxi-v0`` (:class:`HybridTaxiEnv`): ``passengers=N`` taxi passengers.
- ``hdreprel/Craftworld-v0`` (:class:`CraftworldEnv`): ``task="make_bread" | "build_house" |
  "break_rock"``.
- ``hdreprel/Office-v0`` (:class:`OfficeEnv`): ``task="deliver_coffee" | "deliver_mail" |
  "deliver_both"``.

The ids, and each domain's task presets, are declared beside its domain file
(``domains/NAME.toml``, read by hdreprel.domains); :func:`make_task` builds a task from them.
"""

from hdreprel.domains import TaskPreset
from hdreprel.envs.craftworld import CraftworldEnv
from hdreprel.envs.office import OfficeEnv
from hdreprel.envs.presets import make_task
from hdreprel.envs.registration import register_declaration, register_envs
from hdreprel.envs.taxi import HybridTaxiEnv

register_envs()

__all__ = [
    "CraftworldEnv",
    "HybridTaxiEnv",
    "OfficeEnv",
    "TaskPreset",
    "make_task",
    "register_declaration",
    "register_envs",
]
