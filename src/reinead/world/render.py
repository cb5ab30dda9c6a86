"""The batched renderer: rasterize by ray casting, interpolate, texture, shade, resolve.

The split is nvdiffrast's. Visibility is found by Embree (`raycast`), which is exact and fast
on the CPU but has no gradient; interpolation of the hit triangles' tables, their shading and the
object texture's lookups are a compiled loop per scene (`interpolate`), run with the ray casting
on the worker threads, over only the samples that hit something; so are the patch's lookups when
no gradient of the patch is wanted (an observation). Only the last stages run in torch, where the
gradient is needed: bilinear texture lookup of the patch textures (and of the
surroundings' layers; of everything when the object texture or the camera is differentiated:
`sample_bilinear`, grid_sample's arithmetic on the hit samples only), shading, painting over the
objects' drawn hits and the background, and the supersampling average. So the image is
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
from reinead.world.interpolate import SceneFragments, scene_fragments
from reinead.world.raycast import map_shares
from reinead.world.scene import Scene, corner_planes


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


def cast_rays(scenes: Sequence[Scene], local: np.ndarray, rotations: np.ndarray, cameras: np.ndarray,
              lights: np.ndarray, settings: RenderSettings, masks: np.ndarray, canvas: np.ndarray | None,
              patches: np.ndarray | None = None) -> list[SceneFragments]:
    """Every scene's hits, interpolated and shaded, and their 3 x B x N `masks`, on the worker
    threads (`map_shares`): for each scene, the camera's rays turned into the world, Embree's ray
    casting and the compiled `interpolate` stage, none of which holds the GIL. With a
    `canvas` (B x 3 x N float32), each scene also draws its object's and its surroundings' hits
    there, and its patch's from `patches` (1 or B x h x w x 3 float32 texels) when they are given.

    Args:
        local: N x 3 float32 the rays' directions in the camera's frame; rotations: B x 3 x 3
            float64 the camera-to-world rotations; cameras, lights: B x 3 float64 the camera
            positions and the world directions towards the light.
    """
    background = np.asarray(settings.background, np.float32)
    turns = rotations.transpose(0, 2, 1).astype(np.float32)

    def cast(row: int) -> SceneFragments:
        geometry = scenes[row].geometry
        hits = geometry.caster.cast(np.broadcast_to(cameras[row].astype(np.float32), local.shape), local, turns[row])
        if canvas is None:
            return scene_fragments(geometry, hits, cameras[row], lights[row], settings.ambient, masks[:, row])
        around = scenes[row].surroundings
        return scene_fragments(geometry, hits, cameras[row], lights[row], settings.ambient, masks[:, row],
                               scenes[row].texture.numpy(), canvas[row], background,
                               None if around is None else around.textures,
                               None if patches is None else patches[0 if len(patches) == 1 else row])

    return map_shares(cast, len(scenes))


def hit_tables(scenes: Sequence[Scene], pieces: Sequence[SceneFragments]) -> HitTables:
    """What `follow_camera` needs of the batch's hits, gathered from each scene's face tables."""
    geometries = [scene.geometry for scene in scenes]
    positions = np.concatenate([g.position_planes[p.face] for g, p in zip(geometries, pieces, strict=True)])
    planes = np.concatenate([g.grid_planes[p.face] for g, p in zip(geometries, pieces, strict=True)])
    normals = np.concatenate([np.where(p.facing[:, None], g.face_normals[p.face], -g.face_normals[p.face])
                              for g, p in zip(geometries, pieces, strict=True)])
    tints = None
    if any(g.tint_planes is not None for g in geometries):
        white = corner_planes(np.ones((1, 3, 3), np.float32))
        tints = np.concatenate([np.broadcast_to(white, (len(p.face), 9)) if g.tint_planes is None
                                else g.tint_planes[p.face] for g, p in zip(geometries, pieces, strict=True)])
    return HitTables(np.concatenate([p.pixel for p in pieces]), positions, planes, normals, tints)


def rasterize(scenes: Sequence[Scene], states: np.ndarray, camera: Camera, settings: RenderSettings,
              tables: bool = False, canvas: np.ndarray | None = None, patches: np.ndarray | None = None,
              masks: np.ndarray | None = None) -> Fragments:
    """Cast one ray per sample for every scene and interpolate what it hits (the stages without
    gradient); with `tables`, keep what `follow_camera` needs; with a `canvas` (B x 3 x N float32),
    draw the objects' and the surroundings' hits there from their own textures, over the
    background, and keep only the patch's hits (none where its `patches` texels are given, which
    draw it there too: `constant_texels`). The masks are written into `masks` (3 x B x N float32)
    when it is given, else into a new array."""
    local = pixel_directions(camera, camera.image_size * settings.supersample)
    rotations = np.stack([camera.rotation(yaw, pitch) for yaw, pitch in states])
    cameras = -camera.distance * rotations[:, :, 2]  # Camera.position of each state
    light = np.asarray(settings.light, dtype=np.float64)
    lights = rotations @ (light / np.linalg.norm(light))
    masks = np.empty((3, len(scenes), len(local)), np.float32) if masks is None else masks
    pieces = cast_rays(scenes, local, rotations, cameras, lights, settings, masks, canvas, patches)
    samples = len(local)
    index = np.concatenate([p.pixel + row * samples for row, p in enumerate(pieces)])
    scene = np.repeat(np.arange(len(scenes)), [len(p.pixel) for p in pieces])
    channels = max(p.shading.shape[1] for p in pieces)
    shading = np.concatenate([np.broadcast_to(p.shading, (len(p.pixel), channels)) for p in pieces])
    return Fragments(len(scenes), samples, index, scene, np.concatenate([p.grid for p in pieces]),
                     np.concatenate([p.patch for p in pieces]), np.concatenate([p.layer for p in pieces]),
                     shading, masks,
                     hit_tables(scenes, pieces) if tables else None)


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


def constant_texels(textures: torch.Tensor | None, batch: int) -> np.ndarray | None:
    """1 or B x h x w x 3 float32 texels of patch textures (a view of them) for the compiled stage
    to draw, where no gradient of them is wanted; None where one is (or there are none)."""
    if textures is None or (torch.is_grad_enabled() and textures.requires_grad):
        return None
    texels, _ = _textures_for(textures, batch, "patch textures")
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
        patches, patch_of = _textures_for(patch_textures, fragments.batch, "patch textures")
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
        # The objects' and surroundings' lookups need no gradient: rasterize draws them on a canvas,
        # shade paints the patch over them; and the patch too where no gradient of it is wanted, so
        # that an observation's render runs no torch operation that would wake torch's OpenMP
        # workers (they would spin through the next render's ray casting: docs/results.md).
        draw = object_textures is None and not camera_gradient
        # The masks and the canvas in one buffer: the allocator keeps one of its size for the next
        # render where two of half of it went back to the system, to be faulted in page by page
        # again (64 views: 1,500 faults a render; session 25).
        batch, samples = len(scenes), (self.camera.image_size * self.settings.supersample) ** 2
        frame = np.empty((6 if draw else 3) * batch * samples, np.float32)
        masks = frame[:3 * batch * samples].reshape(3, batch, samples)
        canvas = frame[3 * batch * samples:].reshape(batch, 3, samples) if draw else None
        if draw:
            textures = None
        elif object_textures is None:
            textures = scene_textures(scenes)
        else:
            textures, texture_of = _textures_for(object_textures, len(scenes), "object textures")
            textures = (textures, torch.zeros(len(scenes), dtype=torch.long) if texture_of is None else texture_of)
        patches = constant_texels(patch_textures, len(scenes)) if draw else None
        fragments = rasterize(scenes, states, self.camera, self.settings, camera_gradient, canvas, patches, masks)
        followed = (follow_camera(fragments, tensor.reshape(-1, 2).cpu(), self.camera, self.settings)
                    if camera_gradient else None)
        surroundings = None if draw else surroundings_textures(scenes)
        return shade(fragments, textures, patch_textures, self.settings, surroundings, followed, canvas)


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
