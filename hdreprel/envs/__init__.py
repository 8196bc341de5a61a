"""The hybrid grid worlds of Hybrid Deep RePReL, registered with gymnasium on import.

- ``hdreprel/HybridTaxi-v0`` (:class:`HybridTaxiEnv`): ``passengers=N`` taxi passengers.
- ``hdreprel/Craftworld-v0`` (:class:`CraftworldEnv`): ``task="make_bread" | "build_house" |
  "break_rock"``.
- ``hdreprel/Office-v0`` (:class:`OfficeEnv`): ``task="deliver_coffee" | "deliver_mail" |
  "deliver_both"``.

The ids, and each domain's task presets, are declared beside its domain file
(``domains/NAME.toml``, read by hdreprel.declarations); :func:`make_task` builds a task from them,
and :func:`action_names` names its actions.

:class:`GridEnv` and the helpers beside it (``hdreprel.envs.base``) are public: the base of
every grid world here, and of a domain of your own (``hdreprel new-domain`` writes one).
The contract every environment meets is docs/environments.md; ``hdreprel check`` tests it.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

from hdreprel.declarations import TaskPreset
from hdreprel.envs.base import (
    ACTION_NAMES,
    DOWN,
    DROP,
    IMAGE_SCALE,
    LEFT,
    N_ACTIONS,
    PICK,
    RIGHT,
    UP,
    Cell,
    GridEnv,
    Observation,
    action_mask,
    bordered,
    cell_term,
    check_option_keys,
    image_codes,
    move_table,
    parse_cell,
    reward_constant,
)
from hdreprel.envs.presets import action_names, make_task
from hdreprel.envs.registration import register_declaration, register_envs

if TYPE_CHECKING:
    from hdreprel.envs.craftworld import CraftworldEnv
    from hdreprel.envs.office import OfficeEnv
    from hdreprel.envs.taxi import HybridTaxiEnv

register_envs()  # by entry-point strings: no environment module is imported until it is made

_CLASSES = {
    "CraftworldEnv": "hdreprel.envs.craftworld",
    "HybridTaxiEnv": "hdreprel.envs.taxi",
    "OfficeEnv": "hdreprel.envs.office",
}


def __getattr__(name: str) -> Any:
    """The environment classes, imported on first use (``hdreprel plan taxi`` needs only
    taxi's; each module costs its start-up)."""
    if name in _CLASSES:
        return getattr(importlib.import_module(_CLASSES[name]), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


__all__ = [
    "ACTION_NAMES",
    "DOWN",
    "DROP",
    "IMAGE_SCALE",
    "LEFT",
    "N_ACTIONS",
    "PICK",
    "RIGHT",
    "UP",
    "Cell",
    "CraftworldEnv",
    "GridEnv",
    "HybridTaxiEnv",
    "Observation",
    "OfficeEnv",
    "TaskPreset",
    "action_mask",
    "action_names",
    "bordered",
    "cell_term",
    "check_option_keys",
    "image_codes",
    "make_task",
    "move_table",
    "parse_cell",
    "register_declaration",
    "register_envs",
    "reward_constant",
]
