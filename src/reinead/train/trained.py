"""A trained run as the defenders use it: the artefacts of the training stages (`Trained`) and of the
baselines' training (`Baselines`), what the defenders are made of (`defense_parts`), and a
finished run read back from its checkpoints without training (`load_trained`).

Reading a run is kept apart from making one (`train.stages`, `train.baselines`), so that the
evaluation (`reinead.eval`), which judges trained defenders and trains nothing, imports this
module alone of the training floor's machinery.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import torch
from torch import nn

from reinead.config import from_dict
from reinead.defenses.base import Embodiment
from reinead.defenses.parts import DefenseParts
from reinead.errors import ConfigError
from reinead.io import load_checkpoint, load_state
from reinead.models.backbone import Backbone, freeze
from reinead.models.defender import ActiveDefender
from reinead.tasks import Task, create_task
from reinead.train.backbone import build_backbone
from reinead.train.oapa import PatchBank
from reinead.train.run_config import RunConfig
from reinead.world.world import World


@dataclass
class Trained:
    """The artefacts of the training stages and the seconds and peak MiB each stage took to train
    (also when it was loaded from its checkpoint; NaN for checkpoints older than that record); the
    bank, the offline phase's defender weights (what EAD and the sided variant train on from,
    `train.ead`, `train.sided`) and the random streams the online phase started from (numpy's,
    then torch's: the sided variant's online phase starts from them too) are None when a run is
    loaded for evaluation only."""

    world: World
    task: Task
    backbone: Backbone
    bank: PatchBank | None
    defender: ActiveDefender
    backbone_metrics: dict
    seconds: dict[str, float]
    offline_state: dict | None = None
    peak_mib: dict[str, float] = field(default_factory=dict)
    offline_streams: tuple[dict, torch.Tensor] | None = None


def defense_parts(trained: Trained, config: RunConfig, **baselines: object) -> DefenseParts:
    """What the defenders of a trained run are made of (`defenses.registry`), with the models
    trained beside the run when they were (`Baselines.models`: the segmenters, DOA's backbone,
    EAD's and the sided variant's defenders)."""
    return DefenseParts(Embodiment(trained.world, trained.backbone, trained.task, config.dynamics), trained.defender,
                        **baselines)


def build_defender(world: World, backbone, config: RunConfig, num_outputs: int) -> ActiveDefender:
    """An untrained defender of the run's config on the backbone's features (the "views" fusion
    reads the backbone's own class logits, so it is classification's alone)."""
    dynamics = config.dynamics
    view_head = None
    if config.defender.fusion == "views":
        if config.task != "classification":
            raise ConfigError(f"defender.fusion views averages the backbone's class probabilities: classification "
                              f"only, not {config.task}")
        view_head = backbone.classifier()
    return ActiveDefender(backbone.num_features, num_outputs, dynamics.max_step, tuple(dynamics.low),
                          tuple(dynamics.high), config.defender, view_head)


@dataclass
class Baselines:
    """The trained baselines' models, by the `DefenseParts` field each fills (those the evaluated
    defenders need), and each one's metrics, training seconds and peak MiB, by its training stage."""

    models: dict[str, nn.Module]
    metrics: dict[str, dict]
    seconds: dict[str, float]
    peak_mib: dict[str, float]


def restore_backbone(saved: dict, config: RunConfig, world: World, device: str) -> tuple[Task, Backbone, dict]:
    """The task, the frozen backbone as the defenders use it (`Task.bind`) and the backbone's
    metrics, from the backbone checkpoint's state."""
    pretraining = create_task(config.task, world)
    backbone = build_backbone(config.backbone, pretraining.num_outputs).to(device)
    backbone.load_state_dict(saved["state"])
    task, backbone = pretraining.bind(freeze(backbone), world)
    return task, backbone, saved["metrics"]


def perception_backbone(config: RunConfig, world: World) -> Backbone:
    """An untrained backbone of the run's architecture in the form the defenders use (`Task.bind`),
    to load a fine-tuned copy's weights into (DOA)."""
    pretraining = create_task(config.task, world)
    return pretraining.bind(build_backbone(config.backbone, pretraining.num_outputs), world)[1]


def load_trained(path: Path, device: str = "cpu") -> tuple[Trained, RunConfig]:
    """A trained run from its folder, its checkpoints folder or its defender checkpoint file,
    with the config it was trained with; nothing is trained, a missing stage is an error."""
    folder = path / "checkpoints" if (path / "checkpoints").is_dir() else path
    file = folder / "defender_online.pt" if folder.is_dir() else folder
    if not file.is_file():
        raise ConfigError(f"no defender checkpoint at {path}: give a run folder (reinead train --out, "
                          "reinead demo --out) or its checkpoints/defender_online.pt")
    saved = load_checkpoint(file, "defender checkpoint", ("config", "state"))
    config = from_dict(RunConfig, saved["config"], str(file))
    backbone_file = file.parent / "backbone.pt"
    if not backbone_file.is_file():
        raise ConfigError(f"{file} needs the backbone checkpoint beside it, {backbone_file}, which is missing")
    world = World(config.world, config.cache_capacity)
    task, backbone, metrics = restore_backbone(load_checkpoint(backbone_file, "backbone checkpoint", ("state",)),
                                               config, world, device)
    defender = build_defender(world, backbone, config, task.num_outputs).to(device)
    load_state(defender, saved["state"], file, "defender checkpoint")
    return Trained(world, task, backbone, None, defender.eval(), metrics, {}), config
