"""The batched renderer: rasterize by ray casting, interpolate, texture, shade, resolve.

The split is nvdiffrast's. Visibility is found by Embree (`raycast`), which is exact and fast
on the CPU but has no gradient; interpolation of the hit triangles' tables is plain numpy,
per scene, on the worker threads. Only the last stages run in torch, where the gradient is
needed: texture lookup (`grid_sample`, bilinear) of the object texture and the patch
texture, Lambert plus ambient shading, compositing over the background and the
supersampling average. So the image is differentiable with respect to both textures,
while the geometry (where each pixel lands) is a constant of the render.

Shapes: B scenes, R = image size x supersample pixels per side, N = R * R samples per
scene, T x T object textures, h x w patch textures.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import torch
import torch.nn.functional as F

from reinead.errors import ConfigError
from reinead.world.camera import Camera
from reinead.world.raycast import Hits, worker_pool
from reinead.world.scene import Scene, SceneGeometry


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
class Fragments:
    """What every sample sees, the data between the numpy stages and the torch stages.

    Attributes:
        hit: B x N bool, the ray hits the object or the patch.
        patch_hit: B x N bool, the ray's first hit is the patch.
        object_grid: B x N x 2 float32 object-texture lookup in grid_sample's [-1, 1].
        patch_grid: B x N x 2 float32 patch-texture lookup in [-1, 1].
        shading: B x N x 3 float32 Lambert plus ambient light times vertex colour, 0 on misses.
        depth: B x N float32 depth along the optical axis, 0 on misses.
    """

    hit: np.ndarray
    patch_hit: np.ndarray
    object_grid: np.ndarray
    patch_grid: np.ndarray
    shading: np.ndarray
    depth: np.ndarray


@dataclass(frozen=True)
class RenderOutput:
    """A rendered batch, all float32 torch tensors.

    Attributes:
        image: B x 3 x H x W in [0, 1], differentiable with respect to the textures.
        object_mask: B x 1 x H x W share of each pixel covered by the object or its patch.
        patch_mask: B x 1 x H x W share of each pixel covered by the visible patch.
        depth: B x 1 x H x W mean depth of the covered samples, 0 on the background.
    """

    image: torch.Tensor
    object_mask: torch.Tensor
    patch_mask: torch.Tensor
    depth: torch.Tensor


def interpolate(
    geometry: SceneGeometry, hits: Hits, directions: np.ndarray, light: np.ndarray, ambient: float
) -> tuple[np.ndarray, ...]:
    """Barycentric interpolation and shading of one scene's N hits.

    Returns hit, patch_hit, object_grid, patch_grid, shading, depth as in `Fragments`, for
    one scene. Normals are flipped to face the ray, so open meshes are lit on both sides.
    """
    hit = hits.face_index >= 0
    face = np.where(hit, hits.face_index, 0)
    u, v = hits.barycentric[:, 0], hits.barycentric[:, 1]
    weights = np.stack([1.0 - u - v, u, v], axis=1)[:, :, None]
    grid = 2.0 * (weights * geometry.corner_uvs[face]).sum(axis=1) - 1.0
    tint = (weights * geometry.corner_tints[face]).sum(axis=1)
    normal = geometry.face_normals[face]
    facing = np.sign(-(normal * directions).sum(axis=1, keepdims=True))
    lambert = np.clip((normal * facing) @ light, 0.0, None)
    shade = (ambient + (1.0 - ambient) * lambert)[:, None] * tint * hit[:, None]
    patch_hit = hit & (face >= geometry.object_faces)
    object_grid = np.where(patch_hit[:, None], 0.0, grid).astype(np.float32)
    patch_grid = np.where(patch_hit[:, None], grid, 0.0).astype(np.float32)
    return hit, patch_hit, object_grid, patch_grid, shade.astype(np.float32), hits.distance


def rasterize(scenes: Sequence[Scene], states: np.ndarray, camera: Camera, settings: RenderSettings) -> Fragments:
    """Cast one ray per sample for every scene and interpolate what it hits (numpy stages)."""
    resolution = camera.image_size * settings.supersample
    origins, directions = camera.rays(states, resolution)
    light_camera = np.asarray(settings.light, dtype=np.float64)
    light_camera = light_camera / np.linalg.norm(light_camera)

    def one(index: int) -> tuple[np.ndarray, ...]:
        geometry = scenes[index].geometry
        hits = geometry.caster.cast(origins[index], directions[index])
        yaw, pitch = states[index]
        light = (camera.rotation(yaw, pitch) @ light_camera).astype(np.float32)
        return interpolate(geometry, hits, directions[index], light, settings.ambient)

    per_scene = list(worker_pool().map(one, range(len(scenes))))
    return Fragments(*(np.stack(column) for column in zip(*per_scene, strict=True)))


def _batched(texture: torch.Tensor, batch: int, name: str) -> torch.Tensor:
    if texture.dim() == 3:
        texture = texture.unsqueeze(0).expand(batch, -1, -1, -1)
    if texture.dim() != 4 or texture.shape[0] != batch or texture.shape[1] != 3:
        raise ConfigError(f"{name} must be 3 x h x w or {batch} x 3 x h x w, got {tuple(texture.shape)}")
    return texture


def shade(
    fragments: Fragments,
    object_textures: torch.Tensor,
    patch_textures: torch.Tensor | None,
    settings: RenderSettings,
) -> RenderOutput:
    """Texture lookup, shading and compositing in torch, then the supersampling average."""
    batch, samples = fragments.hit.shape
    side = int(round(samples**0.5))

    def planes(array: np.ndarray) -> torch.Tensor:  # B x N x C -> B x C x R x R
        tensor = torch.from_numpy(array).reshape(batch, side, side, -1)
        return tensor.permute(0, 3, 1, 2).float()

    hit = planes(fragments.hit[..., None])
    patch = planes(fragments.patch_hit[..., None])
    lookup = {"mode": "bilinear", "padding_mode": "border", "align_corners": False}
    grid = torch.from_numpy(fragments.object_grid).reshape(batch, side, side, 2)
    albedo = F.grid_sample(_batched(object_textures, batch, "object textures"), grid, **lookup)
    if fragments.patch_hit.any():
        if patch_textures is None:
            raise ConfigError("the scenes carry patches: give their patch textures")
        patch_grid = torch.from_numpy(fragments.patch_grid).reshape(batch, side, side, 2)
        patch_color = F.grid_sample(_batched(patch_textures, batch, "patch textures"), patch_grid, **lookup)
        albedo = albedo + patch * (patch_color - albedo)
    background = torch.tensor(settings.background, dtype=torch.float32).view(1, 3, 1, 1)
    image = background + hit * (planes(fragments.shading) * albedo - background)
    depth = planes(fragments.depth[..., None])
    factor = settings.supersample
    if factor > 1:
        coverage = F.avg_pool2d(hit, factor)
        depth = F.avg_pool2d(depth, factor) / coverage.clamp_min(1e-6)
        return RenderOutput(F.avg_pool2d(image, factor), coverage, F.avg_pool2d(patch, factor), depth)
    return RenderOutput(image, hit, patch, depth)


class Renderer:
    """Renders B scenes from B camera states in one call, differentiably in the textures."""

    def __init__(self, camera: Camera | None = None, settings: RenderSettings | None = None) -> None:
        self.camera = camera or Camera()
        self.settings = settings or RenderSettings()

    def render(
        self,
        scenes: Sequence[Scene],
        states: np.ndarray | torch.Tensor,
        patch_textures: torch.Tensor | None = None,
        object_textures: torch.Tensor | None = None,
    ) -> RenderOutput:
        """Render the scenes.

        Args:
            scenes: B scenes; those with a patch need a patch texture.
            states: B x 2 camera states (yaw, pitch) in degrees.
            patch_textures: 3 x h x w (shared) or B x 3 x h x w, values in [0, 1].
            object_textures: B x 3 x T x T replacing the scenes' own textures (an attack on
                the object's texture passes them with requires_grad), or None.
        """
        states = np.asarray(torch.as_tensor(states).detach().cpu(), dtype=np.float64).reshape(-1, 2)
        if len(states) != len(scenes):
            raise ConfigError(f"got {len(scenes)} scenes but {len(states)} states")
        if object_textures is None:
            object_textures = stack_textures(scenes)
        fragments = rasterize(scenes, states, self.camera, self.settings)
        return shade(fragments, object_textures, patch_textures, self.settings)


def stack_textures(scenes: Sequence[Scene]) -> torch.Tensor:
    """B x 3 x T x T float32 tensor of the scenes' own object textures."""
    textures = np.stack([scene.asset.mesh.texture for scene in scenes])
    return torch.from_numpy(textures).permute(0, 3, 1, 2).contiguous()
