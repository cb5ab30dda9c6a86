"""Pre-training the default backbone on clean renders of random feasible views, then freezing it.

The paper fine-tunes a pretrained Swin on its training objects; nothing can be downloaded
here, so the small CNN learns from scratch. Every epoch renders fresh random views of every
training instance (rendering is cheap next to the network), which is the augmentation.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import torch
import torch.nn.functional as F

from reinead.errors import ConfigError, check_at_least, check_positive, check_within
from reinead.models.backbone import Backbone, CosineClassifier, create_backbone
from reinead.progress import progress
from reinead.tasks.base import Task
from reinead.tasks.classification import Classification
from reinead.world.dynamics import OrbitDynamics
from reinead.world.world import World


@dataclass(frozen=True)
class BackboneConfig:
    """Pre-training of the backbone.

    Attributes:
        name: registered backbone name, or timm:NAME.
        weights: where training starts: None from random weights; "imagenet" for the ImageNet
            weights of efficientnet_lite0 (the extra `reinead[efficientnet]`); or the path of a
            state dict of the network (its classifier is replaced by the task's head). The paper
            fine-tunes ImageNet-pretrained backbones on its scenes, then freezes them.
        input_size: the side images are resized to before the network (None: as rendered); an
            ImageNet network is fine-tuned best near the sizes it learned (224, or 128 on 2 cores).
        epochs: passes over the training instances, each with fresh views.
        views_per_instance: random feasible views of every instance per epoch.
        batch_size: images per optimiser step.
        lr: AdamW learning rate (cosine decay to 0).
        weight_decay: AdamW weight decay.
        margin: ArcFace's additive angular margin m (radians) on the true class, with a cosine
            head (`CosineClassifier`); 0 trains the plain softmax. Classification-style
            pre-training only (classification and verification's identities). The paper's
            face backbone was trained so; on the embedded world's identities 0.3 made
            impersonation easier and left dodging as it was (docs/results.md, verification).
        scale: ArcFace's s, the cosine head's temperature; used only with a margin.
        seed: seeds the views and the initialisation.
    """

    name: str = "small_cnn"
    weights: str | None = None
    input_size: int | None = None
    epochs: int = 10
    views_per_instance: int = 6
    batch_size: int = 64
    lr: float = 2e-3
    weight_decay: float = 5e-4
    margin: float = 0.0
    scale: float = 30.0
    seed: int = 0

    def __post_init__(self) -> None:
        check_at_least(1, **{"backbone.epochs": self.epochs, "backbone.views_per_instance": self.views_per_instance,
                             "backbone.batch_size": self.batch_size})
        check_positive(**{"backbone.lr": self.lr, "backbone.scale": self.scale})
        if self.input_size is not None:
            check_at_least(8, **{"backbone.input_size": self.input_size})
        check_at_least(0, **{"backbone.weight_decay": self.weight_decay})
        check_within(0, math.pi / 2, **{"backbone.margin": self.margin})


def build_backbone(config: BackboneConfig, num_outputs: int, pretrained: bool = False) -> Backbone:
    """The backbone `config` names, with a cosine head when it trains with a margin: untrained, or
    with `pretrained` from `config.weights` (where training starts)."""
    backbone = create_backbone(config.name, num_outputs, input_size=config.input_size)
    if pretrained and config.weights is not None:
        backbone.load_pretrained(config.weights)
    return CosineClassifier(backbone, config.scale) if config.margin > 0 else backbone


def angular_margin_loss(logits: torch.Tensor, labels: torch.Tensor, margin: float, scale: float) -> torch.Tensor:
    """ArcFace's loss, the mean over B samples: the softmax cross-entropy of a cosine head's B x C
    logits s cos(theta_j) once the true class's angle is widened to theta_y + m. Where theta_y + m
    would pass pi, cos(theta_y) - m sin(m) replaces cos(theta_y + m), as in ArcFace, so the true
    class's logit keeps falling as its angle grows."""
    cosine = (logits / scale).clamp(-1, 1)
    true = cosine.gather(1, labels[:, None])
    widened = torch.where(true > math.cos(math.pi - margin),
                          torch.cos(torch.acos(true.clamp(-1 + 1e-7, 1 - 1e-7)) + margin),
                          true - math.sin(margin) * margin)
    return F.cross_entropy(scale * cosine.scatter(1, labels[:, None], widened), labels)


def render_clean(world: World, split: str, indices: np.ndarray, states: np.ndarray,
                 present: np.ndarray | None = None, chunk: int = 256) -> torch.Tensor:
    """N x 3 x H x W clean renders of scenes `indices` from `states`, without gradient, the
    target left out where `present` is false."""
    present = np.ones(len(indices), bool) if present is None else present
    images = []
    with torch.no_grad():
        for start in range(0, len(indices), chunk):
            scenes = [world.scene(split, int(i), patched=False, present=bool(p))
                      for i, p in zip(indices[start:start + chunk], present[start:start + chunk], strict=True)]
            images.append(world.render(scenes, states[start:start + chunk]).image)
    return torch.cat(images)


def view_dataset(world: World, task: Task, split: str, views: int, dynamics: OrbitDynamics,
                 rng: np.random.Generator, absent_share: float = 0.0) -> tuple[torch.Tensor, torch.Tensor]:
    """Images and the task's targets of `views` random feasible views of every scene of the split,
    a share `absent_share` of them without their target (training a detector's negatives)."""
    indices = np.repeat(np.arange(world.num_scenes(split)), views)
    states = dynamics.sample_states(rng, len(indices))
    present = absent_draws(rng, len(indices), absent_share)
    return (render_clean(world, split, indices, states, present),
            task.view_labels(world, split, indices, states, present))


def absent_draws(rng: np.random.Generator, count: int, share: float) -> np.ndarray:
    """count booleans, false with probability `share` (no draw at all when it is 0, so tasks
    without negatives keep their random streams)."""
    return rng.random(count) >= share if share > 0 else np.ones(count, bool)


def accuracy(backbone: Backbone, task: Task, images: torch.Tensor, labels: torch.Tensor,
             batch_size: int = 256) -> float:
    """Share of images the backbone gets right (single view)."""
    backbone.eval()
    right = 0
    with torch.no_grad():
        for start in range(0, len(images), batch_size):
            outputs = backbone(images[start:start + batch_size])
            right += int(task.correct(outputs, labels[start:start + batch_size]).sum())
    return right / len(images)


def minibatch_epoch(count: int, batch_size: int, optimizer: torch.optim.Optimizer,
                    schedule: torch.optim.lr_scheduler.LRScheduler, loss_of: Callable[[torch.Tensor], torch.Tensor]
                    ) -> float:
    """One pass over `count` samples in shuffled minibatches: `loss_of(indices)` gives the batch's
    mean loss, then one optimiser and one schedule step; returns the mean loss of the pass. The
    supervised trainers (backbone, segmenter, DOA) share it."""
    order = torch.randperm(count)
    total = 0.0
    for start in range(0, count, batch_size):
        batch = order[start:start + batch_size]
        loss = loss_of(batch)
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
        schedule.step()
        total += loss.item() * len(batch)
    return total / count


def pretraining_loss(backbone: Backbone, task: Task, config: BackboneConfig, images: torch.Tensor,
                     labels: torch.Tensor) -> torch.Tensor:
    """The mean pre-training loss of a batch: the task's, or ArcFace's with a margin."""
    outputs = backbone(images)
    if config.margin > 0:
        return angular_margin_loss(outputs, labels.to(outputs.device), config.margin, config.scale)
    return task.loss(outputs, labels).mean()


def train_backbone(world: World, task: Task, dynamics: OrbitDynamics, config: BackboneConfig,
                   log: Callable[[dict], None] | None = None,
                   device: str | torch.device = "cpu") -> tuple[Backbone, dict[str, float]]:
    """Train the backbone on clean views of the training split; report its clean accuracy on
    fresh views of the task's held-out split (`clean_test_accuracy`)."""
    torch.manual_seed(config.seed)
    rng = np.random.default_rng(config.seed)
    if config.margin > 0 and not isinstance(task, Classification):
        raise ConfigError(f"backbone.margin trains a classifier of identities or classes; the {task.name} "
                          "backbone has no classes to widen the margin of: set backbone.margin=0")
    backbone = build_backbone(config, task.num_outputs, pretrained=True).to(device)
    optimizer = torch.optim.AdamW(backbone.parameters(), lr=config.lr, weight_decay=config.weight_decay)
    steps_per_epoch = -(-world.num_scenes("train") * config.views_per_instance // config.batch_size)
    schedule = torch.optim.lr_scheduler.OneCycleLR(optimizer, config.lr, total_steps=config.epochs * steps_per_epoch)
    for epoch in progress(range(config.epochs), "backbone"):
        images, labels = view_dataset(world, task, "train", config.views_per_instance, dynamics, rng,
                                      task.absent_share)
        backbone.train()
        loss = minibatch_epoch(len(images), config.batch_size, optimizer, schedule,
                               lambda batch, x=images, y=labels: pretraining_loss(backbone, task, config, x[batch],
                                                                                  y[batch]))
        if log is not None:
            log({"phase": "backbone", "epoch": epoch, "loss": loss})
    test_images, test_labels = view_dataset(world, task, task.held_out_split, 4, dynamics,
                                            np.random.default_rng(config.seed + 1))
    metrics = {"clean_test_accuracy": accuracy(backbone, task, test_images, test_labels)}
    return backbone, metrics
