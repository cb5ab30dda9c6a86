"""The renderer's stages with gradient, in torch: texture lookup, shading, compositing, resolve.

Bilinear lookup of the textures on the hit samples only (`sample_bilinear`, grid_sample's
arithmetic), shading, painting over the canvas or the background, and the supersampling average,
so the image is differentiable with respect to the textures (and the camera, with `follow`'s
lookups and shading).

Shapes: B scenes, N = R * R samples per scene, S samples that hit over the batch, h x w patch
textures.
"""

from __future__ import annotations

import numpy as np
import torch
import torch.nn.functional as F

from reinead.errors import ConfigError
from reinead.world.fragments import Fragments, RenderOutput, RenderSettings


def sample_bilinear(texels: torch.Tensor, which: torch.Tensor, grid: torch.Tensor) -> torch.Tensor:
    """S x C bilinear lookups, texture `which[s]` at `grid[s]`, as grid_sample computes them.

    The arithmetic of `F.grid_sample(mode="bilinear", padding_mode="border",
    align_corners=False)`, evaluated only where a ray hit, so the background costs nothing;
    differentiable with respect to `texels` (K x H x W x C, channels last).
    """
    count, height, width, channels = texels.shape
    flat = texels.reshape(count * height * width, channels)
    x = (((grid[:, 0] + 1.0) * width - 1.0) / 2.0).clamp(0, width - 1)
    y = (((grid[:, 1] + 1.0) * height - 1.0) / 2.0).clamp(0, height - 1)
    x0, y0 = x.floor(), y.floor()
    wx, wy = x - x0, y - y0
    x0, y0 = x0.long(), y0.long()
    x1, y1 = (x0 + 1).clamp(max=width - 1), (y0 + 1).clamp(max=height - 1)
    rows0, rows1 = which * height + y0, which * height + y1
    corners = torch.stack([rows0 * width + x0, rows0 * width + x1, rows1 * width + x0, rows1 * width + x1], 1)
    weights = torch.stack([(1 - wx) * (1 - wy), wx * (1 - wy), (1 - wx) * wy, wx * wy], 1)
    gathered = flat.index_select(0, corners.reshape(-1)).view(len(grid), 4, channels)
    return (gathered * weights[..., None]).sum(1)


def textures_for(textures: torch.Tensor, batch: int, name: str) -> tuple[torch.Tensor, torch.Tensor | None]:
    """K x h x w x 3 texels (channels last) of 3 x h x w or B x 3 x h x w textures, and the
    texture index of each scene (None: one texture shared by all)."""
    if textures.dim() == 3 and textures.shape[0] == 3:
        return textures.permute(1, 2, 0)[None], None
    if textures.dim() == 4 and textures.shape[0] == batch and textures.shape[1] == 3:
        return textures.permute(0, 2, 3, 1), torch.arange(batch)
    raise ConfigError(f"{name} must be 3 x h x w or {batch} x 3 x h x w, got {tuple(textures.shape)}")


def constant_texels(textures: torch.Tensor | None, batch: int) -> np.ndarray | None:
    """1 or B x h x w x 3 float32 texels of patch textures (a view of them) for the compiled stage
    to draw, where no gradient of them is wanted; None where one is (or there are none)."""
    if textures is None or (torch.is_grad_enabled() and textures.requires_grad):
        return None
    texels, _ = textures_for(textures, batch, "patch textures")
    return texels.detach().cpu().float().numpy()  # float32 already: a view, channels last by its strides


def shade(fragments: Fragments, object_textures: tuple[torch.Tensor, torch.Tensor] | None,
          patch_textures: torch.Tensor | None, settings: RenderSettings,
          surroundings: tuple[torch.Tensor, torch.Tensor] | None = None,
          followed: tuple[torch.Tensor, torch.Tensor] | None = None,
          canvas: np.ndarray | None = None) -> RenderOutput:
    """Texture lookup, shading and compositing in torch, then the supersampling average.

    Args:
        fragments: the batch's hits.
        object_textures: K x T x T x 3 texels and the B indices of each scene's texture (None
            with a `canvas`).
        patch_textures: 3 x h x w (shared) or B x 3 x h x w.
        settings: shading, background and supersampling.
        surroundings: L x T x T x 3 texels of the surroundings' layers and the B indices of
            each scene's first layer (`surroundings_textures`), or None when no scene has any
            (or with a `canvas`).
        followed: the hits' lookups and shading from `follow_camera`, differentiable in the
            camera, in place of the fragments' constants (None: those).
        canvas: B x 3 x N float32 with every hit but the patch's drawn (`rasterize`), which the
            patch's are painted over, in place; None: every hit is painted over the background.
    """
    grid, shading = followed or (torch.from_numpy(fragments.grid), torch.from_numpy(fragments.shading))
    scene = torch.from_numpy(fragments.scene)
    if canvas is None:
        textures, texture_of = object_textures
        color = sample_bilinear(textures, texture_of[scene], grid)
    else:  # the fragments are the patch's hits (`rasterize`)
        color = torch.zeros(len(fragments.index), 3)
    on_patch = np.flatnonzero(fragments.patch)
    if len(on_patch):
        if patch_textures is None:
            raise ConfigError("the scenes carry patches: give their patch textures")
        patches, patch_of = textures_for(patch_textures, fragments.batch, "patch textures")
        on_patch = torch.from_numpy(on_patch)
        which = torch.zeros_like(on_patch) if patch_of is None else scene[on_patch]
        color = color.index_put((on_patch,), sample_bilinear(patches, which, grid[on_patch]))
    on_around = np.flatnonzero(fragments.layer >= 0)
    if len(on_around):
        layers, first = surroundings
        which = first[scene[on_around]] + torch.from_numpy(fragments.layer[on_around])
        on_around = torch.from_numpy(on_around)
        color = color.index_put((on_around,), sample_bilinear(layers, which, grid[on_around]))
    image = _paint(fragments, color * shading, canvas, settings.background)
    side = round(fragments.samples**0.5)
    hit, patch, depth = torch.from_numpy(fragments.masks).view(3, fragments.batch, 1, side, side).unbind(0)
    factor = settings.supersample
    if factor > 1:
        coverage = F.avg_pool2d(hit, factor)
        depth = F.avg_pool2d(depth, factor) / coverage.clamp_min(1e-6)
        return RenderOutput(F.avg_pool2d(image, factor), coverage, F.avg_pool2d(patch, factor), depth)
    return RenderOutput(image, hit, patch, depth)


def _paint(fragments: Fragments, colors: torch.Tensor, canvas: np.ndarray | None,
           background: tuple[float, float, float]) -> torch.Tensor:
    """B x 3 x R x R image: the fragments' hits in their S x 3 `colors`, over the `canvas` (in
    place) or else over the background."""
    batch, samples = fragments.batch, fragments.samples
    if canvas is None:
        image = torch.tensor(background, dtype=torch.float32)[None, :, None].repeat(batch, 1, samples)
    else:
        image = torch.from_numpy(canvas)
    index = fragments.index
    channel_major = (index // samples * 3 * samples + index % samples)[None] + samples * np.arange(3)[:, None]
    image = image.view(-1).index_put_((torch.from_numpy(channel_major.reshape(-1)),), colors.T.reshape(-1))
    side = round(samples**0.5)
    return image.view(batch, 3, side, side)
