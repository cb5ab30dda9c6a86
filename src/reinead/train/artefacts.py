"""The one store of everything trained and saved with its config: the Rein-EAD stages, the passive
baselines' models and anything else made once and reused.

Each artefact is a file `NAME.pt` in the store's folder holding its state, the config it was made
with, the seconds it took and the peak memory it took (`reinead.memory.PeakMemory`, the process's
resident memory above what it held before: the CPU's); it is written atomically, so a killed run
leaves it whole or absent, and loading one made with another config is refused, so a run never
silently reuses what another setting made. A setting added to the package since an artefact was
made is no other config while it keeps its default (`same_config`): a new setting's default is
the behaviour that was there before it, so upgrading the package does not orphan a finished run.
A phase's partial checkpoints, which a resumed run restarts from, are artefacts of the run's
store too (`train.checkpoint.Resumable`).
"""

from __future__ import annotations

import time
from collections.abc import Callable, Mapping
from pathlib import Path

import torch

from reinead.distributed import on_main
from reinead.errors import ConfigError
from reinead.io import load_checkpoint, write_atomically
from reinead.memory import PeakMemory

_UNKNOWN = object()


def same_config(saved: object, current: object, defaults: object) -> bool:
    """Whether an artefact saved with config `saved` was made with `current`: equal, except that a
    field `saved` lacks matches when its current value is its default in `defaults` (the config's
    structure with every default; a field it does not know matches nothing). A field `saved` has
    and `current` lacks (a setting since removed) is a mismatch."""
    if saved == current:
        return True
    if not isinstance(saved, dict) or not isinstance(current, dict) or set(saved) - set(current):
        return False
    known = defaults if isinstance(defaults, dict) else {}
    return all(same_config(saved[key], value, known.get(key)) if key in saved else value == known.get(key, _UNKNOWN)
               for key, value in current.items())


class Artefacts:
    """A folder of artefacts, each saved with the config it depends on; `defaults` is that config's
    structure with every default (`same_config`), or None to require equal configs; `retired`
    names, by artefact, the sections it was once saved with and no longer depends on (left out
    of the saved config before it is compared, so older artefacts still match)."""

    def __init__(self, folder: Path, defaults: dict | None = None,
                 retired: Mapping[str, tuple[str, ...]] | None = None) -> None:
        self.folder, self.defaults, self.retired = folder, defaults or {}, retired or {}

    def path(self, name: str) -> Path:
        return self.folder / f"{name}.pt"

    def _same(self, name: str, saved: dict, config: dict) -> bool:
        """Whether the artefact `name`, saved with config `saved`, was made with `config`."""
        if isinstance(saved, dict):
            saved = {key: value for key, value in saved.items() if key not in self.retired.get(name, ())}
        return same_config(saved, config, self.defaults)

    def matches(self, name: str, config: dict) -> bool:
        """Whether the artefact is saved and was made with this config: `load`'s check, answered
        instead of refused (what a run asks before it copies another run's artefact)."""
        return self.path(name).is_file() and self._same(name, self.read(name)["config"], config)

    def read(self, name: str, keys: tuple[str, ...] = ()) -> dict:
        """The saved artefact, whatever config made it (with `keys` and its config required), or a
        ConfigError naming the file and what is wrong with it."""
        return load_checkpoint(self.path(name), f"{name} checkpoint", ("config", *keys))

    def checked(self, name: str, state: dict, config: dict) -> dict:
        """The artefact's state read by `read`, refused when another config made it."""
        if not self._same(name, state["config"], config):
            raise ConfigError(f"{self.path(name)} was made with another config: use another output folder or delete it")
        return state

    def load(self, name: str, config: dict, keys: tuple[str, ...] = ()) -> dict | None:
        """The artefact's saved state (with `keys` required), or None when there is none; refuses
        one made with another config."""
        return self.checked(name, self.read(name, keys), config) if self.path(name).is_file() else None

    def save(self, name: str, config: dict, state: dict, seconds: float | None = None,
             peak_mib: float | None = None) -> None:
        """Save the state with the config it was made with and the seconds and peak MiB it took to
        make (when they are known: a phase's partial state has neither)."""
        costs = {key: value for key, value in (("seconds", seconds), ("peak_mib", peak_mib)) if value is not None}
        data = {**state, "config": config, **costs}
        write_atomically(self.path(name), lambda target: torch.save(data, target))

    def made_once(self, name: str, config: dict, make: Callable[[], dict], keys: tuple[str, ...] = ()) -> dict:
        """The artefact's saved state; when it is missing, rank 0 of a distributed run makes and
        saves it first (`make` returns the state), and every rank reads the saved one."""
        saved = self.load(name, config, keys)
        if saved is None:
            def make_and_save() -> None:
                start = time.perf_counter()
                with PeakMemory() as memory:
                    state = make()
                self.save(name, config, state, time.perf_counter() - start, memory.mib)

            on_main(make_and_save)
            saved = self.load(name, config, keys)
        return saved
