"""Random movement: the same horizon as Rein-EAD, random actions, the backbone's views averaged."""

from __future__ import annotations

import numpy as np
import torch

from reinead.defenses.base import Defense, Embodiment, Response, temporarily
from reinead.rollout import observe, uniform_actions


class RandomMovement(Defense):
    """A multi-view ensemble along a random trajectory (actions uniform over the bounds); its
    belief after t steps is the mean of the features of the views seen so far."""

    name = "random_movement"
    stochastic = True
    temperature = 1.0
    """The views' softmax temperature (`Defense.softened`)."""

    def __init__(self, body: Embodiment, horizon: int) -> None:
        super().__init__(body)
        self.horizon = horizon

    def softened(self, temperature):
        return temporarily(self, "temperature", temperature)

    def respond(self, scenes, patches, initial_states, generator=None, actions=None, checkpointing=False,
                follow_camera=False):  # its actions are drawn at random: the patch cannot move the camera
        if actions is None:
            actions = uniform_actions(self.random_source(generator), self.horizon, len(scenes), self.dynamics)
        states = [np.asarray(initial_states, dtype=np.float64)]
        features = []
        for t in range(self.horizon + 1):
            features.append(observe(self.world, self.backbone, scenes, states[-1], patches, checkpointing))
            if t < self.horizon:
                step = actions[t].detach().cpu().numpy().astype(np.float64)
                states.append(self.dynamics.transition(states[-1], step))
        features = torch.stack(features)
        views = self.backbone.forward_head(features) / self.temperature
        fused = torch.stack([self.task.fuse(views[: t + 1]) for t in range(len(views))])
        seen = torch.arange(1, len(features) + 1, device=features.device).view(-1, 1, 1)
        return Response(fused, features.cumsum(0) / seen, actions.to(features.device),
                        torch.as_tensor(np.stack(states), dtype=torch.float32))
