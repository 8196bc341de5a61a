"""Watching trained agents: one greedy episode step by step (explain, with a GIF), and the
options' networks on fresh maps (probe)."""
