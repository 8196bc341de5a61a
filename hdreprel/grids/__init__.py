"""Grids of runs: the grid file (tasks, agents, seeds), running it on Ray, and its report
(results.md and the figures, generated from the run folders)."""
