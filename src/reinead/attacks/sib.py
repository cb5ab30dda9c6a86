"""SIB, the feature-space attack of Zhao et al. 2019 ("Seeing isn't believing"; the paper's
appendix E.4).

Threat model: white box on the backbone. Besides the task loss, the patch pushes the
backbone's features of the view, which are the defender's input tokens, away from those
of the same view without the patch: it maximises

    mu1 * L(y, y_true) + mu2 * ||f(o_patched) - f(o_clean)||^2 / ||f(o_clean)||^2

averaged over M random views around the first view per step (paper: mu1 = mu2 = 0.5). The feature term
is relative so that the two terms stay comparable whatever the backbone's feature scale.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

from reinead.attacks.ascent import SignGradientAttack, over_views
from reinead.attacks.base import register
from reinead.errors import ConfigError


@register
@dataclass
class SIB(SignGradientAttack):
    """Task loss plus feature interference, in expectation over views."""

    name = "sib"
    threat = "white_box"
    steps: int = 500
    alpha: float = 8 / 255
    momentum: float = 1.0
    samples: int = 100
    mu1: float = 0.5
    mu2: float = 0.5

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.mu1 < 0 or self.mu2 < 0 or self.mu1 + self.mu2 == 0:
            raise ConfigError(f"mu1 and mu2 must be non-negative and not both 0, got {self.mu1}, {self.mu2}")

    def objective(self, target, patches):
        defense = target.defense
        backbone = defense.backbone

        def mixed(states):
            features = backbone.forward_features(defense.world.render(target.scenes, states, patches).image)
            with torch.no_grad():
                clean = backbone.forward_features(defense.world.render(target.clean_scenes, states).image)
            interference = (features - clean).pow(2).sum(-1) / clean.pow(2).sum(-1).clamp_min(1e-12)
            loss = defense.task.attack_loss(backbone.forward_head(features), target.labels)
            return self.mu1 * loss + self.mu2 * interference

        return over_views(target, self.samples, mixed)
