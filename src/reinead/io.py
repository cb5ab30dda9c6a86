"""Files: every result appears whole or not at all (temporary file, then rename), readable by the
user's group as their umask allows; every checkpoint is read on the CPU, and one that is missing,
truncated, corrupt or of another kind is refused in one line that names it."""

from __future__ import annotations

import json
import os
import tempfile
import zipfile
from collections.abc import Callable
from pathlib import Path
from typing import Any

import torch

from reinead.errors import ConfigError


def write_atomically(path: Path, write: Callable[[Path], None]) -> Path:
    """Call `write` on a temporary file beside `path`, then rename it to `path`.

    A run that is killed or fails half-way leaves no partial file behind.
    """
    path.parent.mkdir(parents=True, exist_ok=True)
    if path.is_dir():
        raise ConfigError(f"cannot write {path}: it is a folder")
    handle, temporary = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=path.suffix)
    os.close(handle)
    try:
        write(Path(temporary))
        os.chmod(temporary, 0o666 & ~current_umask())  # mkstemp's 0600 would hide results from the group
        os.replace(temporary, path)
    except BaseException:
        Path(temporary).unlink(missing_ok=True)
        raise
    return path


def write_json(path: Path, data: Any) -> Path:
    """Write `data` as indented JSON, atomically."""
    return write_atomically(path, lambda target: target.write_text(json.dumps(data, indent=2) + "\n"))


def current_umask() -> int:
    """The process's umask (reading it means setting it, so it is set straight back)."""
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


LEGACY_MAGIC = b"\x80\x02\x8a\x0a"
"""How a file of torch's format before 1.6 starts (a pickle of its magic number), as published
weights of that time are: it has no zip directory to show it whole."""


def load_checkpoint(path: Path, what: str, keys: tuple[str, ...] = ()) -> dict:
    """The dict saved in `path` (on the CPU, tensors and plain data only), or a ConfigError that
    names the file: missing, unreadable (truncated, corrupt, not a torch file) or not a `what`
    (not a dict, or lacking one of `keys`)."""
    if not path.is_file():
        raise ConfigError(f"{what} {path} does not exist")
    with path.open("rb") as stream:
        legacy = stream.read(len(LEGACY_MAGIC)) == LEGACY_MAGIC
    if not legacy and not zipfile.is_zipfile(path):  # torch.save writes a zip archive, its directory at the end
        raise ConfigError(f"{what} {path} is not a torch checkpoint: truncated, empty or another kind of file")
    try:
        saved = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as error:  # torch raises many kinds on a bad file: say which file, in one line
        reason = str(error).strip().splitlines()[0] if str(error).strip() else type(error).__name__
        raise ConfigError(f"{what} {path} cannot be read (corrupt?): {reason[:160]}") from error
    missing = [key for key in keys if not isinstance(saved, dict) or key not in saved]
    if not isinstance(saved, dict) or missing:
        raise ConfigError(f"{path} is not a {what} of reinead" + (f": it lacks {', '.join(missing)}"
                                                                   if isinstance(saved, dict) else ""))
    return saved


def load_state(module: torch.nn.Module, state: object, path: Path, what: str) -> None:
    """`module.load_state_dict(state)`, or a ConfigError naming the file when the state does not fit
    (another architecture, size or version)."""
    try:
        module.load_state_dict(state)
    except (RuntimeError, TypeError, KeyError, AttributeError) as error:
        reason = str(error).strip().splitlines()[0]
        raise ConfigError(f"{what} {path} does not fit this model (another size or version?): {reason[:200]}") \
            from error
