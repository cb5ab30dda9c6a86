"""What every attack shares: the target it may query, its result, its cost, the registry.

An attack optimises one patch texture per scene on the 3-D object, through the renderer,
so the patch is the same from every view; it keeps the texture in [0, 1] and inside the
shape's texel mask, and reports what it cost. Its `threat` says what it may use:

- "white_box": gradients of the backbone alone (adversary-agnostic: one patch per scene
  serves every defender, as in the paper's tables);
- "transfer": gradients of a surrogate model only, never of the target;
- "query": the defended system's outputs only, within a counted query budget;
- "adaptive": gradients of the whole defended system, run against each defender.
"""

from __future__ import annotations

import time
from abc import ABC, abstractmethod
from collections.abc import Sequence
from dataclasses import dataclass, replace
from functools import cached_property
from typing import NamedTuple

import numpy as np
import torch

from reinead import streams
from reinead.config import from_params
from reinead.defenses.base import Defense
from reinead.errors import ConfigError
from reinead.memory import PeakMemory
from reinead.world.scene import Scene

THREATS = ("white_box", "transfer", "query", "adaptive")


@dataclass
class AttackTarget:
    """A defender on a set of scenes: everything an attack may query.

    Attributes:
        defense: the defended system; white-box attacks use `defense.backbone`, adaptive
            attacks backpropagate through `defense.respond`, query attacks read its outputs.
        scenes: B scenes carrying patches (their shape and size are the attack's).
        labels: B true labels.
        initial_states: B x 2 first views (yaw, pitch) of the evaluation episodes.
        mask: 1 x h x w texels of the patch texture the shape shows.
        generator: the random source of sampled views and trajectories (the "attack" stream).
        seed: the run's seed, from which the attack's other streams spawn (`stream`).
    """

    defense: Defense
    scenes: Sequence[Scene]
    labels: torch.Tensor
    initial_states: np.ndarray
    mask: torch.Tensor
    generator: torch.Generator
    seed: int = 0

    def stream(self, name: str) -> torch.Generator:
        """A fresh generator of the run's stream `name` ("restarts", "selection": `reinead.streams`);
        each call starts the stream anew, so two calls draw the same numbers."""
        return streams.generator(self.seed, name)

    def stacked(self, copies: int) -> AttackTarget:
        """The same target `copies` times over as one batch of copies x B episodes (copy-major):
        K draws of a defender rendered together (`AdaptiveClimb.batch_draws`)."""
        return replace(self, scenes=list(self.scenes) * copies,
                       labels=self.labels.repeat(copies, *[1] * (self.labels.dim() - 1)),
                       initial_states=np.tile(self.initial_states, (copies, 1)))

    @cached_property
    def clean_scenes(self) -> list[Scene]:
        """The same objects without the patch: the benign views of feature and belief attacks."""
        return [Scene(scene.asset, surroundings=scene.surroundings) for scene in self.scenes]

    def final_loss(self, patches: torch.Tensor) -> torch.Tensor:
        """B losses of the defender's final outputs with the patches, without gradient: the score a
        query returns (stochastic defenders draw from the target's random source)."""
        with torch.no_grad():
            outputs = self.defense.predict(self.scenes, patches, self.initial_states, self.generator)
            return self.defense.task.attack_loss(outputs[-1], self.labels).cpu()

    def views(self, count: int) -> list[np.ndarray]:
        """`count` draws of B views across the action range around each first view: s_0 plus an
        action uniform over the per-step bounds, clipped to the region (MeshAdv's 3-D
        transformations "across the action range", the paper's classification appendix). Drawing
        over the whole region instead would count views where the patch is out of sight."""
        rng = np.random.default_rng(int(torch.randint(2**31, (1,), generator=self.generator)))
        dynamics, bound = self.defense.dynamics, np.asarray(self.defense.dynamics.max_step)
        return [dynamics.transition(np.asarray(self.initial_states, dtype=np.float64),
                                    rng.uniform(-bound, bound, size=(len(self.scenes), 2))) for _ in range(count)]


@dataclass(frozen=True)
class AttackCost:
    """What an attack spent: gradient iterations (of all its restarts), model queries per scene,
    wall time, peak memory (`reinead.memory.PeakMemory`: the network device's tensors, or the
    process's resident memory); and how its climbs ended: their number, whether one stopped at
    its cap before levelling off, and the largest share of its rise a climb still gained over its
    last tenth (`ascent.tail_gain`; None for attacks that do not climb)."""

    iterations: int
    queries: int
    seconds: float
    peak_memory_mb: float
    restarts: int = 1
    capped: bool = False
    final_gain: float | None = None


class Optimised(NamedTuple):
    """What `Attack.optimise` returns: patches, final objective per scene, the mean objective
    before each iteration and after the last (to judge convergence; of the first climb where
    there are restarts), iterations and queries per scene, and how the climbs ended (`AttackCost`)."""

    patches: torch.Tensor
    objective: torch.Tensor
    history: list[float]
    iterations: int
    queries: int
    restarts: int = 1
    capped: bool = False
    final_gain: float | None = None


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
    threat: str
    drives_the_camera: bool = False
    """The attack gives the defender its own actions (the uniform superset policy), so defenders that
    differ only in their policy (`Defense.perception_key`) face the same attack, made once."""

    @property
    def per_defense(self) -> bool:
        """Whether the attack must be run against each defender (it queries the defended system)."""
        return self.threat in ("query", "adaptive")

    @abstractmethod
    def objective(self, target: AttackTarget, patches: torch.Tensor) -> torch.Tensor:
        """B values the attack maximises (random draws come from `target.generator`)."""

    @abstractmethod
    def optimise(self, target: AttackTarget, patches: torch.Tensor) -> Optimised:
        """Improve the patches."""

    def run(self, target: AttackTarget, size: int = 32, start: torch.Tensor | None = None) -> AttackResult:
        """Attack from the B x 3 x size x size `start` patches (a warm start), or from uniform noise."""
        began = time.perf_counter()
        init = torch.rand(len(target.scenes), 3, size, size, generator=target.generator) if start is None \
            else start.clone()
        with PeakMemory(target.defense.backbone.device) as memory:
            done = self.optimise(target, init)
        cost = AttackCost(done.iterations, done.queries, time.perf_counter() - began, memory.mib, done.restarts,
                          done.capped, done.final_gain)
        return AttackResult(done.patches.detach(), done.objective.detach(), done.history, cost)


ATTACKS: dict[str, type[Attack]] = {}


def register(cls: type[Attack]) -> type[Attack]:
    """Class decorator: file the attack under its `name`."""
    if cls.threat not in THREATS:
        raise ValueError(f"attack {cls.name} declares threat {cls.threat!r}; choose from {THREATS}")
    ATTACKS[cls.name] = cls
    return cls


def check_attacks(attacks: object, where: str = "attacks") -> None:
    """Refuse, before anything runs, an attack set that could not be built: not a mapping of
    registered names to parameter mappings, or parameters an attack refuses."""
    if not isinstance(attacks, dict):
        raise ConfigError(f"{where} must be a mapping of attack names to their parameters, got {attacks!r}")
    for name, params in attacks.items():
        if not isinstance(params, dict):
            raise ConfigError(f"{where}.{name} must be a mapping of parameters, got {params!r}")
        create_attack(name, **params)


def create_attack(name: str, **params: object) -> Attack:
    """Build a registered attack; unknown names and parameters are refused clearly."""
    if name not in ATTACKS:
        raise ConfigError(f"unknown attack {name!r}; choose from {', '.join(sorted(ATTACKS))}")
    return from_params(ATTACKS[name], params, f"attack {name}")  # each value of its field's type, then its checks
