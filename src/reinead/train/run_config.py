"""The configuration of a run's training: every stage's settings in one typed value, its presets,
and what each task changes in them.

`RunConfig` is what `reinead train` reads (a preset, `presets/NAME.yaml`, then the task's
settings, then a YAML file, then `--set`) and what the training stages (`train.stages`) take;
`BaselinesConfig`, what the baselines' training (`train.baselines`) takes; how
`reinead demo` and `reinead evaluate` judge a run is `eval.evaluate_config.EvaluateConfig`, which
holds one.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import TypeVar

from reinead.config import apply_overrides, from_dict, load_preset, load_yaml
from reinead.errors import ConfigError, check_at_least
from reinead.models.defender import DefenderConfig
from reinead.tasks import TASKS
from reinead.train.backbone import BackboneConfig
from reinead.train.doa import DOAConfig
from reinead.train.ead import EADConfig
from reinead.train.oapa import OAPAConfig
from reinead.train.offline import OfflineConfig
from reinead.train.online import OnlineConfig
from reinead.train.segmenter import SegmenterConfig
from reinead.train.sided import SidedConfig
from reinead.train.tour import TourConfig
from reinead.world.cache import CAPACITY
from reinead.world.dynamics import OrbitDynamics, with_geometry
from reinead.world.world import WorldConfig


@dataclass(frozen=True)
class RunConfig:
    """Everything a run's training needs; the presets (`PRESET_FOLDER`) are instances of it.

    Attributes:
        world: the objects, the image size and the patch.
        dynamics: feasible region, action bound, horizon H.
        pretraining_dynamics: the region whose views pretrain the backbone and make the OAPA bank
            (`pretraining`); None: `dynamics`. A further geometry of an evaluation takes its main
            run's (`pipeline.evaluate.further_geometries`), so both tables judge one backbone and
            one bank, trained once.
        backbone, oapa, defender, offline, online: the stages.
        seed: seeds everything not seeded by a stage's own config.
        task: classification, verification or detection (`reinead.tasks.TASKS`).
        cache_capacity: the most built assets, scenes and surroundings the world keeps in each of
            its caches (`world.cache`); it changes no result, so no stage's artefact depends on
            it, and lowering it bounds the memory of a run over a large mesh folder.
    """

    world: WorldConfig = field(default_factory=WorldConfig)
    dynamics: OrbitDynamics = field(default_factory=lambda: with_geometry(OrbitDynamics(), "classification"))
    backbone: BackboneConfig = field(default_factory=BackboneConfig)
    oapa: OAPAConfig = field(default_factory=OAPAConfig)
    defender: DefenderConfig = field(default_factory=DefenderConfig)
    offline: OfflineConfig = field(default_factory=OfflineConfig)
    online: OnlineConfig = field(default_factory=OnlineConfig)
    seed: int = 0
    task: str = "classification"
    cache_capacity: int = CAPACITY
    pretraining_dynamics: OrbitDynamics | None = None

    def __post_init__(self) -> None:
        if self.task not in TASKS:
            raise ConfigError(f"unknown task {self.task!r}; choose from {', '.join(TASKS)}")
        check_at_least(1, cache_capacity=self.cache_capacity)

    @property
    def pretraining(self) -> OrbitDynamics:
        """The dynamics in whose region the backbone and the OAPA bank are made."""
        return self.dynamics if self.pretraining_dynamics is None else self.pretraining_dynamics


PRESET_FOLDER = Path(__file__).parent / "presets"
"""The run presets, one YAML file each (`demo`, `paper`, `full`, `tiny`), every setting that
differs from `RunConfig`'s defaults written beside the reason for it: a user copies one, edits it
and passes it with `--config`."""


@dataclass(frozen=True)
class BaselinesConfig:
    """Training of what the defenders need beyond the run: the segmenter of SAC and PZ on
    Gaussian-noise patches, the segmenter of SAC-dagger and PZ-dagger on EoT patches, DOA's
    fine-tuning, EAD's phase (from the run's offline-phase perception model) and the sided
    variant's online phase (`train.sided`, beyond the paper), and the search of the best fixed
    tour (`train.tour`, a control beyond the paper)."""

    segmenter: SegmenterConfig = field(default_factory=SegmenterConfig)
    segmenter_dagger: SegmenterConfig = field(default_factory=lambda: SegmenterConfig(patches="eot"))
    doa: DOAConfig = field(default_factory=DOAConfig)
    ead: EADConfig = field(default_factory=EADConfig)
    sided: SidedConfig = field(default_factory=SidedConfig)
    tour: TourConfig = field(default_factory=TourConfig)


@functools.cache
def preset(name: str) -> RunConfig:
    """The run preset `name`: its file in `PRESET_FOLDER` on top of `RunConfig`'s defaults."""
    return from_dict(RunConfig, load_preset(PRESET_FOLDER, name, "preset"), "", RunConfig())


C = TypeVar("C", bound=RunConfig)


@dataclass(frozen=True)
class TaskSettings:
    """What a task changes in a run preset, applied before the user's settings.

    Attributes:
        geometry: the task's feasible region and per-step bound (`world.dynamics.GEOMETRIES`).
        overrides: `section.field=value` settings of the run.
    """

    geometry: str = "classification"
    overrides: tuple[str, ...] = ()

    def apply(self, config: C) -> C:
        """The config (a `RunConfig` or one that extends it) in the task's region, with its settings."""
        config = replace(config, dynamics=with_geometry(config.dynamics, self.geometry))
        return apply_overrides(RunConfig, config, list(self.overrides))


TASK_SETTINGS: dict[str, TaskSettings] = {
    "classification": TaskSettings(),
    "verification": TaskSettings("face", ("offline.r_patch=0.4", "online.r_patch=0.4")),
    "detection": TaskSettings("detection", ("offline.r_patch=0.4", "online.r_patch=0.4", "world.ground=true",
                                            "world.distractors=3", "world.patch_fraction=0.25",
                                            "dynamics.initial_spread=[0, 0]")),
}
"""Each task in the paper's region of its hyper-parameter table (`world.dynamics.GEOMETRIES`).
Verification keeps the demo's horizon of 4 where the paper's Rein-EAD takes 16 steps (a budget
cut: `--set dynamics.horizon=16` is the paper's). Both other tasks train on the paper's r_patch of
0.4 (classification's is 0.8, the default). Detection scenes stand in a room among three
distractors, with the paper's 25 % patch on the side the first view sees, every episode starting
at the front view (the view whose box is the answer)."""


def for_task(config: C, task: str) -> C:
    """The config for `task`: its name and its settings (`TASK_SETTINGS`)."""
    return TASK_SETTINGS[task].apply(replace(config, task=task))


def load_run_config(preset_name: str, path: Path | None, assignments: list[str], task: str | None = None
                    ) -> RunConfig:
    """A preset, then the task's settings (`TASK_SETTINGS`, with `task`), then a YAML file's
    sections on top, then `section.field=value` overrides."""
    config = preset(preset_name)
    if task is not None:
        config = for_task(config, task)
    if path is not None:
        config = from_dict(RunConfig, load_yaml(path), str(path), config)
    return apply_overrides(RunConfig, config, assignments)
