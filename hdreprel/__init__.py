"""Hybrid Deep RePReL: relational planning in Prolog over deep RL on hybrid observations."""

__version__ = "0.1.0"
