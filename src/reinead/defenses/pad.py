"""PAD, patch-agnostic defense (Jing et al., CVPR 2024), a training-free passive baseline of the
paper's classification table.

PAD needs no patch examples: it locates a patch by two properties any adversarial patch has,
fuses them into one heat map, and removes what the map marks.

1. **Semantic independence** (`independence`): a patch's content has nothing to do with the
   scene around it. For windows of the grey-level image, the mutual information between a
   window's quantised pixels and each of its four neighbouring windows' (pixel by pixel, as a
   joint histogram) is averaged. As in the reference implementation, the map itself is fused,
   high values marking the patch: estimated on a few dozen pixel pairs, this mutual information
   rises with the windows' entropy, which a dense adversarial pattern has most of, and it is
   zero on flat ground (a single grey level).
2. **Spatial heterogeneity** (`heterogeneity`): a patch was made elsewhere, so it compresses
   differently from the rest of the image. The squared difference between the image and its
   JPEG recompression, averaged over a neighbourhood and over a few qualities (the "JPEG ghost").
3. The two maps, each divided by its scale, are averaged with equal weights (the reference's
   ratio 0.5), thresholded, cleaned by a morphological opening and closing, and the marked
   pixels are set to zero (black), as the reference removes them.

What departs from the reference, and why. The reference min-max normalises each map per image,
keeps the pixels above the fused map's 80th percentile, and then lets SAM decide: a SAM segment
is removed only where more than half of it lies in the thresholded map. The percentile marks a
fifth of every image, patch or not; it is SAM's refinement that leaves a clean photograph
nearly whole. SAM needs downloaded weights, and without it the percentile blacked out a fifth of
every 64 x 64 render, most of it the object (a fifth of the image): clean accuracy fell from
94 to 26 %. So the maps' scales and the threshold here are fixed levels, not per-image ones,
chosen on clean TRAINING renders by `calibrate_levels`: each map's scale is the level 99 % of
clean training pixels stay under (a normalisation that does not stretch a clean image's own
texture up to 1), and the threshold is the fused level that a small share of clean training
pixels exceed (the false alarms PAD allows itself). A patch is dense and recompresses badly in
absolute terms, not only relative to its image, so it stays above that level. The reference's
windows (8 pixels and up), smoothing (17) and qualities (51 to 100 in steps of 1) are for
photographs of hundreds of pixels; ours are scaled to 64 x 64 renders: windows of 8 with stride
4, a 5 x 5 smoothing box, qualities 60, 75 and 90. The locator is not differentiable, so the
adaptive attack on PAD uses BPDA (Athalye et al. 2018): the removed image forward, the identity
backward.
"""

from __future__ import annotations

from typing import NamedTuple

import torch
import torch.nn.functional as F

from reinead.autograd import straight_through
from reinead.defenses.base import Embodiment, Undefended
from reinead.defenses.jpeg import jpeg_roundtrip
from reinead.defenses.lgs import LUMA
from reinead.errors import ConfigError

LEVELS = 16
"""Grey levels the windows' pixels are quantised to for their joint histograms."""


class PADLevels(NamedTuple):
    """The fixed levels PAD's heat map is read against (`calibrate_levels`).

    Attributes:
        independence_scale: the mutual information (nats) the independence map is divided by.
        heterogeneity_scale: the JPEG ghost (mean squared difference) the heterogeneity map is divided by.
        threshold: the fused map's level above which a pixel is taken for the patch.
    """

    independence_scale: float
    heterogeneity_scale: float
    threshold: float


def mutual_information(first: torch.Tensor, second: torch.Tensor) -> torch.Tensor:
    """... mutual information (nats) between paired quantised values ... x N (ints in [0, LEVELS)),
    from their joint histogram: sum p(a, b) log(p(a, b) / (p(a) p(b))).

    The sum over the histogram's bins is taken as the mean over the N pairs of
    log(N c(a_i, b_i) / (c(a_i) c(b_i))), with c the counts of each group's pairs: the same sum, each
    bin's term counted once per pair that falls in it, without the LEVELS x LEVELS table of every
    window (building it by one-hot products made PAD 20 times slower than the backbone)."""
    shape, pairs = first.shape[:-1], first.shape[-1]
    groups = torch.arange(first[..., 0].numel()).view(*shape, 1)
    def counts(index: torch.Tensor, bins: int) -> torch.Tensor:
        flat = (groups * bins + index).flatten()
        return torch.bincount(flat, minlength=groups.numel() * bins).gather(0, flat).view(first.shape)

    joint = counts(first * LEVELS + second, LEVELS * LEVELS)
    ratio = pairs * joint.double() / (counts(first, LEVELS) * counts(second, LEVELS)).double()
    return ratio.log().mean(-1).float()


def independence(images: torch.Tensor, window: int = 8, stride: int = 4) -> torch.Tensor:
    """B x 1 x H x W semantic-independence map in nats: the mean mutual information of each window
    with its neighbours one window left, right, up and down (those inside the image), spread back
    over the window's pixels; high marks the patch, as the reference fuses it."""
    grey = (images * images.new_tensor(LUMA).view(1, 3, 1, 1)).sum(1, keepdim=True)
    levels = (grey.clamp(0, 1) * (LEVELS - 1)).round().long()
    batch, _, height, width = levels.shape
    grid = levels.unfold(2, window, stride).unfold(3, window, stride)  # B x 1 x R x C x w x w
    rows, columns = grid.shape[2:4]
    cells = grid.reshape(batch, rows, columns, window * window)
    total = torch.zeros(batch, rows, columns)
    count = torch.zeros(rows, columns)
    hop = window // stride  # a neighbouring window, in grid cells
    for dy, dx in ((0, hop), (hop, 0)):  # each pair once: the information is symmetric
        here, there = (slice(0, rows - dy), slice(0, columns - dx)), (slice(dy, rows), slice(dx, columns))
        information = mutual_information(cells[:, here[0], here[1]], cells[:, there[0], there[1]])
        for cell in (here, there):  # a window's right (down) neighbour, then that one's left (up)
            total[:, cell[0], cell[1]] += information
            count[cell] += 1
    information = (total / count.clamp_min(1)).unsqueeze(1)
    spread = F.conv_transpose2d(information, torch.ones(1, 1, window, window), stride=stride)
    covers = F.conv_transpose2d(torch.ones_like(information), torch.ones(1, 1, window, window), stride=stride)
    mean = spread / covers.clamp_min(1)
    return F.pad(mean, (0, width - mean.shape[-1], 0, height - mean.shape[-2]), mode="replicate")


def heterogeneity(images: torch.Tensor, qualities: tuple[int, ...] = (60, 75, 90), box: int = 5) -> torch.Tensor:
    """B x 1 x H x W spatial heterogeneity: the JPEG ghost, the local mean squared difference
    between the image and its recompression, averaged over the qualities."""
    maps = [(images - jpeg_roundtrip(images, quality)).square().mean(1, keepdim=True) for quality in qualities]
    return F.avg_pool2d(torch.stack(maps).mean(0), box, 1, box // 2, count_include_pad=False)


def fused_map(images: torch.Tensor, independence_scale: float, heterogeneity_scale: float) -> torch.Tensor:
    """B x 1 x H x W: the equal-weight mean of the two maps, each divided by its scale (no gradient)."""
    with torch.no_grad():
        return 0.5 * independence(images) / independence_scale + 0.5 * heterogeneity(images) / heterogeneity_scale


def calibrate_levels(clean_images: torch.Tensor, share: float, scale_quantile: float = 0.99) -> PADLevels:
    """PAD's levels from N x 3 x H x W clean training renders: each map's scale is its
    `scale_quantile` over their pixels, and the threshold the fused level that `share` of their
    pixels exceed. No patch is needed, as PAD's own premise has it."""
    if not 0.0 < share < 1.0 or not 0.0 < scale_quantile <= 1.0:
        raise ConfigError(f"PAD's share must lie in (0, 1) and its scale quantile in (0, 1], got {share}, "
                          f"{scale_quantile}")
    with torch.no_grad():
        scales = [float(torch.quantile(part(clean_images).flatten(), scale_quantile))
                  for part in (independence, heterogeneity)]
        fused = fused_map(clean_images, *scales)
        return PADLevels(*scales, float(torch.quantile(fused.flatten(), 1.0 - share)))


def morphological_clean(mask: torch.Tensor, size: int = 3) -> torch.Tensor:
    """B x 1 x H x W {0, 1} mask opened (specks smaller than `size` go) and then closed (gaps
    smaller than `size` fill), with square structuring elements."""
    def dilate(m: torch.Tensor) -> torch.Tensor:
        return F.max_pool2d(m, size, 1, size // 2)

    def erode(m: torch.Tensor) -> torch.Tensor:
        return 1 - dilate(1 - m)

    return erode(dilate(dilate(erode(mask))))


def locate_patch(images: torch.Tensor, levels: PADLevels) -> torch.Tensor:
    """B x 1 x H x W {0, 1} float mask of the pixels PAD takes for a patch (no gradient)."""
    fused = fused_map(images, levels.independence_scale, levels.heterogeneity_scale)
    return morphological_clean((fused > levels.threshold).float())


class PAD(Undefended):
    """The backbone on the first view with the pixels PAD locates set to zero; BPDA for gradients.

    Attributes:
        levels: the maps' scales and the fused map's threshold (`PADLevels`).
    """

    name = "pad"

    def __init__(self, body: Embodiment, levels: PADLevels) -> None:
        super().__init__(body)
        if min(levels) <= 0.0:
            raise ConfigError(f"PAD's scales and threshold must be positive, got {tuple(levels)}")
        self.levels = PADLevels(*levels)

    def preprocess(self, images: torch.Tensor) -> torch.Tensor:
        with torch.no_grad():
            removed = images * (1 - locate_patch(images, self.levels))
        return straight_through(removed, images)
