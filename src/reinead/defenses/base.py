"""The interface every defender answers, so attacks and evaluation never special-case one.

`predict` returns the task outputs after each step of an episode (one row for a
single-view defender): the last row is the defender's answer. It is differentiable with
respect to the patch textures, which is what white-box and adaptive attacks need, and it
takes the actions to follow when an attack draws them (the uniform superset policy).
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Sequence

import numpy as np
import torch

from reinead.env import OrbitDynamics
from reinead.models.backbone import Backbone
from reinead.tasks.base import Task
from reinead.world.scene import Scene
from reinead.world.world import World


class Defense(ABC):
    """A defended perception system in the world.

    Attributes:
        name: the name the report uses.
        horizon: actions per episode (0 for a single view).
        stochastic: its answer depends on random draws (report mean and std over seeds).
    """

    name: str
    horizon: int
    stochastic: bool = False

    def __init__(self, world: World, backbone: Backbone, task: Task, dynamics: OrbitDynamics) -> None:
        self.world, self.backbone, self.task, self.dynamics = world, backbone, task, dynamics

    @abstractmethod
    def predict(self, scenes: Sequence[Scene], patches: torch.Tensor | None, initial_states: np.ndarray,
                generator: torch.Generator | None = None, actions: torch.Tensor | None = None) -> torch.Tensor:
        """(horizon + 1) x B x K outputs after each step; `actions` (horizon x B x 2) overrides the policy."""


class Undefended(Defense):
    """The backbone on the first view s_0, the passive baseline every defense is compared to."""

    name = "undefended"
    horizon = 0

    def predict(self, scenes, patches, initial_states, generator=None, actions=None) -> torch.Tensor:
        return self.backbone(self.world.render(scenes, initial_states, patches).image)[None]
