"""EoT over views (Athalye et al. 2018; the MeshAdv form of the paper's appendix D.3).

Threat model: white box on the backbone; the attacker knows the first view and the action
range of the camera but not the defender's trajectory, so it maximises the backbone's loss in
expectation over M views drawn across the action range around the first view at every step
(`AttackTarget.views`; paper: N = 100,
alpha = 8/255, M = 128 for classification).
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

from reinead.attacks.ascent import SignGradientAttack, backbone_loss, over_views
from reinead.attacks.base import Attack, AttackTarget, Optimised, register


def expected_loss(target: AttackTarget, patches: torch.Tensor, samples: int) -> torch.Tensor:
    """B backbone losses averaged over `samples` random views within one action of the first."""
    return over_views(target, samples, lambda states: backbone_loss(target, patches, states))


@register
@dataclass
class EoT(SignGradientAttack):
    """The backbone's loss averaged over M random views within one action of the first, per step."""

    name = "eot"
    threat = "white_box"
    steps: int = 100
    alpha: float = 8 / 255
    momentum: float = 1.0
    samples: int = 128

    def objective(self, target, patches):
        return expected_loss(target, patches, self.samples)


class ParametrisedEoT(Attack):
    """What the attacks that search a parametrised space of patches by Adam (`adam_ascent`) share:
    EoT's objective over M random views, and the record of a search of `steps` steps. Subclasses
    (dataclasses) have the fields `steps` and `samples`."""

    steps: int
    samples: int

    def objective(self, target, patches):
        return expected_loss(target, patches, self.samples)

    def finish(self, target: AttackTarget, patches: torch.Tensor, history: list[float]) -> Optimised:
        """The final patches' objective and the search's record: one more evaluation after the last step."""
        with torch.no_grad():
            final = self.objective(target, patches)
        return Optimised(patches, final, [*history, final.mean().item()], self.steps, (self.steps + 1) * self.samples)
