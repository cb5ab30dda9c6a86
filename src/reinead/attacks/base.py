"""What every attack shares: the target it may query, its result, its cost, the registry.

An attack optimises one patch texture per scene on the 3-D object, through the renderer,
so the patch is the same from every view; it keeps the texture in [0, 1] and inside the
shape's texel mask, and reports what it cost.
"""

from __future__ import annotations

import time
import tracemalloc
from abc import ABC, abstractmethod
from collections.abc import Sequence
from dataclasses import dataclass, fields
from typing import NamedTuple

import numpy as np
import torch

from reinead.defenses.base import Defense
from reinead.errors import ConfigError
from reinead.world.scene import Scene


@dataclass
class AttackTarget:
    """A defender on a set of scenes: everything an attack may query.

    Attributes:
        defense: the defended system; white-box attacks on the backbone use `defense.backbone`,
            adaptive attacks backpropagate through `defense.predict`.
        scenes: B scenes carrying patches.
        labels: B true labels.
        initial_states: B x 2 first views (yaw, pitch) of the evaluation episodes.
        mask: 1 x h x w texels of the patch texture the shape shows.
        generator: the random source of sampled views and trajectories.
    """

    defense: Defense
    scenes: Sequence[Scene]
    labels: torch.Tensor
    initial_states: np.ndarray
    mask: torch.Tensor
    generator: torch.Generator


@dataclass(frozen=True)
class AttackCost:
    """What an attack spent: gradient iterations, model queries, wall time, peak Python memory."""

    iterations: int
    queries: int
    seconds: float
    peak_memory_mb: float


class Optimised(NamedTuple):
    """What `Attack.optimise` returns: patches, final objective per scene, the mean objective
    before each iteration and after the last (to judge convergence), iterations and queries."""

    patches: torch.Tensor
    objective: torch.Tensor
    history: list[float]
    iterations: int
    queries: int


@dataclass(frozen=True)
class AttackResult:
    """B x 3 x h x w patch textures in [0, 1], the final objective per scene, the mean objective
    along the iterations, and the cost."""

    patches: torch.Tensor
    objective: torch.Tensor
    history: list[float]
    cost: AttackCost


class Attack(ABC):
    """One attack; a dataclass of its parameters, validated at construction."""

    name: str

    @abstractmethod
    def optimise(self, target: AttackTarget, patches: torch.Tensor) -> Optimised:
        """Improve the patches."""

    def run(self, target: AttackTarget, size: int = 32) -> AttackResult:
        """Attack from uniform-noise patches of `size` x `size` texels."""
        start = time.perf_counter()
        tracemalloc.start()
        init = torch.rand(len(target.scenes), 3, size, size, generator=target.generator)
        done = self.optimise(target, init)
        _, peak = tracemalloc.get_traced_memory()
        tracemalloc.stop()
        cost = AttackCost(done.iterations, done.queries, time.perf_counter() - start, peak / 2**20)
        return AttackResult(done.patches.detach(), done.objective.detach(), done.history, cost)


ATTACKS: dict[str, type[Attack]] = {}


def register(cls: type[Attack]) -> type[Attack]:
    """Class decorator: file the attack under its `name`."""
    ATTACKS[cls.name] = cls
    return cls


def create_attack(name: str, **params: object) -> Attack:
    """Build a registered attack; unknown names and parameters are refused clearly."""
    if name not in ATTACKS:
        raise ConfigError(f"unknown attack {name!r}; choose from {', '.join(sorted(ATTACKS))}")
    cls = ATTACKS[name]
    known = {field.name for field in fields(cls)}
    unknown = sorted(set(params) - known)
    if unknown:
        raise ConfigError(f"attack {name} has no parameter {', '.join(unknown)}; it takes {', '.join(sorted(known))}")
    return cls(**params)
