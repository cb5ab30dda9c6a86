"""JPEG compression (Dziugaite et al. 2016), a passive purification baseline of the paper.

Each observation is encoded and decoded as a JPEG at quality 75 (paper appendix, "JPEG
compression") before the backbone sees it: the quantisation of the DCT coefficients is meant
to wash out the high-frequency structure of an adversarial patch. The codec is not
differentiable, so its adaptive attack uses BPDA (Athalye et al. 2018, as the paper does):
the forward pass is the JPEG image, the backward pass is the identity.
"""

from __future__ import annotations

import io

import numpy as np
import torch
from PIL import Image

from reinead.autograd import straight_through
from reinead.defenses.base import Embodiment, Undefended
from reinead.errors import ConfigError
from reinead.world.render import to_uint8


def jpeg_roundtrip(images: torch.Tensor, quality: int) -> torch.Tensor:
    """B x 3 x H x W images in [0, 1] encoded and decoded as JPEG by Pillow (no gradient)."""
    decoded = []
    for pixels in to_uint8(images).cpu().numpy():
        buffer = io.BytesIO()
        Image.fromarray(pixels).save(buffer, format="JPEG", quality=quality)
        buffer.seek(0)
        decoded.append(np.asarray(Image.open(buffer).convert("RGB")))
    return torch.from_numpy(np.stack(decoded)).movedim(-1, -3).float().div(255.0).to(images.device)


class JPEG(Undefended):
    """The backbone on the JPEG-compressed first view; BPDA for gradients.

    Attributes:
        quality: the JPEG quality factor, 1 to 95 (Pillow's useful range); 75 in the paper.
    """

    name = "jpeg"

    def __init__(self, body: Embodiment, quality: int = 75) -> None:
        super().__init__(body)
        if not 1 <= quality <= 95:
            raise ConfigError(f"JPEG quality must lie in [1, 95], got {quality}")
        self.quality = quality

    def preprocess(self, images: torch.Tensor) -> torch.Tensor:
        return straight_through(jpeg_roundtrip(images, self.quality), images)
