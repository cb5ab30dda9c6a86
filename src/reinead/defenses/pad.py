"""PAD, patch-agnostic defense (Jing et al., CVPR 2024), a training-free passive baseline of the
paper's classification table.

PAD needs no patch examples: it locates a patch by two properties any adversarial patch has,
fuses them into one heat map, and removes what the map marks.

1. **Semantic independence** (`independence_map`): a patch's content has nothing to do with
   the scene around it. For windows of the grey-level image, the mutual information between a
   window's quantised pixels and each of its four neighbouring windows' (pixel by pixel, as a
   joint histogram) is averaged. As in the reference implementation, the normalised map itself
   is fused, high values marking the patch: estimated on a few dozen pixel pairs, this mutual
   information rises with the windows' entropy, which a dense adversarial pattern has most of,
   and it is zero on flat ground (a single grey level).
2. **Spatial heterogeneity** (`heterogeneity_map`): a patch was made elsewhere, so it compresses
   differently from the rest of the image. The squared difference between the image and its
   JPEG recompression, averaged over a neighbourhood, each map normalised, is averaged over a
   few qualities (the "JPEG ghost").
3. The two maps are averaged with equal weights (the reference's ratio 0.5), thresholded at a
   percentile of the image's values (80th, the reference's), cleaned by a morphological opening
   and closing, and the marked pixels are set to zero (black), as the reference removes them.

What stands in for what: the reference refines the thresholded map with SAM's segments
(keeping those that overlap it by IoU > 0.5); SAM needs downloaded weights, so the
morphological filtering alone gives the mask here. The reference's windows (8 pixels and up),
smoothing (17) and qualities (51 to 100 in steps of 1) are for photographs of hundreds of
pixels; ours are scaled to 64 x 64 renders: windows of 8 with stride 4, a 5 x 5 smoothing
box, qualities 60, 75 and 90. The locator is not differentiable, so the adaptive attack on
PAD uses BPDA (Athalye et al. 2018): the removed image forward, the identity backward.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F

from reinead.autograd import straight_through
from reinead.defenses.base import Embodiment, Undefended
from reinead.defenses.jpeg import jpeg_roundtrip
from reinead.defenses.lgs import LUMA
from reinead.errors import ConfigError

LEVELS = 16
"""Grey levels the windows' pixels are quantised to for their joint histograms."""


def _normalise(maps: torch.Tensor) -> torch.Tensor:
    """B x 1 x H x W maps each min-max normalised to [0, 1] (a flat map becomes zeros)."""
    low = maps.amin(dim=(2, 3), keepdim=True)
    high = maps.amax(dim=(2, 3), keepdim=True)
    return (maps - low) / (high - low).clamp_min(1e-12)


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


def independence_map(images: torch.Tensor, window: int = 8, stride: int = 4) -> torch.Tensor:
    """B x 1 x H x W semantic-independence map in [0, 1]: the normalised mean mutual information
    of each window with its neighbours one window left, right, up and down (those inside the
    image), spread back over the window's pixels; high marks the patch, as the reference fuses it."""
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
    mean = F.pad(mean, (0, width - mean.shape[-1], 0, height - mean.shape[-2]), mode="replicate")
    return _normalise(mean)


def heterogeneity_map(images: torch.Tensor, qualities: tuple[int, ...] = (60, 75, 90), box: int = 5) -> torch.Tensor:
    """B x 1 x H x W spatial heterogeneity in [0, 1]: the JPEG ghost, the local mean squared
    difference between the image and its recompression at each quality, normalised per image and
    averaged over the qualities."""
    maps = []
    for quality in qualities:
        difference = (images - jpeg_roundtrip(images, quality)).square().mean(1, keepdim=True)
        maps.append(_normalise(F.avg_pool2d(difference, box, 1, box // 2, count_include_pad=False)))
    return torch.stack(maps).mean(0)


def morphological_clean(mask: torch.Tensor, size: int = 3) -> torch.Tensor:
    """B x 1 x H x W {0, 1} mask opened (specks smaller than `size` go) and then closed (gaps
    smaller than `size` fill), with square structuring elements."""
    def dilate(m: torch.Tensor) -> torch.Tensor:
        return F.max_pool2d(m, size, 1, size // 2)

    def erode(m: torch.Tensor) -> torch.Tensor:
        return 1 - dilate(1 - m)

    return erode(dilate(dilate(erode(mask))))


def locate_patch(images: torch.Tensor, percentile: float = 80.0) -> torch.Tensor:
    """B x 1 x H x W {0, 1} float mask of the pixels PAD takes for a patch (no gradient)."""
    with torch.no_grad():
        fused = 0.5 * independence_map(images) + 0.5 * heterogeneity_map(images)
        threshold = torch.quantile(fused.flatten(1), percentile / 100, dim=1).view(-1, 1, 1, 1)
        return morphological_clean((fused > threshold).float())


class PAD(Undefended):
    """The backbone on the first view with the pixels PAD locates set to zero; BPDA for gradients.

    Attributes:
        percentile: the fused map's percentile above which a pixel is taken for the patch.
    """

    name = "pad"

    def __init__(self, body: Embodiment, percentile: float = 80.0) -> None:
        super().__init__(body)
        if not 0.0 < percentile < 100.0:
            raise ConfigError(f"PAD's percentile must lie in (0, 100), got {percentile}")
        self.percentile = percentile

    def preprocess(self, images: torch.Tensor) -> torch.Tensor:
        with torch.no_grad():
            removed = images * (1 - locate_patch(images, self.percentile))
        return straight_through(removed, images)
