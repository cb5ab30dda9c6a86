"""What SAC and PatchZero share: segment the patch, threshold, remove the pixels, backward by STE.

Both are passive input defenses (`Undefended` with `preprocess` overridden): a patch
segmenter marks the pixels it believes adversarial, the mask is thresholded at 0.5 (and,
for SAC, completed to the patch's shape), and the marked pixels are replaced by a fill
before the backbone sees the image. The threshold has no gradient, so adaptive attacks
differentiate through it with a straight-through estimator (Bengio et al. 2013), as the
paper does for SAC and PZ (appendix C.3): the forward pass uses the hard mask, the backward
pass the segmenter's probabilities, so gradients reach the patch texture through the
segmenter. The pixels the fill replaces would pass no gradient at all (their value no longer
depends on the image), which masks the gradient exactly where the patch is: an attack from
noise, detected and removed at once, would never learn what the backbone sees there. So the
backward pass also treats the fill as the identity on the image (BPDA, Athalye et al. 2018),
and the gradient reaches every pixel of the patch, removed or not, besides the segmenter.
"""

from __future__ import annotations

from abc import abstractmethod

import torch

from reinead.autograd import straight_through
from reinead.defenses.base import Embodiment, Undefended
from reinead.errors import ConfigError
from reinead.models.segmenter import PatchSegmenter


def fill_masked(images: torch.Tensor, mask: torch.Tensor, fill: torch.Tensor) -> torch.Tensor:
    """B x 3 x H x W images with the pixels where the B x 1 x H x W mask is 1 replaced by `fill`
    (anything broadcastable to the images), blended where the mask lies between 0 and 1."""
    return images * (1.0 - mask) + fill * mask


class SegmentAndRemove(Undefended):
    """The backbone on the first view after the segmented patch pixels are removed.

    Subclasses say how the thresholded mask becomes the removed region (`region`) and what
    replaces it (`fill`); `names` lists the names they may be reported under.

    Args:
        segmenter: a trained patch segmenter (see `reinead.train.segmenter`), kept frozen.
        name: the report's name, one of the class's `names` (the dagger name for a
            segmenter trained on EoT patches).
        threshold: probability above which a pixel counts as patch.
    """

    names: tuple[str, ...]

    def __init__(self, body: Embodiment,
                 segmenter: PatchSegmenter, name: str, threshold: float = 0.5) -> None:
        super().__init__(body)
        if name not in self.names:
            raise ConfigError(f"{type(self).__name__} is reported as {' or '.join(self.names)}, not {name!r}")
        if not 0.0 < threshold < 1.0:
            raise ConfigError(f"the segmentation threshold must lie in (0, 1), got {threshold}")
        self.segmenter, self.name, self.threshold = segmenter, name, threshold

    def region(self, detected: torch.Tensor) -> torch.Tensor:
        """B x 1 x H x W bool region to remove, from the B x 1 x H x W bool thresholded mask."""
        return detected

    @abstractmethod
    def fill(self, images: torch.Tensor) -> torch.Tensor:
        """What replaces the removed pixels, broadcastable to the B x 3 x H x W images."""

    def removal_mask(self, images: torch.Tensor) -> torch.Tensor:
        """B x 1 x H x W float mask of the pixels to remove (0 or 1), on the segmenter's device,
        with the straight-through gradient of the segmenter's probabilities."""
        probabilities = torch.sigmoid(self.segmenter(images))
        region = self.region(probabilities > self.threshold)
        return straight_through(region.to(probabilities.dtype), probabilities)

    def preprocess(self, images: torch.Tensor) -> torch.Tensor:
        """B x 3 x H x W images with the removal mask's pixels replaced by the fill; backward, the
        straight-through mask plus the identity through the replaced pixels (BPDA)."""
        images = images.to(self.segmenter.device)
        mask = self.removal_mask(images)
        return fill_masked(images, mask, self.fill(images)) + mask.detach() * (images - images.detach())
