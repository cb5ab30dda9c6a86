"""Segment and complete, SAC (Liu et al. 2022): segment the patch, complete its shape, black it out.

SAC's segmenter finds the patch pixels; because a raw mask misses parts of a patch (and an
attacker can aim for exactly that), its "shape completion" grows the detected region into
the shape a patch has (a square in the original) before removing it; the paper notes that
this completion can occlude much of the object (section 4.4). The completion here is a rule,
not the original's learned completion network (a documented simplification): every
connected region of the thresholded mask (8-connectivity) smaller than `min_area` pixels is
dropped as a speck, and every remaining one is completed to its bounding box grown by
`margin` pixels. The removed pixels are set to zero (black). "sac" uses the
segmenter trained on Gaussian-noise patches, "sac_dagger" the one trained on EoT patches;
adaptive attacks pass the threshold and the completion by a straight-through estimator.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F

from reinead.defenses.base import Embodiment
from reinead.defenses.segmentation import SegmentAndRemove
from reinead.errors import ConfigError
from reinead.models.segmenter import PatchSegmenter


def label_regions(mask: torch.Tensor) -> torch.Tensor:
    """B x H x W int64 labels of the 8-connected regions of a B x 1 x H x W bool mask: 0 off the
    mask, and on it the largest raster index (1-based) among the pixels of the pixel's region.

    Every pixel starts with its own index and takes the 3 x 3 maximum within the mask until
    nothing changes, which takes as many rounds as the longest path inside a region."""
    batch, _, height, width = mask.shape
    on = mask.float()
    index = torch.arange(1, height * width + 1, device=mask.device, dtype=torch.float32).view(1, 1, height, width)
    labels = index * on
    while True:
        grown = F.max_pool2d(labels, 3, stride=1, padding=1) * on
        if torch.equal(grown, labels):
            return labels.view(batch, height, width).long()
        labels = grown


def complete_to_boxes(mask: torch.Tensor, min_area: int, margin: int) -> torch.Tensor:
    """B x 1 x H x W bool union of the bounding boxes (grown by `margin`, clipped to the image)
    of the mask's 8-connected regions of at least `min_area` pixels."""
    batch, _, height, width = mask.shape
    labels = label_regions(mask).view(batch, height * width)
    on = labels > 0
    keys = (labels + torch.arange(batch, device=mask.device)[:, None] * (height * width + 1))[on]
    pixel = torch.arange(height * width, device=mask.device).expand(batch, -1)[on]
    rows, cols = pixel // width, pixel % width
    regions, region_of, areas = torch.unique(keys, return_inverse=True, return_counts=True)

    def extreme(values: torch.Tensor, reduce: str, start: int) -> torch.Tensor:
        initial = torch.full(regions.shape, start, device=mask.device, dtype=values.dtype)
        return initial.scatter_reduce(0, region_of, values, reduce, include_self=False)

    top = (extreme(rows, "amin", height) - margin).clamp_min(0)
    bottom = (extreme(rows, "amax", -1) + margin).clamp_max(height - 1)
    left = (extreme(cols, "amin", width) - margin).clamp_min(0)
    right = (extreme(cols, "amax", -1) + margin).clamp_max(width - 1)
    r = torch.arange(height, device=mask.device).view(1, height, 1)
    c = torch.arange(width, device=mask.device).view(1, 1, width)
    boxes = ((r >= top.view(-1, 1, 1)) & (r <= bottom.view(-1, 1, 1)) & (c >= left.view(-1, 1, 1))
             & (c <= right.view(-1, 1, 1)) & (areas >= min_area).view(-1, 1, 1))
    image_of = regions // (height * width + 1)
    covered = torch.zeros(batch, height, width, device=mask.device).index_add_(0, image_of, boxes.float())
    return (covered > 0)[:, None]


class SAC(SegmentAndRemove):
    """The backbone on the first view with each segmented region completed to its box and zeroed.

    Args (beyond `SegmentAndRemove`'s):
        min_area: regions of fewer pixels are specks, not patches, and are dropped.
        margin: pixels each box grows by on every side, for the patch's border.
    """

    names = ("sac", "sac_dagger")

    def __init__(self, body: Embodiment,
                 segmenter: PatchSegmenter, name: str = "sac", threshold: float = 0.5, min_area: int = 8,
                 margin: int = 1) -> None:
        super().__init__(body, segmenter, name, threshold)
        if min_area < 1 or margin < 0:
            raise ConfigError(f"SAC needs min_area >= 1 and margin >= 0, got {min_area} and {margin}")
        self.min_area, self.margin = min_area, margin

    def region(self, detected: torch.Tensor) -> torch.Tensor:
        return complete_to_boxes(detected, self.min_area, self.margin)

    def fill(self, images: torch.Tensor) -> torch.Tensor:
        """Zero (black): SAC removes the completed region by masking it out."""
        return torch.zeros((), device=images.device, dtype=images.dtype)
