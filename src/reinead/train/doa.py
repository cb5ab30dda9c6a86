"""DOA: adversarial fine-tuning of the backbone against the rectangular occlusion attack (ROA).

Wu et al. (2020, "Defending against physically realizable attacks on image classification")
model a physical patch as a rectangle anywhere in the image with unbounded content. ROA
places it by their gradient-based search: the squared input gradient of the loss summed
under the rectangle at every position on a grid, the C positions with the largest sum kept,
and among them the one where a grey rectangle raises the loss most; the rectangle's pixels
are then optimised by PGD from grey. DOA fine-tunes the classifier on ROA images only.

The paper (appendix, classification "Details for defense") fine-tunes its backbone this way
with PGD alpha = 8/255, N = 30 and C = 10, the patch covering 20% of the object's bounding
box. Here training views are random feasible views of the training split rendered like the
backbone's (`train.backbone.view_dataset`), and the rectangle is given as a share of the
image side: objects fill about 28% of a 64 x 64 view on average, so 20% of their box is
about 6% of the image, a square of side 0.25. The search stride is Wu et al.'s 10 pixels of
224, scaled likewise.
"""

from __future__ import annotations

import copy
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import torch
import torch.nn.functional as F

from reinead.errors import ConfigError
from reinead.models.backbone import Backbone, freeze
from reinead.progress import progress
from reinead.tasks.base import Task
from reinead.train.backbone import accuracy, minibatch_epoch, view_dataset
from reinead.world.dynamics import OrbitDynamics
from reinead.world.world import World

GREY = 0.5
"""The rectangle's content while its place is searched, and PGD's start (Wu et al.)."""


@dataclass(frozen=True)
class DOAConfig:
    """DOA fine-tuning and its ROA.

    The defaults are a cheaper setting than the paper's: 10 PGD steps of twice the step (which
    still reach any pixel value from grey) over 3 fresh views per instance in each of 2 epochs.
    On the default world (12 classes x 40 training instances, 64 x 64), from the backbone of
    `BackboneConfig(epochs=2)`, they fine-tune in 144 s (one thread, on 2 CPU cores shared with
    other jobs), metrics included, and take ROA accuracy on test views from 14% to 85% while
    clean accuracy goes from 100% to 98%. The paper-sized setting is `DOAConfig(epochs=5,
    views_per_instance=6, pgd_alpha=8 / 255, pgd_steps=30)` (Wu et al.'s 5 epochs over as many
    views as the backbone trains on), about 12 times longer.

    Attributes:
        epochs: passes over the training instances, each with fresh random views.
        views_per_instance: random feasible views of every training instance per epoch.
        batch_size: images per optimiser step (and per ROA call).
        lr: AdamW learning rate of the fine-tuning (cosine decay to 0); small, since it
            starts from the trained clean backbone.
        weight_decay: AdamW weight decay.
        rectangle: side of the square occlusion as a share of the image side.
        stride: step of the position grid the search scores, as a share of the image side.
        candidates: C, the best-scored positions among which the grey rectangle picks.
        pgd_alpha: PGD step size inside the rectangle (8/255 in the paper).
        pgd_steps: PGD iterations N (30 in the paper).
        test_views: random views of every test instance the reported accuracies average.
        seed: seeds the views and the order of the batches.
    """

    epochs: int = 2
    views_per_instance: int = 3
    batch_size: int = 64
    lr: float = 5e-4
    weight_decay: float = 5e-4
    rectangle: float = 0.25
    stride: float = 10 / 224
    candidates: int = 10
    pgd_alpha: float = 16 / 255
    pgd_steps: int = 10
    test_views: int = 2
    seed: int = 0

    def __post_init__(self) -> None:
        for name in ("epochs", "views_per_instance", "batch_size", "candidates", "pgd_steps", "test_views"):
            if getattr(self, name) < 1:
                raise ConfigError(f"DOA {name} must be at least 1, got {getattr(self, name)}")
        if not 0.0 < self.rectangle < 1.0:
            raise ConfigError(f"DOA rectangle must lie in (0, 1), got {self.rectangle}")
        if not 0.0 < self.stride <= 1.0:
            raise ConfigError(f"DOA stride must lie in (0, 1], got {self.stride}")
        if not 0.0 < self.pgd_alpha <= 1.0:
            raise ConfigError(f"DOA pgd_alpha must lie in (0, 1], got {self.pgd_alpha}")
        if self.lr <= 0.0:
            raise ConfigError(f"DOA lr must be positive, got {self.lr}")


def rectangle_masks(corners: torch.Tensor, side: int, height: int, width: int) -> torch.Tensor:
    """N x 1 x H x W masks, 1 inside the side x side squares whose top-left pixels are the N x 2
    (row, column) corners."""
    rows = torch.arange(height, device=corners.device)
    columns = torch.arange(width, device=corners.device)
    inside_rows = (rows >= corners[:, :1]) & (rows < corners[:, :1] + side)
    inside_columns = (columns >= corners[:, 1:]) & (columns < corners[:, 1:] + side)
    return (inside_rows[:, None, :, None] & inside_columns[:, None, None, :]).float()


def search_corners(backbone: Backbone, task: Task, images: torch.Tensor, labels: torch.Tensor, side: int,
                   stride: int, candidates: int) -> torch.Tensor:
    """B x 2 top-left corners of the ROA rectangle by Wu et al.'s gradient-based search.

    Every grid position is scored by the squared input gradient summed under the rectangle;
    of the `candidates` best, the one whose grey rectangle gives the highest loss wins.
    """
    images = images.detach().requires_grad_(True)
    (gradient,) = torch.autograd.grad(task.loss(backbone(images), labels).sum(), images)
    scores = F.avg_pool2d(gradient.square().sum(1, keepdim=True), side, stride)  # B x 1 x rows x columns
    columns = scores.shape[-1]
    best = scores.flatten(1).topk(min(candidates, columns * scores.shape[-2]), dim=1).indices  # B x C
    corners = torch.stack([best // columns, best % columns], dim=-1) * stride  # B x C x 2
    batch, count = best.shape
    masks = rectangle_masks(corners.reshape(-1, 2), side, *images.shape[-2:])
    occluded = images.detach().repeat_interleave(count, 0) * (1 - masks) + GREY * masks
    with torch.no_grad():
        losses = task.loss(backbone(occluded), labels.repeat_interleave(count, 0)).view(batch, count)
    return corners[torch.arange(batch), losses.argmax(1)]


def roa_images(backbone: Backbone, task: Task, images: torch.Tensor, labels: torch.Tensor,
               config: DOAConfig) -> torch.Tensor:
    """B x 3 x H x W ROA images of B x 3 x H x W images in [0, 1] against the backbone.

    The rectangle is placed by `search_corners` and its pixels climb the loss by PGD from grey
    (unbounded inside the rectangle, clipped to [0, 1]); outside it the images are untouched.
    The backbone is used in the mode it is in (put it in eval mode first).
    """
    images, labels = images.to(backbone.device), labels.to(backbone.device)
    height = images.shape[-2]
    side = max(1, round(config.rectangle * height))
    stride = max(1, round(config.stride * height))
    corners = search_corners(backbone, task, images, labels, side, stride, config.candidates)
    mask = rectangle_masks(corners, side, *images.shape[-2:])
    adversarial = images * (1 - mask) + GREY * mask
    for _ in range(config.pgd_steps):
        adversarial.requires_grad_(True)
        (gradient,) = torch.autograd.grad(task.loss(backbone(adversarial), labels).sum(), adversarial)
        adversarial = (adversarial.detach() + config.pgd_alpha * gradient.sign() * mask).clamp(0.0, 1.0)
    return adversarial.detach()


def roa_accuracy(backbone: Backbone, task: Task, images: torch.Tensor, labels: torch.Tensor, config: DOAConfig,
                 ) -> float:
    """Share of images the backbone classifies right after ROA against itself (eval mode)."""
    backbone.eval()
    attacked = torch.cat([roa_images(backbone, task, images[start:start + config.batch_size],
                                     labels[start:start + config.batch_size], config).cpu()
                          for start in range(0, len(images), config.batch_size)])
    return accuracy(backbone, task, attacked, labels)


def train_doa(world: World, backbone: Backbone, task: Task, dynamics: OrbitDynamics, config: DOAConfig,
              log: Callable[[dict], None] | None = None,
              device: str | torch.device = "cpu") -> tuple[Backbone, dict[str, float]]:
    """Fine-tune a copy of the clean backbone on ROA images of random feasible training views.

    Each batch is attacked by ROA against the current weights (eval mode, as in Wu et al.'s
    code) and the update is taken on the ROA images only (train mode). Returns the copy,
    frozen, with its clean and ROA accuracies (ROA as configured) on random test views and the
    seconds taken.
    The given backbone is not changed.
    """
    start = time.perf_counter()
    torch.manual_seed(config.seed)
    rng = np.random.default_rng(config.seed)
    model = copy.deepcopy(backbone).to(device)
    for parameter in model.parameters():
        parameter.requires_grad_(True)
    optimizer = torch.optim.AdamW(model.parameters(), lr=config.lr, weight_decay=config.weight_decay)
    steps_per_epoch = -(-world.num_scenes("train") * config.views_per_instance // config.batch_size)
    schedule = torch.optim.lr_scheduler.CosineAnnealingLR(optimizer, config.epochs * steps_per_epoch)
    for epoch in progress(range(config.epochs), "doa"):
        images, labels = view_dataset(world, task, "train", config.views_per_instance, dynamics, rng,
                                      task.absent_share)
        right = 0

        def roa_loss(batch: torch.Tensor, x: torch.Tensor = images, y: torch.Tensor = labels) -> torch.Tensor:
            nonlocal right
            model.eval()  # the attack sees the model as it is, as Wu et al.'s training does
            attacked = roa_images(model, task, x[batch], y[batch], config)
            model.train()
            outputs = model(attacked)
            right += int(task.correct(outputs, y[batch]).sum())
            return task.loss(outputs, y[batch]).mean()

        loss = minibatch_epoch(len(images), config.batch_size, optimizer, schedule, roa_loss)
        if log is not None:
            log({"phase": "doa", "epoch": epoch, "loss": loss, "roa_train_accuracy": right / len(images)})
    model = freeze(model)
    test_images, test_labels = view_dataset(world, task, "test", config.test_views, dynamics,
                                            np.random.default_rng(config.seed + 1))
    metrics = {"clean_test_accuracy": accuracy(model, task, test_images, test_labels),
               "roa_test_accuracy": roa_accuracy(model, task, test_images, test_labels, config),
               "seconds": time.perf_counter() - start}
    return model, metrics
