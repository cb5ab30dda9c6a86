"""Transfer attacks: patches made against a surrogate backbone, then faced by the target.

Threat model: the attacker has no access to the target at all, only to training data like
its own: a surrogate backbone of another seed or architecture, trained on the same training
instances, is attacked with MIM (first view) or EoT (random feasible views) (paper: a fine-tuned
Swin-Tiny surrogate and MeshAdv with the white-box settings). The attack is handed its surrogate
(`train.surrogate.hand_surrogate` trains the one its settings describe).
"""

from __future__ import annotations

from dataclasses import dataclass, field

from reinead.attacks.ascent import SignGradientAttack, backbone_loss, over_views
from reinead.attacks.base import register
from reinead.errors import ConfigError
from reinead.models.backbone import Backbone

METHODS = ("mim", "eot")


@register
@dataclass
class Transfer(SignGradientAttack):
    """MIM or EoT against a surrogate backbone of another seed or architecture: `surrogate`,
    `surrogate_seed` and `surrogate_epochs` describe it, `surrogate_model` is the trained one."""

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
    surrogate_model: Backbone | None = field(default=None, init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.method not in METHODS:
            raise ConfigError(f"transfer method must be one of {METHODS}, got {self.method!r}")
        if self.surrogate_epochs < 1:
            raise ConfigError(f"surrogate_epochs must be at least 1, got {self.surrogate_epochs}")

    def objective(self, target, patches):
        surrogate = self.surrogate_model
        if surrogate is None:
            raise ConfigError("the transfer attack has no surrogate backbone: hand it one "
                              "(train.surrogate.hand_surrogate trains the one its settings describe)")
        if self.method == "mim":
            return backbone_loss(target, patches, target.initial_states, surrogate)
        return over_views(target, self.samples, lambda states: backbone_loss(target, patches, states, surrogate))
