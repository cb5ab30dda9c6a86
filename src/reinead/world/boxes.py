"""The detection target's box in an image, from the renderer's `object_mask` (the target and its
patch, never the surroundings)."""

from __future__ import annotations

import torch

from reinead.errors import ConfigError


def boxes_from_mask(mask: torch.Tensor, threshold: float = 0.5) -> tuple[torch.Tensor, torch.Tensor]:
    """The bounding box of each image's mask (the detection target's box from `object_mask`).

    A pixel (row r, column c) spans [c, c + 1) x [r, r + 1), as in `Camera.project`, so the
    box (x0, y0, x1, y1) of the pixels whose value exceeds `threshold` holds all of them.

    Args:
        mask: B x 1 x H x W (or B x H x W) coverage in [0, 1].
        threshold: a pixel belongs to the mask where its value is above this.

    Returns:
        boxes: B x 4 float32 (x0, y0, x1, y1) in pixels, zeros where the mask is empty.
        present: B bool, the mask has a pixel above the threshold.
    """
    if mask.dim() == 4 and mask.shape[1] == 1:
        mask = mask[:, 0]
    if mask.dim() != 3:
        raise ConfigError(f"mask must be B x 1 x H x W or B x H x W, got {tuple(mask.shape)}")
    on = mask.detach() > threshold
    rows, cols = on.any(dim=2), on.any(dim=1)
    present = rows.any(dim=1)

    def span(hit: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        positions = torch.arange(hit.shape[1], device=hit.device)
        low = torch.where(hit, positions, hit.shape[1]).amin(dim=1)
        high = torch.where(hit, positions, -1).amax(dim=1) + 1
        return low, high

    (x0, x1), (y0, y1) = span(cols), span(rows)
    boxes = torch.stack([x0, y0, x1, y1], dim=1).float()
    return torch.where(present[:, None], boxes, torch.zeros_like(boxes)), present
