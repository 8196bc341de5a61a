"""Hybrid Deep RePReL: relational planning in Prolog over deep RL on hybrid observations."""

__version__ = "0.1.0"

# Importing the package registers its gymnasium ids (hdreprel/HybridTaxi-v0, ...).
import hdreprel.envs  # noqa: F401
