"""Errors of training runs, kept apart from the training code so the CLI loads fast."""

from __future__ import annotations

from pathlib import Path


class FileKeyError(ValueError):
    """A file (a grid, a domain declaration) that cannot be used: names the file and the key
    at fault."""

    def __init__(self, file: Path, key: str, message: str) -> None:
        self.file, self.key = file, key
        super().__init__(f"{file}: {key}: {message}" if key else f"{file}: {message}")


class ConfigError(ValueError):
    """A config field's value out of range or of the wrong type: ``field`` names the field
    (``lr``), so a caller can say where the value was written without reading the message."""

    def __init__(self, field: str, message: str) -> None:
        self.field = field
        super().__init__(message)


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


class RunFinished(CheckpointError):
    """``--resume`` of a finished run with no more steps to train: nothing was changed."""


class TrainingDiverged(RuntimeError):
    """A learner's loss became NaN or infinite; the run stopped and recorded the failure."""

    def __init__(self, learner: str, step: int, checkpoint: Path) -> None:
        self.learner, self.step, self.checkpoint = learner, step, checkpoint
        super().__init__(
            f"training diverged: the loss of {learner} is not finite at step {step}; the last "
            f"checkpoint from before is {checkpoint}, and summary.json records the failure"
        )
