"""The adaptive attack on the whole pipeline along its true trajectory (paper appendix C.3).

Threat model: white box on the whole defender. The patch maximises the loss of the
defender's final prediction along the trajectory its own policy takes, backpropagating
through every observation, the backbone and the transformer's whole history. Storing that
graph grows with the horizon (the paper: 4 steps took about 90 GB), so each observation is
recomputed during the backward pass instead (gradient checkpointing, Chen et al. 2016).

In its first form (`full_pipeline`) the camera's movement is a constant of the objective: the
gradient does not follow the patch's effect on where the policy moves the camera next; it
follows everything else, including the defender's reading of each observation.
`full_pipeline_camera` (`follow_camera`) follows that too: the camera moves in torch and the
renders are differentiable in its state inside triangles (`world.follow`), as the paper's
overall attack differentiates through a differentiable renderer.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

from reinead.attacks.adaptive import AdaptiveClimb
from reinead.attacks.base import AttackTarget, register


@register
@dataclass
class FullPipeline(AdaptiveClimb):
    """The final loss along the defender's own trajectory, with gradient checkpointing; averaged
    over K episodes of the defender's own draws (`samples`) when it draws its trajectory at random,
    under the evaluation protocol (`AdaptiveClimb`)."""

    name = "full_pipeline"
    threat = "adaptive"
    checkpointing: bool = True
    follow_camera: bool = False

    def objective(self, target, patches):
        return self.over_draws(target, patches, self.episode)

    def episode(self, target: AttackTarget, patches: torch.Tensor) -> torch.Tensor:
        """B final losses along one episode of the defender's own trajectory."""
        response = target.defense.respond(target.scenes, patches, target.initial_states, target.generator,
                                          checkpointing=self.checkpointing, follow_camera=self.follow_camera)
        return target.defense.task.attack_loss(response.outputs[-1], target.labels)


@register
@dataclass
class FullPipelineCamera(FullPipeline):
    """`FullPipeline` through the camera's movement too: the patch is optimised for the trajectory
    it causes."""

    name = "full_pipeline_camera"
    follow_camera: bool = True
