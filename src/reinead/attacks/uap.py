"""UAP, one universal adversarial patch for every scene of the set (Moosavi-Dezfooli et al. 2017,
in the patch form of the paper's appendices D.3 and E.4).

Threat model: white box on the backbone, like EoT, but the attacker gets a single texture
that it prints on every object of the set: it maximises the backbone's loss averaged over
the scenes and over M random feasible views per step (paper, detection: N = 500,
alpha = 8/255). Every scene's returned patch is that one texture.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

from reinead.attacks.ascent import SignGradientAttack, sign_gradient_ascent
from reinead.attacks.base import Optimised, register
from reinead.attacks.eot import expected_loss


@register
@dataclass
class UAP(SignGradientAttack):
    """EoT's objective with one texture shared by all scenes."""

    name = "uap"
    threat = "white_box"
    steps: int = 500
    alpha: float = 8 / 255
    momentum: float = 1.0
    samples: int = 100

    def objective(self, target, patches):
        return expected_loss(target, patches, self.samples)

    def optimise(self, target, patches):
        count = len(target.scenes)

        def shared(universal):
            return self.objective(target, universal.expand(count, -1, -1, -1)).mean()[None]

        climb = sign_gradient_ascent(shared, patches[:1], target.mask, self.steps, self.alpha, self.momentum,
                                     f"{self.name} steps")
        universal, history = climb.best, climb.history
        patches = torch.where(target.mask.bool(), universal, patches)  # the unseen texels stay as they were
        final = self.objective(target, patches).detach()
        return Optimised(patches, final, history, self.steps, (self.steps + 2) * self.samples)
