"""The uniform superset policy, the adaptive attack of the paper's appendix C.3.

Threat model: white box on the whole defender (renderer, backbone, transformer, policy).
The policy's dependence on the patch is replaced by a superset: M trajectories whose actions
are uniform over the action bounds, from the evaluation's first views; the patch maximises
the expectation of the loss of the defender's final prediction over them, backpropagated
through the perception model (BPDA for the policy).
"""

from __future__ import annotations

from abc import abstractmethod
from dataclasses import dataclass

import torch

from reinead.attacks.adaptive import AdaptiveClimb
from reinead.attacks.ascent import over_trajectories
from reinead.attacks.base import AttackTarget, register


@dataclass
class UniformSuperset(AdaptiveClimb):
    """An adaptive attack whose objective is averaged over M trajectories of uniform random actions,
    the superset policy (paper: N = 100 steps, alpha 8/255, mu 1, M = 10), under the evaluation
    protocol (`AdaptiveClimb`); a subclass says what each trajectory scores (`trajectory_objective`)."""

    threat = "adaptive"
    drives_the_camera = True
    samples: int = 10

    def draws(self, target):
        return self.samples  # the trajectories are drawn whatever the defender

    def objective(self, target, patches):
        return over_trajectories(target, self.samples,
                                 lambda actions: self.trajectory_objective(target, patches, actions))

    @abstractmethod
    def trajectory_objective(self, target: AttackTarget, patches: torch.Tensor, actions: torch.Tensor
                             ) -> torch.Tensor:
        """B values of the patches along the trajectories of `actions`, for the attack to raise."""


@register
@dataclass
class USP(UniformSuperset):
    """The defender's final loss, averaged over M uniform random trajectories."""

    name = "usp"

    def trajectory_objective(self, target, patches, actions):
        response = target.defense.respond(target.scenes, patches, target.initial_states, actions=actions)
        return target.defense.task.attack_loss(response.outputs[-1], target.labels)
