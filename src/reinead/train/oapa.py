"""OAPA, the offline adversarial patch approximation (paper section 3.4).

Before the defender is trained, and only once, PGD (alpha = 8/255, N = 30; FGSM as the
ablation) attacks the frozen backbone with a patch on every training instance, each in a
single random feasible view. The patches are kept as a bank; a share r_patch of the
training episodes carries one of its scene's bank patches, so the defender learns from
adversarial patterns without generating any during training.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, fields, replace
from pathlib import Path

import numpy as np
import torch

from reinead.attacks import AttackTarget, create_attack
from reinead.defenses.base import Defense, Embodiment, Undefended
from reinead.errors import ConfigError, check_at_least, check_positive, check_within
from reinead.io import load_checkpoint, write_atomically
from reinead.models.backbone import Backbone
from reinead.progress import progress
from reinead.tasks.base import Task
from reinead.world.dynamics import OrbitDynamics
from reinead.world.world import World

VIEWS = ("first", "region")


@dataclass(frozen=True)
class OAPAConfig:
    """How the patch bank is made.

    Attributes:
        attack: "pgd" (the paper) or "fgsm" (its ablation).
        steps: gradient steps (PGD's N = 30; FGSM takes one).
        alpha: step size (8/255 for PGD; FGSM steps by 1 from a random start).
        patches_per_instance: bank patches per training instance, each from its own view.
        batch_size: scenes attacked together.
        views: where each patch's single view is drawn: "first", like the first views of the
            training episodes (near the front, where the patch is seen whole), or "region",
            uniform over the feasible region. The paper says "single view" only. In its wide
            classification region a view drawn over the region often sees the patch from the side
            or above, and such patches fail at the first view (mean backbone loss 2.06 against
            3.60 in the visible region), so every training episode was solved at t = 0 and the
            dense reward gave the policy nothing to learn from; hence "first".
        seed: seeds the views and the random starts.
    """

    attack: str = "pgd"
    steps: int = 30
    alpha: float = 8 / 255
    patches_per_instance: int = 1
    batch_size: int = 128
    views: str = "first"
    seed: int = 0

    def __post_init__(self) -> None:
        if self.views not in VIEWS:
            raise ConfigError(f"unknown OAPA views {self.views!r}; choose from {', '.join(VIEWS)}")
        if self.attack not in ("pgd", "fgsm"):
            raise ConfigError(f"unknown oapa.attack {self.attack!r}; choose from pgd, fgsm")
        check_at_least(1, **{"oapa.steps": self.steps, "oapa.patches_per_instance": self.patches_per_instance,
                             "oapa.batch_size": self.batch_size})
        check_within(0, 1, **{"oapa.alpha": self.alpha})
        check_positive(**{"oapa.alpha": self.alpha})

    def attack_params(self) -> dict[str, float | int]:
        return {"steps": 1, "alpha": 1.0} if self.attack == "fgsm" else {"steps": self.steps, "alpha": self.alpha}


@dataclass(frozen=True)
class PatchBank:
    """K patch textures with the training scene and view each was made for.

    Attributes:
        patches: K x 3 x h x w textures in [0, 1].
        scenes: K indices into the training split.
        states: K x 2 views (yaw, pitch) the patches were optimised in.
        losses: K backbone losses the patches reached.
        attack: the attack that made them.
    """

    patches: torch.Tensor
    scenes: torch.Tensor
    states: torch.Tensor
    losses: torch.Tensor
    attack: str

    def state(self) -> dict:
        """The bank as plain tensors and text (what `torch.load(weights_only=True)` reads back)."""
        return asdict(self)

    def save(self, path: Path) -> Path:
        return write_atomically(path, lambda target: torch.save(self.state(), target))

    @classmethod
    def load(cls, path: Path) -> PatchBank:
        return cls(**load_checkpoint(path, "patch bank", tuple(field.name for field in fields(cls))))

    def patch_for(self, scene: int, rng: np.random.Generator) -> torch.Tensor:
        """One of the scene's bank patches, chosen at random."""
        choices = torch.nonzero(self.scenes == scene)[:, 0]
        if len(choices) == 0:
            raise ConfigError(f"the patch bank has no patch for training scene {scene}")
        return self.patches[int(choices[rng.integers(len(choices))])]


def build_patch_bank(world: World, backbone: Backbone, task: Task, dynamics: OrbitDynamics,
                     config: OAPAConfig) -> PatchBank:
    """Attack the frozen backbone with a patch on every training instance, in single views."""
    rng = np.random.default_rng(config.seed)
    generator = torch.Generator().manual_seed(config.seed)
    attack = create_attack(config.attack, **config.attack_params())
    defense = Undefended(Embodiment(world, backbone, task, dynamics))
    scenes = np.tile(np.arange(world.num_scenes("train")), config.patches_per_instance)
    draw = dynamics.initial_states if config.views == "first" else dynamics.sample_states
    states = draw(rng, len(scenes))
    labels = task.labels(world, "train")[torch.from_numpy(scenes)]
    patches, losses = [], []
    for start in progress(range(0, len(scenes), config.batch_size), "OAPA patch bank"):
        part = slice(start, start + config.batch_size)
        target = AttackTarget(defense, [world.scene("train", int(i)) for i in scenes[part]], labels[part],
                              states[part], world.patch_mask(), generator)
        result = attack.run(target, world.config.patch_texture_size)
        patches.append(result.patches)
        losses.append(result.objective)
    return PatchBank(torch.cat(patches), torch.from_numpy(scenes), torch.from_numpy(states).float(),
                     torch.cat(losses), config.attack)


def refresh_patch_bank(bank: PatchBank, world: World, defense: Defense, count: int, steps: int,
                       rng: np.random.Generator, generator: torch.Generator, attack: str = "usp") -> PatchBank:
    """Re-make `count` random bank patches against the current defender (an option beyond the
    paper: the bank follows the defender instead of staying what the backbone alone is weak to),
    by `attack`: "usp" (the final loss over uniform random trajectories) or "full_pipeline"
    (along the defender's own trajectory, so the patches learn to steer its policy). Each patch
    is attacked from its scene's first views near the front."""
    rows = rng.choice(len(bank.patches), size=min(count, len(bank.patches)), replace=False)
    indices = bank.scenes[rows].numpy()
    target = AttackTarget(defense, [world.scene("train", int(i)) for i in indices],
                          defense.task.labels(world, "train")[torch.from_numpy(indices)],
                          defense.dynamics.initial_states(rng, len(rows)), world.patch_mask(), generator)
    # One climb of `steps` steps on one draw a step: a training-time refresh, not the evaluation
    # protocol's attack (no convergence rule, restarts or selection among the iterates).
    climb = create_attack(attack, steps=steps, samples=1, max_steps=0, restarts=1, selection_draws=0)
    result = climb.run(target, world.config.patch_texture_size)
    patches, losses = bank.patches.clone(), bank.losses.clone()
    patches[torch.from_numpy(rows)] = result.patches
    losses[torch.from_numpy(rows)] = result.objective
    return replace(bank, patches=patches, losses=losses)
