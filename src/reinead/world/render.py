"""The batched renderer: rasterize by ray casting, interpolate, texture, shade, resolve.

The split is nvdiffrast's. Visibility is found by Embree (`raycast`, one task per scene on
the worker threads), which is exact and fast on the CPU but has no gradient; interpolation
of the hit triangles' tables is plain numpy, vectorised over the whole batch and only over
the samples that hit something (the background costs nothing). Only the last stages run
in torch, where the gradient is needed: bilinear texture lookup of the object and patch
textures (`sample_bilinear`, grid_sample's arithmetic on the hit samples only), shading,
compositing over the background and the supersampling average. So the image is
differentiable with respect to both textures. Asked to (`camera_gradient`), it is also
differentiable in the camera state, as nvdiffrast's `interpolate` is: visibility (which triangle
each sample sees) stays the ray caster's constant, and the hit's barycentrics and the light fixed
to the camera are recomputed in torch from the state (`world.follow`), so the texture lookup
and the shading carry the camera's gradient. Silhouette edges carry none (nvdiffrast without
`antialias`): a sample that would change triangle contributes no gradient. A scene's
surroundings (the detection world's room and distractors, `surroundings`) are drawn from their
own texture layers, without gradient, and count in the image only: the masks and the depth are
the target's (object and patch).

Shapes: B scenes, R = image size x supersample pixels per side, N = R * R samples per
scene, S samples that hit over the batch, T x T object textures, h x w patch textures,
L x T x T layers of the surroundings' textures.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import torch
import torch.nn.functional as F

from reinead.errors import ConfigError
from reinead.world.camera import Camera, pixel_directions
from reinead.world.follow import HitTables, follow_camera
from reinead.world.raycast import Hits, worker_pool
from reinead.world.scene import Scene, SceneGeometry, at_barycentrics, corner_planes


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
    """The S samples of a batch whose ray hits a surface: the data between numpy and torch.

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
        depth: S float32 depth along the optical axis.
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
    depth: np.ndarray
    tables: HitTables | None = None

    def plane(self, values: np.ndarray | None = None) -> torch.Tensor:
        """B x 1 x R x R float32 image of per-hit values (1 where None), 0 on the background."""
        canvas = np.zeros(self.batch * self.samples, np.float32)
        canvas[self.index] = 1.0 if values is None else values
        side = round(self.samples**0.5)
        return torch.from_numpy(canvas).view(self.batch, 1, side, side)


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


def cast_rays(geometries: Sequence[SceneGeometry], rotations: np.ndarray, cameras: np.ndarray,
              local: np.ndarray) -> list[Hits]:
    """Embree hits of every scene's rays, one task per scene on the worker threads."""

    def cast(row: int) -> Hits:
        directions = local @ rotations[row].T.astype(np.float32)
        origins = np.broadcast_to(cameras[row].astype(np.float32), directions.shape)
        return geometries[row].caster.cast(origins, directions)

    return list(worker_pool().map(cast, range(len(geometries))))


def interpolate(geometries: Sequence[SceneGeometry], hits: Sequence[Hits], cameras: np.ndarray,
                lights: np.ndarray, ambient: float, tables: bool = False) -> Fragments:
    """Barycentric interpolation and shading of the batch's hits from the per-face tables.

    The scenes' tables are concatenated, so the batch is a handful of vectorised gathers
    over the rays that hit. A face is lit on the side the camera sees (for a planar
    triangle one side for all its points), so open meshes are lit on both sides; the patch
    is printed on its front only: where a sticker that overhangs the object is seen from
    behind, its back shows the object's texture and does not count as patch.

    Args:
        geometries: B scene geometries.
        hits: their B `Hits`, N rays each.
        cameras, lights: B x 3 camera positions and world directions towards the light.
        tables: also keep the hits' `HitTables`, for a render differentiable in the camera.
    """
    counts = np.array([len(g.face_normals) for g in geometries])
    offsets = np.concatenate([[0], np.cumsum(counts)[:-1]])
    faces = np.concatenate([h.face_index for h in hits])
    index = np.flatnonzero(faces >= 0)
    samples = len(hits[0].face_index)
    scene = index // samples
    local_face = faces[index]
    face = local_face + offsets[scene]
    u = np.concatenate([h.u for h in hits])[index, None]
    v = np.concatenate([h.v for h in hits])[index, None]
    normals = np.concatenate([g.face_normals for g in geometries])[face]
    positions = np.concatenate([g.position_planes for g in geometries])[face]
    facing = np.einsum("ij,ij->i", cameras[scene] - positions[:, 0:3], normals) > 0
    lambert = np.clip(np.where(facing, 1.0, -1.0) * np.einsum("ij,ij->i", normals, lights[scene]), 0.0, None)
    shading = (ambient + (1.0 - ambient) * lambert)[:, None]
    planes = np.concatenate([g.grid_planes for g in geometries])[face]
    grid = at_barycentrics(planes, u, v)
    tints = None
    if any(g.tint_planes is not None for g in geometries):
        white = corner_planes(np.ones((1, 3, 3), np.float32))
        tints = np.concatenate([np.broadcast_to(white, (n, 9)) if g.tint_planes is None else g.tint_planes
                                for g, n in zip(geometries, counts, strict=True)])[face]
        shading = shading * at_barycentrics(tints, u, v)
    object_faces = np.array([g.object_faces for g in geometries])
    layer = np.concatenate([g.face_layers for g in geometries])[face]
    patch = (local_face >= object_faces[scene]) & (layer < 0) & facing
    depth = np.concatenate([h.distance for h in hits])[index]
    kept = HitTables(index % samples, positions, planes, np.where(facing[:, None], normals, -normals), tints
                     ) if tables else None
    return Fragments(len(hits), samples, index, scene, grid.astype(np.float32), patch, layer,
                     shading.astype(np.float32), depth, kept)


def rasterize(scenes: Sequence[Scene], states: np.ndarray, camera: Camera, settings: RenderSettings,
              tables: bool = False) -> Fragments:
    """Cast one ray per sample for every scene and interpolate what it hits (numpy stages); with
    `tables`, keep what `follow_camera` needs."""
    local = pixel_directions(camera, camera.image_size * settings.supersample)
    rotations = np.stack([camera.rotation(yaw, pitch) for yaw, pitch in states])
    cameras = np.stack([camera.position(yaw, pitch) for yaw, pitch in states])
    geometries = [scene.geometry for scene in scenes]
    hits = cast_rays(geometries, rotations, cameras, local)
    light = np.asarray(settings.light, dtype=np.float64)
    lights = rotations @ (light / np.linalg.norm(light))
    return interpolate(geometries, hits, cameras, lights, settings.ambient, tables)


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


def _textures_for(textures: torch.Tensor, batch: int, name: str) -> tuple[torch.Tensor, torch.Tensor | None]:
    """K x h x w x 3 texels (channels last) of 3 x h x w or B x 3 x h x w textures, and the
    texture index of each scene (None: one texture shared by all)."""
    if textures.dim() == 3 and textures.shape[0] == 3:
        return textures.permute(1, 2, 0)[None], None
    if textures.dim() == 4 and textures.shape[0] == batch and textures.shape[1] == 3:
        return textures.permute(0, 2, 3, 1), torch.arange(batch)
    raise ConfigError(f"{name} must be 3 x h x w or {batch} x 3 x h x w, got {tuple(textures.shape)}")


def shade(fragments: Fragments, object_textures: tuple[torch.Tensor, torch.Tensor],
          patch_textures: torch.Tensor | None, settings: RenderSettings,
          surroundings: tuple[torch.Tensor, torch.Tensor] | None = None,
          followed: tuple[torch.Tensor, torch.Tensor] | None = None) -> RenderOutput:
    """Texture lookup, shading and compositing in torch, then the supersampling average.

    Args:
        fragments: the batch's hits.
        object_textures: K x T x T x 3 texels and the B indices of each scene's texture.
        patch_textures: 3 x h x w (shared) or B x 3 x h x w.
        settings: shading, background and supersampling.
        surroundings: L x T x T x 3 texels of the surroundings' layers and the B indices of
            each scene's first layer (`surroundings_textures`), or None when no scene has any.
        followed: the hits' lookups and shading from `follow_camera`, differentiable in the
            camera, in place of the fragments' constants (None: those).
    """
    textures, texture_of = object_textures
    scene = torch.from_numpy(fragments.scene)
    grid, shading = followed or (torch.from_numpy(fragments.grid), torch.from_numpy(fragments.shading))
    color = sample_bilinear(textures, texture_of[scene], grid)
    if fragments.patch.any():
        if patch_textures is None:
            raise ConfigError("the scenes carry patches: give their patch textures")
        patches, patch_of = _textures_for(patch_textures, fragments.batch, "patch textures")
        on_patch = torch.from_numpy(np.flatnonzero(fragments.patch))
        which = torch.zeros_like(on_patch) if patch_of is None else scene[on_patch]
        color = color.index_put((on_patch,), sample_bilinear(patches, which, grid[on_patch]))
    around = fragments.layer >= 0
    if around.any():
        layers, first = surroundings
        on_around = torch.from_numpy(np.flatnonzero(around))
        which = first[scene[on_around]] + torch.from_numpy(fragments.layer[around])
        color = color.index_put((on_around,), sample_bilinear(layers, which, grid[on_around]))
    color = color * shading
    background = torch.tensor(settings.background, dtype=torch.float32)
    canvas = background.expand(fragments.batch * fragments.samples, 3)
    canvas = canvas.index_put((torch.from_numpy(fragments.index),), color)
    side = round(fragments.samples**0.5)
    image = canvas.view(fragments.batch, side, side, 3).permute(0, 3, 1, 2)
    target = (~around).astype(np.float32)
    hit, depth = fragments.plane(target), fragments.plane(fragments.depth * target)
    patch = fragments.plane(fragments.patch.astype(np.float32))
    factor = settings.supersample
    if factor > 1:
        coverage = F.avg_pool2d(hit, factor)
        depth = F.avg_pool2d(depth, factor) / coverage.clamp_min(1e-6)
        return RenderOutput(F.avg_pool2d(image, factor), coverage, F.avg_pool2d(patch, factor), depth)
    return RenderOutput(image.contiguous(), hit, patch, depth)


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
        camera_gradient: bool = False,
    ) -> RenderOutput:
        """Render the scenes.

        Args:
            scenes: B scenes; those with a patch need a patch texture.
            states: B x 2 camera states (yaw, pitch) in degrees.
            patch_textures: 3 x h x w (shared) or B x 3 x h x w, values in [0, 1].
            object_textures: B x 3 x T x T replacing the scenes' own textures (an attack on
                the object's texture passes them with requires_grad), or None.
            camera_gradient: make the image differentiable in `states` too (a tensor then),
                inside triangles (`follow_camera`); the image is the same.
        """
        if camera_gradient and not isinstance(states, torch.Tensor):
            raise ConfigError("a render differentiable in the camera needs the states as a torch tensor")
        tensor = states
        states = np.asarray(torch.as_tensor(states).detach().cpu(), dtype=np.float64).reshape(-1, 2)
        if len(states) != len(scenes):
            raise ConfigError(f"got {len(scenes)} scenes but {len(states)} states")
        if object_textures is None:
            textures = scene_textures(scenes)
        else:
            textures, texture_of = _textures_for(object_textures, len(scenes), "object textures")
            textures = (textures, torch.zeros(len(scenes), dtype=torch.long) if texture_of is None else texture_of)
        fragments = rasterize(scenes, states, self.camera, self.settings, tables=camera_gradient)
        followed = (follow_camera(fragments, tensor.reshape(-1, 2).cpu(), self.camera, self.settings)
                    if camera_gradient else None)
        return shade(fragments, textures, patch_textures, self.settings, surroundings_textures(scenes), followed)


def to_uint8(images: torch.Tensor) -> torch.Tensor:
    """... x 3 x H x W floats in [0, 1] as ... x H x W x 3 uint8 pixels (for observations and pictures)."""
    return (images.detach().movedim(-3, -1) * 255.0).round().clamp(0, 255).to(torch.uint8)


def scene_textures(scenes: Sequence[Scene]) -> tuple[torch.Tensor, torch.Tensor]:
    """The distinct object textures of the scenes (K x T x T x 3 texels) and each scene's
    index into them: a scene seen from many views is stacked once."""
    slots: dict[int, int] = {}
    which = [slots.setdefault(id(scene.texture), len(slots)) for scene in scenes]
    distinct = {id(scene.texture): scene.texture for scene in scenes}
    return torch.stack(list(distinct.values())), torch.tensor(which)


def surroundings_textures(scenes: Sequence[Scene]) -> tuple[torch.Tensor, torch.Tensor] | None:
    """The distinct surroundings' texture layers of the scenes (L x T x T x 3, no gradient) and
    the index of each scene's first layer, or None when no scene has surroundings."""
    if all(scene.surroundings is None for scene in scenes):
        return None
    first: dict[int, int] = {}
    stacks = []
    for scene in scenes:
        around = scene.surroundings
        if around is not None and id(around) not in first:
            first[id(around)] = sum(len(stack) for stack in stacks)
            stacks.append(torch.from_numpy(around.textures))
    if len({stack.shape[1:] for stack in stacks}) > 1:
        raise ConfigError("the surroundings of a batch must share one texture size")
    which = [0 if scene.surroundings is None else first[id(scene.surroundings)] for scene in scenes]
    return torch.cat(stacks), torch.tensor(which)
