"""Random movement: the same horizon as Rein-EAD, random actions, the backbone's views averaged."""

from __future__ import annotations

import numpy as np
import torch

from reinead.defenses.base import Defense
from reinead.rollout import uniform_actions


class RandomMovement(Defense):
    """A multi-view ensemble along a random trajectory (actions uniform over the bounds)."""

    name = "random_movement"
    stochastic = True

    def __init__(self, world, backbone, task, dynamics, horizon: int) -> None:
        super().__init__(world, backbone, task, dynamics)
        self.horizon = horizon

    def predict(self, scenes, patches, initial_states, generator=None, actions=None) -> torch.Tensor:
        if actions is None:
            actions = uniform_actions(generator, self.horizon, len(scenes), self.dynamics)
        states = np.asarray(initial_states, dtype=np.float64)
        views, fused = [], []
        for t in range(self.horizon + 1):
            views.append(self.backbone(self.world.render(scenes, states, patches).image))
            fused.append(self.task.fuse(torch.stack(views)))
            if t < self.horizon:
                states = self.dynamics.transition(states, actions[t].detach().cpu().numpy().astype(np.float64))
        return torch.stack(fused)
