"""The configuration of a run: every stage's settings in one typed value, its presets, and what
each task changes in them.

`RunConfig` is what `reinead demo` and `reinead train` read (a preset, `presets/NAME.yaml`, then the
task's settings, then a YAML file, then `--set`); the training stages (`train.stages`) and the demo's evaluation
(`eval.demo`) take it.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, field, replace
from pathlib import Path

from reinead.attacks import check_attacks
from reinead.config import apply_overrides, from_dict, load_preset, load_yaml
from reinead.errors import ConfigError, check_at_least
from reinead.models.defender import DefenderConfig
from reinead.tasks import TASKS
from reinead.train.backbone import BackboneConfig
from reinead.train.oapa import OAPAConfig
from reinead.train.offline import OfflineConfig
from reinead.train.online import OnlineConfig
from reinead.world.cache import CAPACITY
from reinead.world.dynamics import OrbitDynamics, with_geometry
from reinead.world.patch import check_fraction
from reinead.world.world import WorldConfig


@dataclass(frozen=True)
class RunConfig:
    """Everything a run needs; the presets below are instances of it.

    Attributes:
        world: the objects, the image size and the patch.
        dynamics: feasible region, action bound, horizon H.
        backbone, oapa, defender, offline, online: the stages.
        attacks: registry name -> parameters, for the evaluation.
        test_limit: evaluate on N test scenes spread over the classes (None: all).
        block_fractions: patch sizes of the report's further blocks, each the same defenders
            and attacks on held-out scenes wearing a patch of that share of the front-view box
            (the first block wears `world.patch_fraction`).
        block_limit: held-out scenes of each further block, spread over the classes (None:
            test_limit's). Blocks are the demo's report; `reinead evaluate` has its patch-size
            sweep instead.
        further_geometries: names of `world.dynamics.GEOMETRIES` that the demo also trains and evaluates in
            (each a whole run of its own, in the sub-folder of its name, with its own table).
        seed: seeds everything not seeded by a stage's own config.
        task: classification, verification or detection (`reinead.tasks.TASKS`).
        cache_capacity: the most built assets, scenes and surroundings the world keeps in each of
            its caches (`world.cache`); it changes no result, so no stage's artefact depends on
            it, and lowering it bounds the memory of a run over a large mesh folder.
    """

    world: WorldConfig = field(default_factory=lambda: WorldConfig(patch_fraction=0.4))
    dynamics: OrbitDynamics = field(default_factory=lambda: with_geometry(OrbitDynamics(horizon=4), "classification"))
    backbone: BackboneConfig = field(default_factory=BackboneConfig)
    oapa: OAPAConfig = field(default_factory=OAPAConfig)
    defender: DefenderConfig = field(default_factory=DefenderConfig)
    offline: OfflineConfig = field(default_factory=OfflineConfig)
    online: OnlineConfig = field(default_factory=OnlineConfig)
    attacks: dict = field(default_factory=lambda: {"mim": {"steps": 50}, "eot": {"steps": 50, "samples": 4},
                                                   "usp": {"steps": 50, "samples": 2}})
    test_limit: int | None = None
    block_fractions: tuple[float, ...] = ()
    block_limit: int | None = None
    further_geometries: tuple[str, ...] = ()
    seed: int = 0
    task: str = "classification"
    cache_capacity: int = CAPACITY

    def __post_init__(self) -> None:
        if self.task not in TASKS:
            raise ConfigError(f"unknown task {self.task!r}; choose from {', '.join(TASKS)}")
        for fraction in self.block_fractions:
            check_fraction(fraction)
        for name in self.further_geometries:
            with_geometry(self.dynamics, name)
        check_attacks(self.attacks)
        check_at_least(1, cache_capacity=self.cache_capacity,
                       **{k: v for k, v in (("test_limit", self.test_limit), ("block_limit", self.block_limit))
                          if v is not None})


PRESET_FOLDER = Path(__file__).parent / "presets"
"""The run presets, one YAML file each (`demo`, `paper`, `full`, `tiny`), every setting that
differs from `RunConfig`'s defaults written beside the reason for it: a user copies one, edits it
and passes it with `--config`."""


@functools.cache
def preset(name: str) -> RunConfig:
    """The run preset `name`: its file in `PRESET_FOLDER` on top of `RunConfig`'s defaults."""
    return from_dict(RunConfig, load_preset(PRESET_FOLDER, name, "preset"), "", RunConfig())


@dataclass(frozen=True)
class TaskSettings:
    """What a task changes in a preset, applied before the user's settings.

    Attributes:
        geometry: the task's feasible region and per-step bound (`world.dynamics.GEOMETRIES`).
        overrides: `section.field=value` settings of the run.
        attacks: the attacks of the task's tables (None: the preset's); one the preset does not
            budget gets the preset's EoT budget.
    """

    geometry: str = "classification"
    overrides: tuple[str, ...] = ()
    attacks: tuple[str, ...] | None = None

    def budgets(self, attacks: dict[str, dict]) -> dict[str, dict]:
        """The task's attacks with the budgets of `attacks` (all of them when the task names none)."""
        if self.attacks is None:
            return attacks
        return {name: dict(attacks.get(name, attacks["eot"])) for name in self.attacks}

    def apply(self, config: RunConfig) -> RunConfig:
        config = replace(config, dynamics=with_geometry(config.dynamics, self.geometry))
        config = apply_overrides(RunConfig, config, list(self.overrides))
        return replace(config, attacks=self.budgets(config.attacks))


TASK_SETTINGS: dict[str, TaskSettings] = {
    "classification": TaskSettings(),
    "verification": TaskSettings("face", ("further_geometries=[]", "offline.r_patch=0.4", "online.r_patch=0.4",
                                          "test_limit=120")),
    "detection": TaskSettings("detection", ("further_geometries=[]", "offline.r_patch=0.4", "online.r_patch=0.4",
                                            "world.ground=true", "world.distractors=3",
                                            "world.patch_fraction=0.25", "dynamics.initial_spread=[0, 0]",
                                            "test_limit=60"),
                              ("eot", "uap", "sib", "advcat", "usp")),
}
"""Each task in the paper's region of its hyper-parameter table (`world.dynamics.GEOMETRIES`). Verification
and detection have one setting, and verification judges 120 held-out identities, so their demos
keep to their time; verification keeps the demo's horizon of 4 where the paper's Rein-EAD takes 16
steps (a budget cut: `--set dynamics.horizon=16` is the paper's). Both train on the paper's r_patch
of 0.4 (classification's is 0.8, the default). Detection scenes stand in a room among three distractors,
with the paper's 25 % patch on the side the first view sees, every episode starting at the front
view (the view whose box is the answer), and the hiding attacks of tables 5 and 6.
The room makes every render about 4.5 times dearer, so the demo judges 60 held-out scenes: all 120
of the twelve-class world took 24 minutes on 2 cores."""


def load_run_config(preset_name: str, path: Path | None, assignments: list[str], task: str | None = None
                    ) -> RunConfig:
    """A preset, then the task's settings (`TASK_SETTINGS`, with `task`), then a YAML file's
    sections on top, then `section.field=value` overrides."""
    config = preset(preset_name)
    if task is not None:
        config = TASK_SETTINGS[task].apply(replace(config, task=task))
    if path is not None:
        config = from_dict(RunConfig, load_yaml(path), str(path), config)
    return apply_overrides(RunConfig, config, assignments)
