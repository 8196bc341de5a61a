"""Runs: build, train, evaluate, checkpoint, resume and transfer one run in its folder.

- ``build``: the environment and the agent a config asks for, and the seeds;
- ``memory``: what a run will hold, refused before anything is built where it does not fit;
- ``evaluate``: greedy evaluation on fixed seeds;
- ``folder``: the run folder's files (config, metrics, checkpoints, summary), every write atomic;
- ``checkpoints``: the checkpoint format's versions, and ``migrate`` from an older one;
- ``log``: the learning curve, TensorBoard and the progress line;
- ``loop``: ``train``, the one training entry point;
- ``resume``: ``--resume``, ``--from`` (+T) and ``load_run``.
"""

from hdreprel.runs.build import Agent, build_agent, make_env, seed_everything
from hdreprel.runs.evaluate import EvalResult, action_mask, evaluate
from hdreprel.runs.folder import LOCK_FILE, RunFolder
from hdreprel.runs.loop import train
from hdreprel.runs.resume import load_run

__all__ = [
    "LOCK_FILE",
    "Agent",
    "EvalResult",
    "RunFolder",
    "action_mask",
    "build_agent",
    "evaluate",
    "load_run",
    "make_env",
    "seed_everything",
    "train",
]
