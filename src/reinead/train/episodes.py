"""Training episodes: scenes of the training split, a share r_patch carrying an OAPA bank patch."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from reinead.env import OrbitDynamics
from reinead.tasks.base import Task
from reinead.train.oapa import PatchBank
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
    """Draw B training scenes uniformly, with the task's targets; each carries a bank patch with
    probability r_patch."""
    indices = rng.integers(world.num_scenes("train"), size=batch)
    patched = rng.random(batch) < r_patch if bank is not None else np.zeros(batch, bool)
    size = world.config.patch_texture_size
    patches = torch.zeros(batch, 3, size, size)
    for i in np.flatnonzero(patched):
        patches[i] = bank.patch_for(int(indices[i]), rng)
    scenes = [world.scene("train", int(index), patched=bool(flag))
              for index, flag in zip(indices, patched, strict=True)]
    labels = task.labels(world, "train")[torch.from_numpy(indices)]
    return EpisodeBatch(scenes, patches, dynamics.initial_states(rng, batch), labels)
