"""The GIF of a traced episode: its frames captioned, written as an animation.

``hdreprel explain --gif`` checks the path first (``check_writable``), replays the episode
for its ``rgb_array`` frames (hdreprel.watch.explain.episode_frames), captions them from the
trace (``frame_captions``) and writes them (``write_gif``).
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import numpy.typing as npt

if TYPE_CHECKING:  # hdreprel.watch.explain imports this module
    from hdreprel.watch.explain import Trace


def check_writable(path: Path) -> None:
    """Raise a ValueError now, before an episode is run, where ``path`` cannot be written."""
    if path.is_dir():
        raise ValueError(f"--gif {path} is a folder, not a file")
    parent = path.parent
    if not parent.is_dir():
        raise ValueError(f"--gif {path}: the folder {parent} does not exist")
    if not os.access(parent, os.W_OK) or (path.exists() and not os.access(path, os.W_OK)):
        raise ValueError(f"--gif {path}: not writable")


def frame_captions(trace: Trace) -> list[tuple[str, str]]:
    """Two caption lines per frame: the reset's, then each step's (running option, action,
    reward, return so far)."""
    first = trace.steps[0].plan if trace.steps else ()
    captions = [("reset", "plan: " + " ; ".join(first) if first else "")]
    total = 0.0
    for s in trace.steps:
        total += s.reward
        captions.append(
            (
                f"step {s.step + 1}  {s.option or ''}".rstrip(),
                f"{trace.header.actions[s.action]}  r {s.reward:+.1f}  R {total:+.1f}",
            )
        )
    return captions


def write_gif(
    path: Path,
    frames: Sequence[npt.NDArray[np.uint8]],
    captions: Sequence[tuple[str, str]],
    fps: float = 4.0,
) -> None:
    """An animated GIF of ``frames``, each with its two caption lines written above it."""
    from PIL import Image, ImageDraw, ImageFont

    font = ImageFont.load_default()
    strip = 26
    images = []
    for frame, (top, bottom) in zip(frames, captions, strict=True):
        picture = Image.new("RGB", (frame.shape[1], frame.shape[0] + strip), "white")
        picture.paste(Image.fromarray(frame), (0, strip))
        draw = ImageDraw.Draw(picture)
        draw.text((3, 1), top, fill="black", font=font)
        draw.text((3, 13), bottom, fill="black", font=font)
        images.append(picture)
    try:
        images[0].save(
            path,
            format="GIF",
            save_all=True,
            append_images=images[1:],
            duration=int(1000 / fps),
            loop=0,
        )
    except OSError as e:
        raise ValueError(f"--gif {path}: {e.strerror or e}") from e
