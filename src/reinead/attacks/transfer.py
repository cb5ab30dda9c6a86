"""Transfer attacks: patches made against a surrogate backbone, then faced by the target.

Threat model: the attacker has no access to the target at all, only to training data like
its own: it trains a surrogate backbone of another seed or architecture here, on the same
training instances, and attacks it with MIM (first view) or EoT (random feasible views)
(paper: a fine-tuned Swin-Tiny surrogate and MeshAdv with the white-box settings). The
surrogate is trained once per world and setting and kept for the process.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cache

import torch

from reinead.attacks.ascent import SignGradientAttack, backbone_loss, over_views
from reinead.attacks.base import AttackTarget, register
from reinead.errors import ConfigError
from reinead.models.backbone import Backbone, freeze
from reinead.tasks.base import Task
from reinead.train.backbone import BackboneConfig, train_backbone
from reinead.world.dynamics import OrbitDynamics
from reinead.world.world import World

METHODS = ("mim", "eot")


@cache
def surrogate_backbone(world: World, task: Task, dynamics: OrbitDynamics, config: BackboneConfig,
                       device: torch.device) -> Backbone:
    """A frozen backbone trained on the world's training split with the given config."""
    backbone, _ = train_backbone(world, task, dynamics, config, device=device)
    return freeze(backbone)


@register
@dataclass
class Transfer(SignGradientAttack):
    """MIM or EoT against a surrogate backbone trained here with another seed or architecture."""

    name = "transfer"
    threat = "transfer"
    method: str = "eot"
    steps: int = 100
    alpha: float = 8 / 255
    momentum: float = 1.0
    samples: int = 128
    surrogate: str = "small_cnn"
    surrogate_seed: int = 1
    surrogate_epochs: int = 6

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.method not in METHODS:
            raise ConfigError(f"transfer method must be one of {METHODS}, got {self.method!r}")
        if self.surrogate_epochs < 1:
            raise ConfigError(f"surrogate_epochs must be at least 1, got {self.surrogate_epochs}")

    def surrogate_for(self, target: AttackTarget) -> Backbone:
        defense = target.defense
        config = BackboneConfig(name=self.surrogate, epochs=self.surrogate_epochs, seed=self.surrogate_seed)
        return surrogate_backbone(defense.world, defense.task, defense.dynamics, config, defense.backbone.device)

    def objective(self, target, patches):
        surrogate = self.surrogate_for(target)
        if self.method == "mim":
            return backbone_loss(target, patches, target.initial_states, surrogate)
        return over_views(target, self.samples, lambda states: backbone_loss(target, patches, states, surrogate))
