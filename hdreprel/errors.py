"""Errors of training runs, kept apart from the training code so the CLI loads fast."""

from __future__ import annotations

from pathlib import Path


class CheckpointError(RuntimeError):
    """A checkpoint or run folder that cannot be used."""


class TrainingInterrupted(Exception):
    """Training stopped on a signal after saving a checkpoint."""

    def __init__(self, signum: int, step: int, checkpoint: Path) -> None:
        self.signum = signum
        self.step = step
        self.checkpoint = checkpoint
        super().__init__(
            f"interrupted by signal {signum} at step {step}; checkpoint saved to {checkpoint}"
        )
