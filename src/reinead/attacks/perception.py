"""The adaptive attack on the perception sub-module (paper appendix C.3, after Sabour et al. 2016).

Threat model: white box on the whole defender. Instead of the task loss, the patch corrupts
what the defender believes: it maximises the squared Euclidean distance between the belief
b_H after the last step with the patch and the benign belief b_H^+ of the same trajectory
without it, in expectation over M trajectories of uniform random actions (the superset
policy of USP). The belief is the transformer's output for Rein-EAD and the backbone's
features (averaged over the views so far) for passive models.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

from reinead.attacks.base import register
from reinead.attacks.usp import UniformSuperset


@register
@dataclass
class Perception(UniformSuperset):
    """||b_H - b_H^+||^2 averaged over M uniform random trajectories."""

    name = "perception"

    def trajectory_objective(self, target, patches, actions):
        defense = target.defense
        attacked = defense.respond(target.scenes, patches, target.initial_states, actions=actions).beliefs[-1]
        with torch.no_grad():
            benign = defense.respond(target.clean_scenes, None, target.initial_states, actions=actions).beliefs[-1]
        return (attacked - benign).pow(2).sum(-1)
