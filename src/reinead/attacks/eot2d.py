"""EoT over 2-D augmentations of the rendered image (Athalye et al. 2018; the "EoT" column of the
paper's classification table, as its appendix D.3 describes it).

Threat model: white box on the backbone. The attacker renders the scene from its first view
only and makes the patch robust to image-space changes: every evaluation of the objective
averages the backbone's loss over M random shifts, rotations and horizontal flips of that
rendered image, so the gradient is averaged in image space before it flows through the
renderer to the patch texture. Unlike `eot` (MeshAdv's form: M views across the action
range, re-rendered in 3-D), it never sees the object from another view. Paper: N = 100,
alpha = 8/255, M = 128; the paper gives no ranges for the augmentations, ours are below.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch
import torch.nn.functional as F

from reinead.attacks.ascent import SignGradientAttack, expectation
from reinead.attacks.base import AttackTarget, register
from reinead.errors import ConfigError, check_positive


def random_transforms(batch: int, shift: float, rotation: float, generator: torch.Generator) -> torch.Tensor:
    """B x 2 x 3 affine maps (`F.affine_grid`'s theta): each image shifted by up to `shift` of its
    side in x and y, rotated by up to `rotation` degrees about its centre and flipped left-right
    with probability 1/2, all drawn uniformly per image."""
    angle = (2 * torch.rand(batch, generator=generator) - 1) * math.radians(rotation)
    offset = (2 * torch.rand(batch, 2, generator=generator) - 1) * 2 * shift  # grid units span 2 per side
    flip = torch.where(torch.rand(batch, generator=generator) < 0.5, -1.0, 1.0)
    cos, sin = angle.cos(), angle.sin()
    return torch.stack([torch.stack([cos * flip, -sin, offset[:, 0]], 1),
                        torch.stack([sin * flip, cos, offset[:, 1]], 1)], 1)


def augment(images: torch.Tensor, theta: torch.Tensor) -> torch.Tensor:
    """B x 3 x H x W images moved by their B x 2 x 3 affine maps (`random_transforms`); bilinear,
    with the border colour repeated, differentiable in the images."""
    grid = F.affine_grid(theta.to(images), list(images.shape), align_corners=False)
    return F.grid_sample(images, grid, mode="bilinear", padding_mode="border", align_corners=False)


@register
@dataclass
class EoT2D(SignGradientAttack):
    """The backbone's loss on the first view, averaged over M random 2-D augmentations of its render."""

    name = "eot2d"
    threat = "white_box"
    steps: int = 100
    alpha: float = 8 / 255
    momentum: float = 1.0
    samples: int = 128
    max_shift: float = 0.1
    """Largest shift, as a fraction of the image side (ours: the paper gives none)."""
    max_rotation: float = 15.0
    """Largest rotation in degrees (ours: the paper gives none)."""

    def __post_init__(self) -> None:
        super().__post_init__()
        check_positive(max_rotation=self.max_rotation)
        if not 0.0 <= self.max_shift < 0.5:
            raise ConfigError(f"max_shift must lie in [0, 0.5), got {self.max_shift}")

    def objective(self, target: AttackTarget, patches: torch.Tensor) -> torch.Tensor:
        defense = target.defense
        images = defense.world.render(target.scenes, target.initial_states, patches).image
        transforms = [random_transforms(len(images), self.max_shift, self.max_rotation, target.generator)
                      for _ in range(self.samples)]
        return expectation(transforms, lambda theta: defense.task.attack_loss(defense.backbone(augment(images, theta)),
                                                                              target.labels), len(images))
