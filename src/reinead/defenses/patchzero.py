"""PatchZero (Xu et al. 2023): segment the patch at pixel level and repaint it with the mean colour.

PatchZero's detector marks the adversarial pixels one by one; they are "zeroed out", that
is repainted with a mean pixel value, so the backbone sees a flat, uninformative region
instead of the adversarial pattern. There is no shape completion: the removed region is the
thresholded mask itself. The paper reuses SAC's segmenter for PZ (appendix C.4): "pz" with
the segmenter trained on Gaussian-noise patches, "pz_dagger" with the one trained on EoT
patches. Adaptive attacks pass the threshold by a straight-through estimator.
"""

from __future__ import annotations

import torch

from reinead.defenses.base import Embodiment
from reinead.defenses.segmentation import SegmentAndRemove
from reinead.models.segmenter import PatchSegmenter


class PatchZero(SegmentAndRemove):
    """The backbone on the first view with the segmented pixels repainted in the image's mean
    colour (our choice of mean: per image, over all its pixels, rather than a dataset mean)."""

    names = ("pz", "pz_dagger")

    def __init__(self, body: Embodiment,
                 segmenter: PatchSegmenter, name: str = "pz", threshold: float = 0.5) -> None:
        super().__init__(body, segmenter, name, threshold)

    def fill(self, images: torch.Tensor) -> torch.Tensor:
        """B x 3 x 1 x 1 mean colour of each image."""
        return images.mean(dim=(2, 3), keepdim=True)
