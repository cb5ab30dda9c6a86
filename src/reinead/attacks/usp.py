"""The uniform superset policy, the adaptive attack of the paper's appendix C.3.

Threat model: white box on the whole defender (renderer, backbone, transformer, policy).
The policy's dependence on the patch is replaced by a superset: M trajectories whose actions
are uniform over the action bounds, from the evaluation's first views; the patch maximises
the expectation of the loss of the defender's final prediction over them, backpropagated
through the perception model (BPDA for the policy).
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

from reinead.attacks.ascent import SignGradientAttack, over_trajectories
from reinead.attacks.base import register


@register
@dataclass
class USP(SignGradientAttack):
    """The defender's final loss, averaged over M uniform random trajectories."""

    name = "usp"
    threat = "adaptive"
    drives_the_camera = True
    steps: int = 100
    alpha: float = 8 / 255
    momentum: float = 1.0
    samples: int = 10

    def objective(self, target, patches):
        defense = target.defense

        def loss(actions: torch.Tensor) -> torch.Tensor:
            response = defense.respond(target.scenes, patches, target.initial_states, actions=actions)
            return defense.task.attack_loss(response.outputs[-1], target.labels)

        return over_trajectories(target, self.samples, loss)
