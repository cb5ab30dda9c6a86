"""The held-out scenes an evaluation judges every defender on: the same scenes, labels, first
views and targets for all of them, so that their figures compare.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from reinead.defenses.base import Defense
from reinead.tasks.base import Task
from reinead.train.run_config import RunConfig
from reinead.world.world import World


@dataclass(frozen=True)
class HeldOutScenes:
    """The held-out scenes of an evaluation, their labels and fixed first views, the texel mask
    of their patches' shape, and, where the targets depend on the defender (verification pairs
    hold its own reference embeddings and threshold), each defender's targets by name."""

    clean: list
    patched: list
    labels: torch.Tensor
    initial_states: np.ndarray
    mask: torch.Tensor
    targets: torch.Tensor | dict[str, torch.Tensor] | None = None

    def targets_for(self, defense: Defense) -> torch.Tensor:
        """The targets the defender is judged and attacked against: the task's, the same for
        every defender or each its own, else the class labels."""
        if isinstance(self.targets, dict):
            return self.targets[defense.name]
        return self.labels if self.targets is None else self.targets


def held_out_scenes(world: World, dynamics, seed: int, limit: int | None = None, shape: str | None = None,
                    fraction: float | None = None, task: Task | None = None) -> HeldOutScenes:
    """`limit` test scenes spread evenly over the split (all by default; the split is ordered by
    class, so every class keeps its share), patched with the given shape and size (the world's by
    default), their first views drawn with `seed`, and the task's targets where it is given."""
    total = world.num_scenes("test")
    count = total if limit is None else min(limit, total)
    indices = np.linspace(0, total - 1, count).round().astype(int) if count < total else np.arange(total)
    return HeldOutScenes([world.scene("test", int(i), patched=False) for i in indices],
                         [world.scene("test", int(i), shape=shape, fraction=fraction) for i in indices],
                         torch.from_numpy(world.library.labels("test")[indices]),
                         dynamics.initial_states(np.random.default_rng(seed), count), world.patch_mask(shape),
                         None if task is None else task.labels(world, "test")[torch.from_numpy(indices)])


def evaluation_scenes(world: World, config: RunConfig, limit: int | None = None, shape: str | None = None,
                      fraction: float | None = None, task: Task | None = None) -> HeldOutScenes:
    """The run's held-out test scenes and their first views, the same for every evaluation of it,
    with the task's targets when it is given."""
    return held_out_scenes(world, config.dynamics, config.seed + 7, limit, shape, fraction, task)
