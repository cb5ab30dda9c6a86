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
from functools import cache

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
        grid: B x N x 2 float32 texture lookup in grid_sample's [-1, 1], into the object
            texture where `patch_hit` is false and into the patch texture where it is true.
        shading: B x N x C float32 Lambert plus ambient light, times the vertex colour when
            a scene has one (C = 3; else C = 1), 0 on misses.
        depth: B x N float32 depth along the optical axis, 0 on misses.
    """

    hit: np.ndarray
    patch_hit: np.ndarray
    grid: np.ndarray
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


def face_shading(geometry: SceneGeometry, camera_position: np.ndarray, light: np.ndarray,
                 ambient: float) -> tuple[np.ndarray, np.ndarray]:
    """Lambert plus ambient light of every face seen from a camera position, and its side.

    A face is lit on the side the camera sees: for a planar triangle that side is the same
    at every point, so it is decided once per face (open meshes are lit on both sides).

    Returns:
        F float32 light, and F bool: the camera sees the side the normal points to.
    """
    normals = geometry.face_normals
    facing = np.sign(((camera_position - geometry.face_points) * normals).sum(axis=1))
    lambert = np.clip(facing * (normals @ light), 0.0, None)
    return (ambient + (1.0 - ambient) * lambert).astype(np.float32), facing > 0


def interpolate(geometry: SceneGeometry, hits: Hits, shading: np.ndarray, front: np.ndarray,
                out: Fragments, row: int) -> None:
    """Barycentric interpolation of one scene's hits into row `row` of `out`.

    Only the samples that hit are computed (the background keeps the zeros `out` starts
    with), and the row is written in place, so the worker threads share one batch. The
    patch is printed on its front only: where a sticker that overhangs the object is seen
    from behind, its back takes the object's texture and is not counted as patch.
    """
    index = np.flatnonzero(hits.face_index >= 0)
    face = hits.face_index[index]
    u, v = hits.barycentric[index, :1], hits.barycentric[index, 1:]
    planes = geometry.grid_planes[face]
    out.hit[row, index] = True
    out.patch_hit[row, index] = (face >= geometry.object_faces) & front[face]
    out.grid[row, index] = planes[:, 0:2] + u * planes[:, 2:4] + v * planes[:, 4:6]
    light = shading[face][:, None]
    if geometry.tint_planes is not None:
        tints = geometry.tint_planes[face]
        light = light * (tints[:, 0:3] + u * tints[:, 3:6] + v * tints[:, 6:9])
    out.shading[row, index] = light
    out.depth[row, index] = hits.distance[index]


@cache
def _pixel_directions(camera: Camera, resolution: int) -> np.ndarray:
    """(R * R) x 3 camera-frame ray directions through the pixel centres, raster order."""
    cols, rows = np.meshgrid(np.arange(resolution) + 0.5, np.arange(resolution) + 0.5)
    pixels = np.stack([cols.ravel(), rows.ravel()], axis=1)
    _, directions = camera.pixel_rays(pixels, 0.0, 0.0, resolution)
    return directions


def rasterize(scenes: Sequence[Scene], states: np.ndarray, camera: Camera, settings: RenderSettings) -> Fragments:
    """Cast one ray per sample for every scene and interpolate what it hits (numpy stages).

    Each scene is one task on the worker threads (its rays, Embree, its interpolation),
    writing its own row of the batch's fragments.
    """
    local = _pixel_directions(camera, camera.image_size * settings.supersample)
    light_camera = np.asarray(settings.light, dtype=np.float64)
    light_camera = light_camera / np.linalg.norm(light_camera)
    geometries = [scene.geometry for scene in scenes]
    batch, samples = len(scenes), len(local)
    channels = 1 if all(g.tint_planes is None for g in geometries) else 3
    out = Fragments(
        hit=np.zeros((batch, samples), bool),
        patch_hit=np.zeros((batch, samples), bool),
        grid=np.zeros((batch, samples, 2), np.float32),
        shading=np.zeros((batch, samples, channels), np.float32),
        depth=np.zeros((batch, samples), np.float32),
    )

    def one(row: int) -> None:
        rotation = camera.rotation(*states[row])
        position = camera.position(*states[row])
        directions = local @ rotation.T.astype(np.float32)
        origins = np.broadcast_to(position.astype(np.float32), directions.shape)
        hits = geometries[row].caster.cast(origins, directions)
        shading, front = face_shading(geometries[row], position, rotation @ light_camera, settings.ambient)
        interpolate(geometries[row], hits, shading, front, out, row)

    list(worker_pool().map(one, range(batch)))
    return out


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
    side = round(samples**0.5)

    def planes(array: np.ndarray) -> torch.Tensor:  # B x N x C -> B x C x R x R
        tensor = torch.from_numpy(array).reshape(batch, side, side, -1)
        return tensor.permute(0, 3, 1, 2).float()

    hit = planes(fragments.hit[..., None])
    patch = planes(fragments.patch_hit[..., None])
    lookup = {"mode": "bilinear", "padding_mode": "border", "align_corners": False}
    grid = torch.from_numpy(fragments.grid).reshape(batch, side, side, 2)
    albedo = F.grid_sample(_batched(object_textures, batch, "object textures"), grid, **lookup)
    if fragments.patch_hit.any():
        if patch_textures is None:
            raise ConfigError("the scenes carry patches: give their patch textures")
        patch_color = F.grid_sample(_batched(patch_textures, batch, "patch textures"), grid, **lookup)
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
    return torch.stack([scene.texture for scene in scenes])
