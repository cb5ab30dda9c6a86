"""A render that follows the camera: the hits' texture lookups and shading recomputed in torch from
the camera state, so the image is differentiable in it (`Renderer.render(camera_gradient=True)`).

nvdiffrast's split: visibility (which triangle each sample sees) is the ray caster's constant, and
`interpolate`'s barycentrics carry the gradient. Here each hit's ray is cast again in torch from
the state and intersected with its own triangle, and the light fixed to the camera turns with it.
Silhouette edges carry no gradient (nvdiffrast without `antialias`).
"""

from __future__ import annotations

import torch

from reinead.autograd import straight_through
from reinead.errors import ConfigError
from reinead.world.camera import Camera, pixel_directions, rotations_torch
from reinead.world.fragments import Fragments, RenderSettings
from reinead.world.scene import at_barycentrics


def follow_camera(fragments: Fragments, states: torch.Tensor, camera: Camera,
                  settings: RenderSettings) -> tuple[torch.Tensor, torch.Tensor]:
    """The hits' texture lookups (S x 2) and shading (S x C), differentiable in the B x 2 camera
    states (degrees): each hit's ray is cast again in torch from the state and intersected with
    its triangle (Moller-Trumbore, whose (u, v) are Embree's barycentrics), and the light turns
    with the camera. The values are the fragments' own (the ray caster's, exactly: the torch
    ones only lend their gradient), so a render that follows the camera shows the same image."""
    tables = fragments.tables
    if tables is None:
        raise ConfigError("the fragments were rasterized without their hit tables: pass tables=True")
    scene = torch.from_numpy(fragments.scene)
    # S x 3 x 3; index_select, whose gradient sums each scene's hits in a fixed order (advanced
    # indexing's accumulates them across threads in whatever order they finish)
    rotation = rotations_torch(states.to(torch.float32)).index_select(0, scene)
    local = torch.from_numpy(pixel_directions(camera, camera.image_size * settings.supersample)[tables.pixel])
    direction = torch.einsum("sij,sj->si", rotation, local.to(torch.float32))
    origin = -camera.distance * rotation[:, :, 2]
    positions = torch.from_numpy(tables.positions)
    corner, edge1, edge2 = positions[:, 0:3], positions[:, 3:6], positions[:, 6:9]
    p = torch.cross(direction, edge2, dim=1)
    inverse = 1.0 / (edge1 * p).sum(1, keepdim=True)
    offset = origin - corner
    u = (offset * p).sum(1, keepdim=True) * inverse
    v = (direction * torch.cross(offset, edge1, dim=1)).sum(1, keepdim=True) * inverse
    planes = torch.from_numpy(tables.planes)
    grid = at_barycentrics(planes, u, v)
    light = torch.tensor(settings.light, dtype=torch.float32)
    lights = torch.einsum("sij,j->si", rotation, light / light.norm())
    lambert = (torch.from_numpy(tables.normals) * lights).sum(1, keepdim=True).clamp_min(0.0)
    shading = settings.ambient + (1.0 - settings.ambient) * lambert
    if tables.tints is not None:
        shading = shading * at_barycentrics(torch.from_numpy(tables.tints), u, v)
    return (straight_through(torch.from_numpy(fragments.grid), grid),
            straight_through(torch.from_numpy(fragments.shading), shading))
