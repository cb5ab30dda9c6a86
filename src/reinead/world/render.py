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

Each stage is a module of its own, and this one chains them: `fragments` (the settings and the
frozen data between the stages), `rasterize` (ray casting and the compiled interpolation),
`follow` (the camera's gradient) and `shade` (the torch stages).

Shapes: B scenes, R = image size x supersample pixels per side, N = R * R samples per
scene, S samples that hit over the batch, T x T object textures, h x w patch textures,
L x T x T layers of the surroundings' textures.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import torch

from reinead.errors import ConfigError
from reinead.world.camera import Camera
from reinead.world.follow import follow_camera
from reinead.world.fragments import RenderOutput, RenderSettings
from reinead.world.rasterize import rasterize
from reinead.world.scene import Scene
from reinead.world.shade import constant_texels, shade, textures_for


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
        # again (64 views: 1,500 faults a render, commit 4948c93).
        batch, samples = len(scenes), (self.camera.image_size * self.settings.supersample) ** 2
        frame = np.empty((6 if draw else 3) * batch * samples, np.float32)
        masks = frame[:3 * batch * samples].reshape(3, batch, samples)
        canvas = frame[3 * batch * samples:].reshape(batch, 3, samples) if draw else None
        if draw:
            textures = None
        elif object_textures is None:
            textures = scene_textures(scenes)
        else:
            textures, texture_of = textures_for(object_textures, len(scenes), "object textures")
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
