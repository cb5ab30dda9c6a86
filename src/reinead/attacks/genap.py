"""GenAP, a patch in the latent space of a generator (Xiao et al. 2021; the paper's appendix C.2).

Threat model: white box on the backbone, with the patch constrained to a generator's range:
the attack optimises the generator's latent z with Adam (paper: lr 0.01, N = 150), so that
patch = G(z) maximises the backbone's loss over M random feasible views per step.

The paper's generator is a GAN trained on faces (EG3D); no GAN weights can be downloaded
here, so the embedded default is a fixed, randomly initialised convolutional generator, a
deep image prior (Ulyanov et al. 2018): upsampling convolutions map a small latent to a
texture, and their structure alone favours smooth, natural-looking patches over the
pixel noise that texture-space attacks make. Its weights come from `seed`; any
`torch.nn.Module` mapping latents to 3 x h x w textures in [0, 1] can take its place
through `GenAP.generator`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch
from torch import nn

from reinead.attacks.ascent import adam_ascent
from reinead.attacks.base import register
from reinead.attacks.eot import ParametrisedEoT
from reinead.errors import check_positive


class PriorGenerator(nn.Module):
    """latent_dim -> 3 x size x size in [0, 1]: a linear map to 4 x 4, then doubling convolutions."""

    def __init__(self, latent_dim: int, size: int, width: int = 32) -> None:
        super().__init__()
        self.size, self.width = size, width
        self.stem = nn.Linear(latent_dim, width * 16)
        blocks = []
        for _ in range(max(0, math.ceil(math.log2(size / 4)))):
            blocks += [nn.Upsample(scale_factor=2, mode="bilinear"), nn.Conv2d(width, width, 3, padding=1),
                       nn.GroupNorm(4, width), nn.LeakyReLU(0.2)]
        self.blocks = nn.Sequential(*blocks)
        self.out = nn.Conv2d(width, 3, 3, padding=1)

    def forward(self, latent: torch.Tensor) -> torch.Tensor:
        x = self.blocks(self.stem(latent).view(-1, self.width, 4, 4))
        x = nn.functional.interpolate(x, size=(self.size, self.size), mode="bilinear")
        out = self.out(x)
        return torch.sigmoid(out / out.std(dim=(1, 2, 3), keepdim=True).clamp_min(1e-6))


@register
@dataclass
class GenAP(ParametrisedEoT):
    """Adam on the generator's latent; the patch is its output inside the shape's mask."""

    name = "genap"
    threat = "white_box"
    steps: int = 150
    lr: float = 0.01
    samples: int = 10
    latent_dim: int = 128
    seed: int = 0

    def __post_init__(self) -> None:
        check_positive(steps=self.steps, lr=self.lr, samples=self.samples, latent_dim=self.latent_dim)

    def generator(self, size: int) -> nn.Module:
        """The fixed generator G for textures of `size` x `size` texels."""
        with torch.random.fork_rng(devices=[]):
            torch.manual_seed(self.seed)
            return PriorGenerator(self.latent_dim, size).requires_grad_(False)

    def optimise(self, target, patches):
        mask = target.mask.bool()
        generator = self.generator(patches.shape[-1])
        latent = torch.randn(len(patches), self.latent_dim, generator=target.generator).requires_grad_(True)

        def patch(z: torch.Tensor) -> torch.Tensor:
            return torch.where(mask, generator(z), patches)

        history = adam_ascent(lambda: self.objective(target, patch(latent)), [{"params": [latent], "lr": self.lr}],
                              self.steps, f"{self.name} steps")
        with torch.no_grad():
            final_patches = patch(latent)
        return self.finish(target, final_patches, history)
