"""The data between the renderer's stages: its settings, the hits of a batch and the rendered batch.

`rasterize` makes the `Fragments` (with their `HitTables` when the camera's gradient is wanted),
`follow` and `shade` read them, and `shade` returns a `RenderOutput`. Frozen dataclasses, as
PyTorch3D's: each stage is a plain function of them (`render` chains the stages).

Shapes: B scenes, N samples per scene, S samples that hit over the batch.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from reinead.errors import ConfigError


@dataclass(frozen=True)
class RenderSettings:
    """How images look.

    Attributes:
        supersample: samples per pixel side (1 = none); the image is their average.
        ambient: share of the light that reaches every surface, in [0, 1].
        light: direction towards a light fixed to the camera, in camera coordinates (x left,
            y up, z forward: above and left of the lens), so every view is lit alike.
        background: RGB colour where no ray hits, in [0, 1].
    """

    supersample: int = 1
    ambient: float = 0.45
    light: tuple[float, float, float] = (0.4, 0.6, -1.0)
    background: tuple[float, float, float] = (0.82, 0.82, 0.82)

    def __post_init__(self) -> None:
        if self.supersample < 1:
            raise ConfigError(f"supersample must be at least 1, got {self.supersample}")
        if not 0.0 <= self.ambient <= 1.0:
            raise ConfigError(f"ambient light must lie in [0, 1], got {self.ambient}")


@dataclass(frozen=True)
class HitTables:
    """What the camera's gradient needs of the S hits (`follow_camera`).

    Attributes:
        pixel: S int64 the hit's sample in its scene's raster (its ray in the camera frame).
        positions: S x 9 float32 `corner_planes` of the hit face's corner positions.
        planes: S x 6 float32 the hit face's texture-coordinate planes.
        normals: S x 3 float32 the face's normal on the side the camera sees.
        tints: S x 9 float32 the face's vertex-colour planes, or None when no scene has any.
    """

    pixel: np.ndarray
    positions: np.ndarray
    planes: np.ndarray
    normals: np.ndarray
    tints: np.ndarray | None


@dataclass(frozen=True)
class Fragments:
    """The S samples of a batch whose ray hits a surface (with a canvas, only the patch's: the
    others are drawn there), the data between numpy and torch.

    Attributes:
        batch, samples: B scenes of N samples each.
        index: S int64 position of each hit among the B * N samples (scene-major, raster order).
        scene: S int64 the scene of each hit.
        grid: S x 2 float32 texture lookup in grid_sample's [-1, 1], into the patch texture
            where `patch` is true, the surroundings' layer where `layer` >= 0 and into the
            object texture elsewhere.
        patch: S bool, the hit is the front of the patch.
        layer: S int64 the hit's layer of its scene's surroundings textures, -1 on the target.
        shading: S x C float32 Lambert plus ambient light, times the vertex colour when a
            scene has one (C = 3; else C = 1).
        masks: 3 x B x N float32 per sample: the target's (object's and patch's) coverage, the
            visible patch's, the target's depth; 0 elsewhere (surroundings do not count).
        tables: the hits' tables for the camera's gradient, when they were asked for.
    """

    batch: int
    samples: int
    index: np.ndarray
    scene: np.ndarray
    grid: np.ndarray
    patch: np.ndarray
    layer: np.ndarray
    shading: np.ndarray
    masks: np.ndarray
    tables: HitTables | None = None


@dataclass(frozen=True)
class RenderOutput:
    """A rendered batch, all float32 torch tensors.

    Attributes:
        image: B x 3 x H x W in [0, 1], differentiable with respect to the textures; it
            shows the surroundings too.
        object_mask: B x 1 x H x W share of each pixel covered by the object (the target)
            or its patch; surroundings do not count.
        patch_mask: B x 1 x H x W share of each pixel covered by the visible patch.
        depth: B x 1 x H x W mean depth of the object's and patch's covered samples, 0 elsewhere.
    """

    image: torch.Tensor
    object_mask: torch.Tensor
    patch_mask: torch.Tensor
    depth: torch.Tensor
