"""Training episodes: scenes of the training split, a share r_patch carrying an OAPA bank patch."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from reinead.tasks.base import Task
from reinead.train.backbone import absent_draws
from reinead.train.oapa import PatchBank
from reinead.world.dynamics import OrbitDynamics
from reinead.world.scene import Scene
from reinead.world.world import World


@dataclass(frozen=True)
class EpisodeBatch:
    """B episodes to roll out: scenes, their patch textures (zeros where clean), first views, labels."""

    scenes: list[Scene]
    patches: torch.Tensor
    initial_states: np.ndarray
    labels: torch.Tensor


def sample_episodes(world: World, task: Task, bank: PatchBank | None, batch: int, r_patch: float,
                    dynamics: OrbitDynamics, rng: np.random.Generator) -> EpisodeBatch:
    """Draw B training scenes uniformly, with the task's targets in their first views; each carries
    a bank patch with probability r_patch, and leaves its target out with the task's
    `absent_share` (a detector's negatives, never patched)."""
    indices = rng.integers(world.num_scenes("train"), size=batch)
    patched = rng.random(batch) < r_patch if bank is not None else np.zeros(batch, bool)
    size = world.config.patch_texture_size
    patches = torch.zeros(batch, 3, size, size)
    for i in np.flatnonzero(patched):
        patches[i] = bank.patch_for(int(indices[i]), rng)
    initial_states = dynamics.initial_states(rng, batch)
    present = absent_draws(rng, batch, task.absent_share)
    patched &= present
    patches[torch.from_numpy(~present)] = 0.0
    scenes = [world.scene("train", int(index), patched=bool(flag), present=bool(here))
              for index, flag, here in zip(indices, patched, present, strict=True)]
    labels = task.view_labels(world, "train", indices, initial_states, present)
    return EpisodeBatch(scenes, patches, initial_states, labels)
