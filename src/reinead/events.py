"""TensorBoard event files of a run, for the tools researchers already use.

`metrics.jsonl` stays the record: its lines are named as CleanRL and SB3 name theirs
(`losses/...`, `charts/...`), and `write_scalars` turns them into TensorBoard scalars, one tag per
phase and name (`online/losses/policy`), stepped by the line's iteration or epoch. The event file
is rewritten whole from the log each time (after every training stage), so a resumed run, whose
log is cut back to its checkpoints, shows no step twice. `write_images` adds a report's pictures
(the episode strip, the accuracy per step, the figures). TensorBoard is an optional extra
(`pip install 'reinead[tensorboard]'`); without it nothing is written and the log is all.

    tensorboard --logdir reports/demo/tensorboard
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
from PIL import Image

STEP_KEYS = ("iteration", "epoch")
"""The fields of a log line that give its step; the rest that are numbers are its scalars."""


def _writer(folder: Path):
    """A SummaryWriter into `folder`, emptied first, or None when TensorBoard is not installed."""
    try:
        from torch.utils.tensorboard import SummaryWriter
    except ImportError:
        return None
    shutil.rmtree(folder, ignore_errors=True)
    return SummaryWriter(str(folder))


def write_scalars(log: Path, folder: Path) -> Path | None:
    """The scalars of the log `metrics.jsonl` as one event file in `folder`, which is emptied
    first; the folder, or None when TensorBoard is not installed or there is no log."""
    if not log.is_file():
        return None
    writer = _writer(folder)
    if writer is None:
        return None
    with writer:
        for line in log.read_text().splitlines():
            try:
                entry = json.loads(line)
            except json.JSONDecodeError:  # a torn last line of a killed run: the resumed run cuts it
                continue
            step = next((int(entry[key]) for key in STEP_KEYS if key in entry), 0)
            for name, value in entry.items():
                if name not in (*STEP_KEYS, "phase") and isinstance(value, int | float) and not isinstance(value, bool):
                    writer.add_scalar(f"{entry.get('phase', 'run')}/{name}", value, step)
    return folder


def write_images(images: dict[str, Path], folder: Path) -> Path | None:
    """Pictures (tag -> PNG) as images of one event file in `folder`, which is emptied first;
    the folder, or None when TensorBoard is not installed."""
    writer = _writer(folder)
    if writer is None:
        return None
    with writer:
        for tag, path in images.items():
            if path.is_file():
                writer.add_image(tag, np.asarray(Image.open(path).convert("RGB")), dataformats="HWC")
    return folder
