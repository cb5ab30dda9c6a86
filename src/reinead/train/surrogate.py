"""The transfer attack's surrogate: a backbone of another seed or architecture, trained here on the
same training instances as the target's (the paper fine-tunes a Swin-Tiny).

The attack itself only attacks the backbone it is handed (`Transfer.surrogate_model`); training
it is training, so it lives here, and `hand_surrogate` gives it to a transfer attack before it
runs. Each surrogate is trained once per world and setting and kept for the process.
"""

from __future__ import annotations

from functools import cache

import torch

from reinead.attacks import Attack
from reinead.attacks.transfer import Transfer
from reinead.defenses.base import Defense
from reinead.models.backbone import Backbone, freeze
from reinead.tasks.base import Task
from reinead.train.backbone import BackboneConfig, train_backbone
from reinead.world.dynamics import OrbitDynamics
from reinead.world.world import World


@cache
def surrogate_backbone(world: World, task: Task, dynamics: OrbitDynamics, config: BackboneConfig,
                       device: torch.device) -> Backbone:
    """A frozen backbone trained on the world's training split with the given config."""
    backbone, _ = train_backbone(world, task, dynamics, config, device=device)
    return freeze(backbone)


def hand_surrogate(attack: Attack, defense: Defense) -> Attack:
    """The attack, a transfer attack holding the surrogate its settings describe, trained on the
    defense's world and task (any other attack as it is)."""
    if isinstance(attack, Transfer):
        config = BackboneConfig(name=attack.surrogate, epochs=attack.surrogate_epochs, seed=attack.surrogate_seed)
        attack.surrogate_model = surrogate_backbone(defense.world, defense.task, defense.dynamics, config,
                                                    defense.backbone.device)
    return attack
