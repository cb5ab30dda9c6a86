"""Local gradient smoothing (LGS, Naseer et al. 2019), a passive purification baseline of the paper.

Adversarial patches are dense in high-frequency structure, so LGS damps the pixels where the
image's gradient is large in a whole neighbourhood. In three stages:

1. the first-order gradient magnitude of the grey-level image, min-max normalised to [0, 1]
   per image (`normalised_gradient`);
2. the gradient map cut into overlapping windows; the windows whose mean normalised gradient
   exceeds the threshold keep their gradients, every other pixel's is zeroed (`window_mask`);
3. the image multiplied by 1 - clip(lambda * g, 0, 1).

The defaults are those the paper keeps (appendix, "Local gradients smoothing"), window 15,
overlap 5, smoothing factor lambda = 2.3, as published for 299 x 299 images and implemented at
github.com/fabiobrau/local_gradients_smoothing, save the threshold. Window and overlap are in
pixels, so they are scaled by image side / 299 (3 and 1 at 64 x 64); lambda acts on normalised
values and stays. The published threshold of 0.1 suits a photograph the object fills, its edges a
small share of its windows; a 64 x 64 render of an object a fifth of the image is mostly outline,
and at 0.1 LGS damped 13 % of a clean render's windows, the outline blacked out (the backbone's
clean accuracy fell from 94 to 80 %). The threshold is instead the window level that 2 % of the
windows of the world's clean training views exceed (`calibrate_threshold`, when the defender is
built: `defenses.calibration`), which a dense patch, its normalised gradient high everywhere,
still exceeds. The last row and column repeat their neighbours' differences, so the frame of the
image is not mistaken for an edge. The adaptive attack uses BPDA: the gradient is the identity.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F

from reinead.autograd import straight_through
from reinead.defenses.base import Embodiment, Undefended
from reinead.errors import ConfigError

PUBLISHED_SIDE = 299
"""The image side Naseer et al.'s window and overlap were set for."""

LUMA = (0.299, 0.587, 0.114)
"""ITU-R 601 weights of the grey-level image the gradient is taken of."""

LEAST_RANGE = 1 / 255
"""The smallest gradient range normalised to [0, 1]: one 8-bit grey level. Below it the
variation is float rounding (a flat or linear region), which a bare epsilon would blow up
into edges; every image with real structure has a far larger range, as in the reference."""


def normalised_gradient(images: torch.Tensor) -> torch.Tensor:
    """B x 1 x H x W first-order gradient magnitude of the grey-level images, each in [0, 1].

    Forward differences along x and y (the last column and row repeat the one before); an image
    whose gradient is constant (flat, or a linear ramp) normalises to zero everywhere, since the
    range is floored at `LEAST_RANGE`.
    """
    grey = (images * images.new_tensor(LUMA).view(1, 3, 1, 1)).sum(1, keepdim=True)
    dx = F.pad(grey[..., :, 1:] - grey[..., :, :-1], (0, 1, 0, 0), mode="replicate")
    dy = F.pad(grey[..., 1:, :] - grey[..., :-1, :], (0, 0, 0, 1), mode="replicate")
    magnitude = (dx.square() + dy.square()).sqrt()
    low = magnitude.amin(dim=(2, 3), keepdim=True)
    high = magnitude.amax(dim=(2, 3), keepdim=True)
    return (magnitude - low) / (high - low).clamp_min(LEAST_RANGE)


def window_means(gradient: torch.Tensor, window: int, overlap: int) -> torch.Tensor:
    """B x 1 x R x C mean normalised gradient of each window that `window_mask` thresholds."""
    stride = window - overlap
    height, width = gradient.shape[-2:]
    pad_y, pad_x = (-(side - window) % stride for side in (height, width))
    return F.avg_pool2d(F.pad(gradient, (0, pad_x, 0, pad_y)), window, stride)


def window_mask(gradient: torch.Tensor, window: int, overlap: int, threshold: float) -> torch.Tensor:
    """B x 1 x H x W: 1 where some window (side `window`, stride window - overlap) covering the
    pixel has a mean normalised gradient above `threshold`, else 0. The map is zero-padded on
    the right and bottom so the windows tile it."""
    height, width = gradient.shape[-2:]
    passes = window_means(gradient, window, overlap) > threshold
    covered = F.conv_transpose2d(passes.float(), gradient.new_ones(1, 1, window, window),
                                 stride=window - overlap)
    return (covered[..., :height, :width] > 0).float()


def calibrate_threshold(clean_images: torch.Tensor, window: int, overlap: int, share: float) -> float:
    """The window threshold that `share` of the windows of N x 3 x H x W clean training renders
    exceed: LGS then smooths that share of a clean image's windows, and all of a patch's that are
    denser in gradient than the scene's own edges."""
    if not 0.0 < share < 1.0:
        raise ConfigError(f"LGS's share of clean windows must lie in (0, 1), got {share}")
    with torch.no_grad():
        means = window_means(normalised_gradient(clean_images), window, overlap)
        return float(torch.quantile(means.flatten(), 1.0 - share))


def smooth(images: torch.Tensor, window: int, overlap: int, threshold: float, factor: float) -> torch.Tensor:
    """B x 3 x H x W images with their locally dense high-gradient regions damped (no gradient)."""
    with torch.no_grad():
        gradient = normalised_gradient(images)
        gradient = gradient * window_mask(gradient, window, overlap, threshold)
        return images * (1.0 - (factor * gradient).clamp(0.0, 1.0))


def published_window(image_size: int, window: int | None, overlap: int | None) -> tuple[int, int]:
    """The window and overlap in pixels: those given, else the published 15 and 5 of 299 pixels
    scaled to the image side (3 and 1 at 64)."""
    scale = image_size / PUBLISHED_SIDE
    window = max(2, round(15 * scale)) if window is None else window
    return window, min(window - 1, round(5 * scale)) if overlap is None else overlap


class LGS(Undefended):
    """The backbone on the LGS-smoothed first view; BPDA for gradients. Its settings and their
    defaults are the registry's (`LGSSettings`: the published window, overlap and lambda, the
    threshold calibrated on clean training views).

    Attributes:
        window: window side in pixels.
        overlap: overlap of neighbouring windows in pixels.
        threshold: mean normalised gradient above which a window is smoothed.
        factor: the smoothing factor lambda.
    """

    name = "lgs"

    def __init__(self, body: Embodiment, window: int, overlap: int, threshold: float, factor: float) -> None:
        super().__init__(body)
        if window < 1 or not 0 <= overlap < window:
            raise ConfigError(f"LGS needs window >= 1 and 0 <= overlap < window, got {window}, {overlap}")
        if not 0.0 <= threshold < 1.0:
            raise ConfigError(f"LGS threshold must lie in [0, 1), got {threshold}")
        if factor <= 0.0:
            raise ConfigError(f"LGS smoothing factor must be positive, got {factor}")
        self.window, self.overlap, self.threshold, self.factor = window, overlap, threshold, factor

    def preprocess(self, images: torch.Tensor) -> torch.Tensor:
        return straight_through(smooth(images, self.window, self.overlap, self.threshold, self.factor), images)
