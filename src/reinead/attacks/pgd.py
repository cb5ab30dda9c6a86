"""PGD and its one-step and momentum variants, white box on the backbone in the first view.

Threat model: the attacker knows the backbone's weights and the first view s_0 of each
episode, and nothing of the defender that moves; the patch is unbounded inside [0, 1].
FGSM (Goodfellow et al. 2015) is OAPA's ablation, PGD (Madry et al. 2018) makes OAPA's
patch bank (alpha = 8/255, N = 30), MIM (Dong et al. 2018; mu = 1, N = 100) is the paper's
single-view white-box attack.
"""

from __future__ import annotations

from dataclasses import dataclass

from reinead.attacks.ascent import SignGradientAttack, backbone_loss
from reinead.attacks.base import register


@register
@dataclass
class PGD(SignGradientAttack):
    """PGD on the backbone in the first view."""

    name = "pgd"
    threat = "white_box"
    steps: int = 30
    alpha: float = 8 / 255
    momentum: float = 0.0
    samples: int = 1

    def objective(self, target, patches):
        return backbone_loss(target, patches, target.initial_states)


@register
@dataclass
class FGSM(PGD):
    """FGSM: one step of size alpha from the random start."""

    name = "fgsm"
    steps: int = 1
    alpha: float = 1.0


@register
@dataclass
class MIM(PGD):
    """MIM: PGD with momentum mu = 1."""

    name = "mim"
    steps: int = 100
    momentum: float = 1.0
