"""The checkpoints of a run's training stages: which of the run's settings each stage's artefact
depends on (`STAGE_SECTIONS`), the checkpoint folder that saves and reuses them (`Checkpoints`),
and what runs share of each other's (`share_stages`, `reusable`).
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

from reinead.config import to_dict
from reinead.errors import ConfigError
from reinead.io import write_atomically
from reinead.train.artefacts import Artefacts
from reinead.train.run_config import RunConfig

STAGE_SECTIONS = {
    "backbone": ("task", "world", "dynamics", "backbone"),
    "patch_bank": ("task", "world", "dynamics", "backbone", "oapa"),
    "offline": ("task", "seed", "world", "dynamics", "pretraining_dynamics", "backbone", "oapa", "defender",
                "offline"),
    "online": ("task", "seed", "world", "dynamics", "pretraining_dynamics", "backbone", "oapa", "defender",
               "offline", "online"),
}
"""The run sections each stage depends on. The backbone and the bank are made in the pretraining
region (`RunConfig.pretraining`): their "dynamics" is that one, so a run that takes another run's
region for them (a further geometry of an evaluation) reuses that run's checkpoints. They are
seeded by their own sections (`backbone.seed`, `oapa.seed`), not by the run's seed, so runs that
differ in it alone share them."""

PRETRAINING_STAGES = ("backbone", "patch_bank")

RETIRED_SECTIONS = {"backbone": ("seed",), "patch_bank": ("seed",)}
"""The sections a stage's checkpoint was once saved with and no longer depends on (the run's seed,
in checkpoints saved before commit a5423a3): left out when an older checkpoint is compared, so it
is still reused."""


def stage_config(config: RunConfig, stage: str) -> dict:
    """The parts of the run's config that the stage's result depends on (`STAGE_SECTIONS`)."""
    sections = to_dict(config)
    if stage in PRETRAINING_STAGES:
        sections["dynamics"] = to_dict(config.pretraining)
    return {section: sections[section] for section in STAGE_SECTIONS[stage]}


RUN_DEFAULTS = to_dict(RunConfig())
"""Every section of `RunConfig` at its defaults: what a setting a checkpoint predates is taken to
have been (`train.artefacts.same_config`)."""


class Checkpoints:
    """The run's checkpoint folder, an artefact store (`train.artefacts`) whose artefacts are the
    stages, each saved with the parts of the config it depends on (`STAGE_SECTIONS`), so a run
    with other settings for later stages reuses the earlier ones."""

    def __init__(self, folder: Path, config: RunConfig) -> None:
        self.store, self.config = Artefacts(folder, RUN_DEFAULTS, RETIRED_SECTIONS), config

    def path(self, name: str) -> Path:
        return self.store.path(name)

    def stage_config(self, stage: str) -> dict:
        """The parts of the config that the stage's result depends on."""
        return stage_config(self.config, stage)

    def load(self, name: str, stage: str) -> dict | None:
        """The stage's saved state, or None; refuses one made with other settings."""
        return self.store.load(name, self.stage_config(stage))

    def save(self, name: str, stage: str, state: dict, seconds: float, peak_mib: float) -> None:
        """Save a stage's state with its config and the seconds and peak MiB it took to make."""
        self.store.save(name, self.stage_config(stage), state, seconds, peak_mib)

    def made_once(self, name: str, stage: str, make: Callable[[], dict]) -> dict:
        """The stage's saved state, made (by rank 0) and saved first when it is missing."""
        return self.store.made_once(name, self.stage_config(stage), make)


def saved_seconds(saved: dict) -> float:
    """How long a checkpointed stage took to train (NaN for checkpoints older than that record)."""
    return float(saved.get("seconds", float("nan")))


def saved_peak(saved: dict) -> float:
    """The peak MiB a checkpointed stage took to train (NaN for checkpoints older than that record)."""
    return float(saved.get("peak_mib", float("nan")))


def share_stages(source: Path, target: Path, config: RunConfig) -> None:
    """Copy the backbone, patch-bank and offline-phase checkpoints of the run in `source` into the
    run in `target` when they were made with the settings `config` gives those stages, so runs
    that differ only in later stages (the ablation's variants) train them once. A copied offline
    stage carries its random generators, so the online phase continues exactly as after training."""
    mine, theirs = Checkpoints(target / "checkpoints", config), Checkpoints(source / "checkpoints", config).store
    for name, stage in (("backbone", "backbone"), ("patch_bank", "patch_bank"), ("defender_offline", "offline")):
        path = theirs.path(name)
        if not mine.path(name).is_file() and theirs.matches(name, mine.stage_config(stage)):
            write_atomically(mine.path(name), lambda copy, path=path: copy.write_bytes(path.read_bytes()))


def reusable(folder: Path, config: RunConfig) -> bool:
    """Whether `folder` holds every training stage's checkpoint, made with this config's settings."""
    checkpoints = Checkpoints(folder / "checkpoints", config)
    stages = (("backbone", "backbone"), ("patch_bank", "patch_bank"), ("defender_offline", "offline"),
              ("defender_online", "online"))
    try:
        return all(checkpoints.load(name, stage) is not None for name, stage in stages)
    except ConfigError:
        return False
