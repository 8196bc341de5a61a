"""One run's folder: reading and writing its files, each atomically, and holding it locked.

What a run folder holds (config.json, metrics.csv, tb/, checkpoints/, learning_curve.png,
progress.jsonl, summary.json, .lock) is described once, in
docs/training.md#what-a-run-folder-holds.

Every checkpoint holds its format version; ``hdreprel.runs.checkpoints.migrate`` brings an
older one to the current format as it is loaded.

"""

from __future__ import annotations

import csv
import fcntl
import io
import json
import os
import re
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import torch

from hdreprel import files
from hdreprel.config import TrainConfig
from hdreprel.errors import CheckpointError
from hdreprel.runs.checkpoints import CHECKPOINT_VERSION, VERSION_KEY, migrate
from hdreprel.runs.evaluate import EvalResult

METRIC_COLUMNS = (
    "step",
    "episodes",
    "eval_return",
    "eval_success",
    "eval_length",
    "train_return",
    "train_success",
    "epsilon",
    "updates",
    "replans",
)


@dataclass
class RunFolder:
    """Reading and writing one run's files; every write is atomic."""

    path: Path

    @property
    def config_file(self) -> Path:
        return self.path / "config.json"

    @property
    def metrics_file(self) -> Path:
        return self.path / "metrics.csv"

    @property
    def latest(self) -> Path:
        return self.path / "checkpoints" / "latest.pt"

    @property
    def summary_file(self) -> Path:
        return self.path / "summary.json"

    @property
    def progress_file(self) -> Path:
        return self.path / PROGRESS_FILE

    def state(self) -> tuple[str, str]:
        """What the folder holds, and a word on it: ``new`` (nothing, or no folder),
        ``interrupted`` (a run that has not finished), ``finished``, ``failed`` (its reason),
        or ``foreign`` (files no run wrote, named)."""
        if not self.path.exists():
            return "new", ""
        if not self.path.is_dir():
            return "foreign", f"{self.path} is a file, not a folder"
        if not self.config_file.exists():
            names = sorted(p.name for p in self.path.iterdir() if p.name not in NOT_FOREIGN)
            if not names:
                return "new", ""
            more = f" and {len(names) - 5} more" if len(names) > 5 else ""
            return (
                "foreign",
                f"{self.path} holds files that are not a run ({', '.join(names[:5])}{more})",
            )
        summary = self.summary()
        if summary is None:
            return "interrupted", ""
        if summary.get("status") == "failed":
            return "failed", str(summary.get("reason", ""))
        return "finished", f"at step {summary.get('step')}"

    def config(self) -> TrainConfig:
        """The config of the run here; a CheckpointError where the folder holds no run."""
        if not self.config_file.exists():
            raise CheckpointError(f"{self.path} is not a run folder (no config.json)")
        return TrainConfig.load(self.config_file)

    def summary(self) -> dict[str, Any] | None:
        """The run's summary.json, or None before it finishes."""
        if not self.summary_file.exists():
            return None
        try:
            data = json.loads(self.summary_file.read_text())
        except (OSError, json.JSONDecodeError) as e:
            raise CheckpointError(f"{self.summary_file} is unreadable: {e}") from e
        if not isinstance(data, dict):
            raise CheckpointError(f"{self.summary_file} is not a run summary")
        return data

    @contextmanager
    def locked(self) -> Iterator[None]:
        """Hold the folder for this process (made if need be): a second process that asks
        while this one trains is refused at once; the OS lets go when the process dies."""
        try:
            self.path.mkdir(parents=True, exist_ok=True)
            fd = os.open(self.path / LOCK_FILE, os.O_RDWR | os.O_CREAT, 0o644)
        except OSError as e:
            raise CheckpointError(f"cannot make the run folder {self.path}: {e.strerror}") from e
        try:
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                holder = os.pread(fd, 32, 0).decode(errors="replace").strip() or "?"
                raise CheckpointError(
                    f"{self.path} is in use: another hdreprel process (pid {holder}) is training it"
                ) from None
            try:  # the holder's pid, for the refusal above: the lock is the flock
                os.ftruncate(fd, 0)
                os.pwrite(fd, f"{os.getpid()}\n".encode(), 0)
            except OSError as e:  # a full disk: nothing of the run is touched yet
                raise CheckpointError(
                    f"cannot write {self.path / LOCK_FILE}: {e.strerror}; the run was not "
                    "started or changed, so no data was lost"
                ) from e
            yield
        finally:
            os.close(fd)

    def create(self, config: TrainConfig) -> None:
        """Start a new run here: the config is the first file, written atomically."""
        state, why = self.state()
        if state != "new":
            raise CheckpointError(refusal(self.path, state, why))
        (self.path / "checkpoints").mkdir(parents=True, exist_ok=True)
        self.progress_file.unlink(missing_ok=True)  # of no run: state() does not count it
        self.write_config(config)

    def write_config(self, config: TrainConfig) -> None:
        self.write_atomic(self.config_file, json.dumps(config.to_json(), indent=2) + "\n")

    def write_atomic(self, target: Path, data: bytes | str) -> None:
        """Write ``target`` whole or not at all (``hdreprel.files.write_atomic``); a full disk
        leaves the old file and no ``.tmp`` behind, and a CheckpointError says which file it
        was."""
        try:
            files.write_atomic(target, data)
        except files.FileWriteError as e:
            raise CheckpointError(str(e)) from e

    def finish(self, summary: dict[str, Any]) -> None:
        self.write_atomic(self.summary_file, json.dumps(summary, indent=2) + "\n")

    def save_checkpoint(self, state: dict[str, Any], step: int) -> None:
        self._save(self.latest, state)
        networks = {"step": step, "config": state["config"], "networks": state["networks"]}
        self._save(self.checkpoint_path(f"step_{step}"), networks)

    def save_best(
        self, networks: dict[str, Any], config: TrainConfig, step: int, result: EvalResult
    ) -> None:
        """Keep ``networks`` as ``best.pt``: the evaluation ``result`` at ``step`` is the best
        so far (``_better``)."""
        best = {"step": step, "config": config.to_json(), "networks": networks}
        self._save(self.checkpoint_path("best"), {**best, "eval": result.to_json()})

    def _save(self, target: Path, state: dict[str, Any]) -> None:
        # the names of the networks it holds, so that a loader notices one gone missing, and
        # the version of its format, for ``migrate`` to read it after the format changes
        names = sorted(state["networks"])
        state = {**state, "network_names": names, VERSION_KEY: CHECKPOINT_VERSION}
        buffer = io.BytesIO()
        torch.save(state, buffer)
        self.write_atomic(target, buffer.getvalue())

    def checkpoint_path(self, name: str) -> Path:
        """The file of checkpoint ``name``: ``latest``, ``best`` or ``step_<N>``."""
        if name not in ("latest", "best") and not _STEP_CHECKPOINT.fullmatch(name):
            raise CheckpointError(
                f"unknown checkpoint name {name!r}: expected latest, best or step_<N>"
            )
        return self.path / "checkpoints" / f"{name}.pt"

    def checkpoint_names(self) -> list[str]:
        """The checkpoints this run has written, ``step_<N>`` in step order."""
        names = {f.stem for f in (self.path / "checkpoints").glob("*.pt")}
        steps = sorted(int(n[5:]) for n in names if _STEP_CHECKPOINT.fullmatch(n))
        return [n for n in ("latest", "best") if n in names] + [f"step_{k}" for k in steps]

    def load_checkpoint(self, path: Path | None = None) -> dict[str, Any]:
        """The checkpoint at ``path`` (``latest.pt`` where None), in the current format
        whatever version wrote it (``migrate``); a CheckpointError names a file that is
        missing, damaged, of a newer format, or lacks a network it names."""
        path = path or self.latest
        if not path.exists():
            raise CheckpointError(f"no checkpoint at {path}")
        try:
            state: dict[str, Any] = torch.load(path, weights_only=False)
        except Exception as e:  # torch raises many kinds for a damaged file
            raise CheckpointError(f"checkpoint {path} is corrupt or unreadable: {e}") from e
        if not isinstance(state, dict) or not isinstance(state.get("networks"), dict):
            raise CheckpointError(f"checkpoint {path} is not an hdreprel checkpoint")
        state = migrate(state, path)
        missing = sorted(set(state["network_names"]) - set(state["networks"]))
        if missing:
            raise CheckpointError(f"checkpoint {path} lacks the networks of {', '.join(missing)}")
        return state

    def metric_rows(self) -> list[dict[str, str]]:
        """The rows of metrics.csv ([] where there is none), each whole (``whole_rows``): a
        CheckpointError names the file where it cannot be read or was cut."""
        if not self.metrics_file.exists():
            return []
        try:
            text = files.read_text(self.metrics_file, "a metrics file")
        except OSError as e:
            raise CheckpointError(f"{self.metrics_file} is unreadable: {e.strerror or e}") from e
        except ValueError as e:  # not UTF-8, the message names the file and the byte
            raise CheckpointError(str(e)) from e
        return whole_rows(self.metrics_file, text)

    def evaluations(self, step: int, eval_every: int, final: bool) -> list[dict[str, str]]:
        """The rows of metrics.csv, refused (a CheckpointError naming the file) unless they
        hold every evaluation a run made on its way to ``step``: one at step 0 and at each
        multiple of ``eval_every`` up to ``step``, and one at ``step`` where the run finished
        there (``final``). A run whose curve lacks some is no whole result."""
        rows = self.metric_rows()
        have = {int(r["step"]) for r in rows}
        multiples = step // eval_every + 1  # 0, eval_every, ... up to step
        wanted = multiples + (final and step % eval_every != 0)
        found = sum(s <= step and s % eval_every == 0 for s in have)
        found += final and step % eval_every != 0 and step in have
        if found == wanted:
            return rows
        if not self.metrics_file.exists():
            what = "is missing"
        else:  # the first missing one is among the first len(have) + 1 multiples, or step
            gaps = (k * eval_every for k in range(min(multiples, len(have) + 1)))
            first = next((s for s in gaps if s not in have), step)
            what = (
                f"lacks {wanted - found} of the {wanted} evaluations up to step {step}, the "
                f"first at step {first}"
            )
        raise CheckpointError(f"{self.metrics_file} {what}")

    def write_metrics(self, rows: list[dict[str, Any]], columns: tuple[str, ...]) -> None:
        text = io.StringIO()
        writer = csv.DictWriter(text, fieldnames=list(columns), lineterminator="\n")
        writer.writeheader()
        writer.writerows(rows)
        self.write_atomic(self.metrics_file, text.getvalue())


def whole_rows(path: Path, text: str) -> list[dict[str, str]]:
    """The rows of ``text``, the metrics.csv at ``path``, each whole: every field of the
    header, a step count that rises row by row, a number or nothing in every other field, and
    the last line ended by its newline; a CheckpointError names the file and the line of the
    first that is not (a copy cut off mid-row, a row edited by hand)."""
    if not text:
        return []
    if not text.endswith("\n"):
        raise CheckpointError(f"{path}: its last line is cut off (no newline at its end)")
    reader = csv.DictReader(io.StringIO(text, newline=""), strict=True)
    rows: list[dict[str, str]] = []
    try:
        header = reader.fieldnames or []
        if "step" not in header:
            raise CheckpointError(f"{path}: line 1 is not the header of a metrics file")
        for row in reader:
            where = f"{path}: line {reader.line_num}"
            extra = list(row.pop(None, None) or ())  # DictReader's: fields past the header's
            if extra or None in row.values():
                fields = sum(v is not None for v in row.values()) + len(extra)
                raise CheckpointError(
                    f"{where} has {fields} field{'s' * (fields != 1)}, the header "
                    f"{len(header)}: a row cut short or run together"
                )
            step = row["step"]
            if not step.isdigit():
                raise CheckpointError(f"{where}: step {step!r} is not a step count")
            if rows and int(step) <= int(rows[-1]["step"]):
                raise CheckpointError(f"{where}: step {step} comes after step {rows[-1]['step']}")
            for name, value in row.items():
                if value and not _is_number(value):
                    raise CheckpointError(f"{where}: {name} {value!r} is not a number")
            rows.append(row)
    except csv.Error as e:
        raise CheckpointError(f"{path}: not CSV after line {reader.line_num}: {e}") from e
    return rows


def _is_number(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


LOCK_FILE = ".lock"
"""The file a training process holds a lock on (fcntl) while it trains the folder's run."""
PROGRESS_FILE = "progress.jsonl"
"""The file a training process appends its progress to, one JSON object a line."""
NOT_FOREIGN = frozenset((LOCK_FILE, PROGRESS_FILE))
"""Files a folder may hold before its config.json and still be new: no run's results."""
FIRST_CHECKPOINT = 1_000
"""A checkpoint is also written at this step, so a run killed early loses little."""


def refusal(path: Path, state: str, why: str) -> str:
    """Why a new run cannot start in ``path``, and what to do instead."""
    return {
        "interrupted": f"{path} holds an unfinished run; continue it with --resume, or start "
        f"it again with --restart (the old folder is moved aside)",
        "finished": f"{path} holds a finished run ({why}); choose another --out",
        "failed": f"{path} holds a failed run ({why}); --restart moves it aside and starts again",
        "foreign": f"{why}; choose another --out",
    }[state]


_STEP_CHECKPOINT = re.compile(r"step_[0-9]+")
"""The name of a checkpoint that holds the networks at one step."""
