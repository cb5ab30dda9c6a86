"""The renderer's stages without gradient: rasterize by ray casting, then interpolate and shade.

Visibility is found by Embree (`raycast`), exact and fast on the CPU; the hit triangles' tables
are interpolated, shaded and (with a canvas) drawn by the compiled `interpolate` stage, both on
the worker threads, one scene each. What is left, with a gradient, is `shade`'s.

Shapes: B scenes, N samples per scene, S samples that hit over the batch.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from reinead.world.camera import Camera, pixel_directions
from reinead.world.fragments import Fragments, HitTables, RenderSettings
from reinead.world.interpolate import SceneFragments, scene_fragments
from reinead.world.raycast import map_shares
from reinead.world.scene import Scene, corner_planes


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
