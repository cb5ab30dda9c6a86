"""The patch segmenter of the segmentation-based passive baselines, SAC and PatchZero.

Both baselines (Liu et al. 2022, Xu et al. 2023) first find the adversarial patch's pixels
with a segmentation network, then remove them. Their segmenter is a U-Net (Ronneberger et
al. 2015); ours is the same idea at the scale of our 64 x 64 renders: a few levels of two
3 x 3 convolutions, halving the resolution on the way down and concatenating the encoder's
features on the way up, ending in one logit per pixel ("this pixel shows the patch").
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from reinead.errors import ConfigError


def _double_conv(channels_in: int, channels_out: int) -> nn.Sequential:
    """Two 3 x 3 convolutions with batch norm and ReLU, keeping the resolution."""
    return nn.Sequential(
        nn.Conv2d(channels_in, channels_out, 3, padding=1, bias=False),
        nn.BatchNorm2d(channels_out),
        nn.ReLU(inplace=True),
        nn.Conv2d(channels_out, channels_out, 3, padding=1, bias=False),
        nn.BatchNorm2d(channels_out),
        nn.ReLU(inplace=True),
    )


class PatchSegmenter(nn.Module):
    """A small U-Net: B x 3 x H x W images in [0, 1] to B x 1 x H x W patch logits.

    Level l (0 = full resolution) has width * 2**l channels; the bottleneck sits at
    H / 2**levels, so H and W must be multiples of 2**levels.

    Args:
        width: channels of the full-resolution level.
        levels: how many times the encoder halves the resolution (2 or 3).
    """

    def __init__(self, width: int = 16, levels: int = 2) -> None:
        super().__init__()
        if width < 1:
            raise ConfigError(f"segmenter width must be at least 1, got {width}")
        if levels not in (2, 3):
            raise ConfigError(f"segmenter levels must be 2 or 3, got {levels}")
        self.width, self.levels = width, levels
        widths = [width * 2**level for level in range(levels + 1)]
        self.down = nn.ModuleList([_double_conv(3, widths[0])])
        self.down.extend(_double_conv(widths[level], widths[level + 1]) for level in range(levels))
        self.up = nn.ModuleList(_double_conv(widths[level + 1] + widths[level], widths[level])
                                for level in reversed(range(levels)))
        self.head = nn.Conv2d(widths[0], 1, 1)

    @property
    def device(self) -> torch.device:
        """Where the parameters live; images are moved there."""
        return next(self.parameters()).device

    def forward(self, images: torch.Tensor) -> torch.Tensor:
        """B x 1 x H x W logits of B x 3 x H x W images in [0, 1] (on the segmenter's device)."""
        side = 2**self.levels
        if images.shape[-2] % side or images.shape[-1] % side:
            raise ConfigError(f"a {self.levels}-level segmenter needs image sides divisible by {side}, "
                              f"got {tuple(images.shape[-2:])}")
        x = self.down[0]((images.to(self.device) - 0.5) / 0.25)
        skips = [x]
        for block in self.down[1:]:
            x = block(F.max_pool2d(x, 2))
            skips.append(x)
        for block, skip in zip(self.up, reversed(skips[:-1]), strict=True):
            x = block(torch.cat([F.interpolate(x, scale_factor=2.0, mode="nearest"), skip], dim=1))
        return self.head(x)


def freeze_segmenter(segmenter: PatchSegmenter) -> PatchSegmenter:
    """Evaluation mode and no parameter gradients: the baselines keep their segmenter fixed,
    while adaptive attacks still differentiate through it to the image."""
    segmenter.eval()
    for parameter in segmenter.parameters():
        parameter.requires_grad_(False)
    return segmenter
