"""Training the patch segmenter of SAC and PatchZero on patched renders of random feasible views.

The paper trains the baselines' segmenter on patches of Gaussian noise, so that SAC and PZ
stay adversary-agnostic like Rein-EAD (section 4.1), and also on adversarial patches made by
EoT against the frozen backbone for the enhanced SAC-dagger and PZ-dagger (appendix C.4;
PatchZero reuses SAC's segmenter, appendix C.4). The target of every pixel is the share of it
the visible patch covers, which the renderer reports exactly (`RenderOutput.patch_mask`).
Every epoch renders fresh views of every training instance, which is the augmentation.

Simplification: SAC and PatchZero follow this first stage with self-adversarial training
against the segmenter itself; here the segmenter sees only the pre-generated patches.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import torch
import torch.nn.functional as F

from reinead.attacks import AttackTarget, create_attack
from reinead.defenses.base import Embodiment, Undefended
from reinead.errors import ConfigError
from reinead.models.backbone import Backbone
from reinead.models.segmenter import PatchSegmenter, freeze_segmenter
from reinead.progress import progress
from reinead.tasks.base import Task
from reinead.train.backbone import minibatch_epoch
from reinead.world.dynamics import OrbitDynamics
from reinead.world.world import World

PATCH_KINDS = ("gaussian", "eot")


@dataclass(frozen=True)
class SegmenterConfig:
    """Training of the patch segmenter. On the default world (12 classes x 40 training instances,
    64 x 64) the default trained in 139 s (one torch thread on 2 shared CPU cores) to a test IoU
    of 0.91 with Gaussian patches; EoT patches (10 steps of 4 views, far below the paper's
    N = 100, M = 128) added 115 s of attack for the 600 train and test instances.

    Attributes:
        patches: "gaussian" (adversary-agnostic SAC and PZ: fresh Gaussian-noise textures for
            every render) or "eot" (SAC-dagger and PZ-dagger: one EoT patch per instance, made
            once against the frozen backbone).
        noise_std: standard deviation of the Gaussian texels around grey 0.5, clipped to [0, 1].
        eot_steps: EoT's gradient steps N for the "eot" patches.
        eot_samples: EoT's views M per step.
        eot_batch_size: scenes attacked together.
        epochs: passes over the training instances, each with fresh views.
        views_per_instance: random feasible views of every instance per epoch (and of every
            test instance for the reported IoU).
        batch_size: images per optimiser step.
        lr: AdamW learning rate (one-cycle schedule).
        pos_weight: weight of the patch pixels in the binary cross-entropy; the patch covers
            only about 4 % of a default render, so an unweighted loss favours missing it.
        width: channels of the U-Net's full-resolution level.
        levels: resolution halvings of the U-Net (2 or 3).
        seed: seeds the views, the patches and the initialisation.
    """

    patches: str = "gaussian"
    noise_std: float = 0.5
    eot_steps: int = 10
    eot_samples: int = 4
    eot_batch_size: int = 120
    epochs: int = 8
    views_per_instance: int = 4
    batch_size: int = 32
    lr: float = 3e-3
    pos_weight: float = 2.0
    width: int = 8
    levels: int = 2
    seed: int = 0

    def __post_init__(self) -> None:
        if self.patches not in PATCH_KINDS:
            raise ConfigError(f"unknown segmenter patches {self.patches!r}; choose from {', '.join(PATCH_KINDS)}")
        for key in ("eot_steps", "eot_samples", "eot_batch_size", "epochs", "views_per_instance", "batch_size"):
            if getattr(self, key) < 1:
                raise ConfigError(f"{key} must be at least 1, got {getattr(self, key)}")
        if not self.noise_std > 0 or not self.lr > 0 or not self.pos_weight > 0:
            raise ConfigError("noise_std, lr and pos_weight must be positive")


def gaussian_patches(count: int, size: int, std: float, generator: torch.Generator) -> torch.Tensor:
    """count x 3 x size x size textures of Gaussian noise around grey, clipped to [0, 1]."""
    return (0.5 + std * torch.randn(count, 3, size, size, generator=generator)).clamp(0.0, 1.0)


def eot_patches(world: World, backbone: Backbone, task: Task, dynamics: OrbitDynamics, split: str,
                config: SegmenterConfig, generator: torch.Generator) -> torch.Tensor:
    """N x 3 x h x w EoT patches against the backbone, one per scene of the split, in batches."""
    attack = create_attack("eot", steps=config.eot_steps, samples=config.eot_samples)
    defense = Undefended(Embodiment(world, backbone, task, dynamics))
    labels = task.labels(world, split)
    count, patches = world.num_scenes(split), []
    for start in progress(range(0, count, config.eot_batch_size), f"EoT patches ({split})"):
        indices = range(start, min(start + config.eot_batch_size, count))
        target = AttackTarget(defense, [world.scene(split, i) for i in indices], labels[start:indices.stop],
                              np.zeros((len(indices), 2)), world.patch_mask(), generator)
        patches.append(attack.run(target, world.config.patch_texture_size).patches)
    return torch.cat(patches)


def patched_views(world: World, split: str, patches: torch.Tensor | None, config: SegmenterConfig,
                  dynamics: OrbitDynamics, rng: np.random.Generator, generator: torch.Generator,
                  chunk: int = 256) -> tuple[torch.Tensor, torch.Tensor]:
    """Images (N x 3 x H x W) and patch masks (N x 1 x H x W) of random feasible views of every
    patched scene of the split, `config.views_per_instance` each; the scenes wear `patches`
    (one per scene) or, where None, fresh Gaussian noise per render."""
    indices = np.repeat(np.arange(world.num_scenes(split)), config.views_per_instance)
    states = dynamics.sample_states(rng, len(indices))
    size = world.config.patch_texture_size
    images, masks = [], []
    with torch.no_grad():
        for start in range(0, len(indices), chunk):
            part = indices[start:start + chunk]
            textures = (gaussian_patches(len(part), size, config.noise_std, generator) if patches is None
                        else patches[torch.from_numpy(part)])
            output = world.render([world.scene(split, int(i)) for i in part], states[start:start + chunk], textures)
            images.append(output.image)
            masks.append(output.patch_mask)
    return torch.cat(images), torch.cat(masks)


def mask_iou(segmenter: PatchSegmenter, images: torch.Tensor, masks: torch.Tensor, batch_size: int = 256) -> float:
    """Pixel IoU, pooled over all images, of the segmenter's mask (probability > 0.5) against the
    patch pixels (coverage > 0.5)."""
    intersection = union = 0.0
    with torch.no_grad():
        for start in range(0, len(images), batch_size):
            predicted = segmenter(images[start:start + batch_size]).cpu() > 0.0
            truth = masks[start:start + batch_size] > 0.5
            intersection += float((predicted & truth).sum())
            union += float((predicted | truth).sum())
    return intersection / max(union, 1.0)


def train_segmenter(world: World, backbone: Backbone, task: Task, dynamics: OrbitDynamics, config: SegmenterConfig,
                    log: Callable[[dict], None] | None = None,
                    device: str | torch.device = "cpu") -> tuple[PatchSegmenter, dict[str, float]]:
    """Train the segmenter on patched views of the training split and report, on the test split
    with the same kind of patches, its pixel IoU (`test_iou`) next to the IoU of marking every
    pixel as patch (`test_patch_share`; marking none scores 0), the total `seconds` and, for EoT
    patches, the `attack_seconds` spent making them. The backbone is used only to make the EoT
    patches. Returns the segmenter frozen, in evaluation mode."""
    start_time = time.perf_counter()
    torch.manual_seed(config.seed)
    rng = np.random.default_rng(config.seed)
    generator = torch.Generator().manual_seed(config.seed)
    metrics: dict[str, float] = {}
    train_patches = test_patches = None
    if config.patches == "eot":
        train_patches = eot_patches(world, backbone, task, dynamics, "train", config, generator)
        test_patches = eot_patches(world, backbone, task, dynamics, "test", config, generator)
        metrics["attack_seconds"] = time.perf_counter() - start_time
    segmenter = PatchSegmenter(config.width, config.levels).to(device)
    optimizer = torch.optim.AdamW(segmenter.parameters(), lr=config.lr)
    steps_per_epoch = -(-world.num_scenes("train") * config.views_per_instance // config.batch_size)
    schedule = torch.optim.lr_scheduler.OneCycleLR(optimizer, config.lr, total_steps=config.epochs * steps_per_epoch)
    pos_weight = torch.tensor(config.pos_weight, device=device)
    for epoch in progress(range(config.epochs), "segmenter"):
        images, masks = patched_views(world, "train", train_patches, config, dynamics, rng, generator)
        segmenter.train()
        loss = minibatch_epoch(len(images), config.batch_size, optimizer, schedule, lambda batch, x=images, y=masks: (
            F.binary_cross_entropy_with_logits(segmenter(x[batch]), y[batch].to(device), pos_weight=pos_weight)))
        if log is not None:
            log({"phase": "segmenter", "epoch": epoch, "loss": loss})
    segmenter = freeze_segmenter(segmenter)
    test_rng = np.random.default_rng(config.seed + 1)
    images, masks = patched_views(world, "test", test_patches, config, dynamics, test_rng, generator)
    metrics["test_iou"] = mask_iou(segmenter, images, masks)
    metrics["test_patch_share"] = float((masks > 0.5).float().mean())
    metrics["seconds"] = time.perf_counter() - start_time
    return segmenter, metrics
