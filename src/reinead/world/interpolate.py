"""Interpolation, shading and the constant texture lookups of one scene's hits, compiled.

The renderer's second stage (nvdiffrast's `interpolate`, with the texture lookups that need no
gradient folded in). For every ray that hit, it reads the hit face's tables (`SceneGeometry`) at
Embree's barycentrics: the texture coordinates, the vertex colours, Lambert plus ambient light on
the side the camera sees, and the bilinear lookup of the object's texture (or the surroundings'
layer, and the patch's where no gradient of it is wanted), which it draws, shaded, into the
scene's slice of the batch's image. What has a gradient (the patch's texels, or everything when
the camera or the object texture is differentiated) is left to torch (`shade.shade`), which
paints it over.

Why compiled (numba): in numpy these stages were some thirty passes over the batch's hits, each
allocating its temporary, and took about as long as the ray casting. One loop per scene reads each
face once, and it runs without the GIL on the worker threads, next to the other scenes' ray
casting (`rasterize.cast_rays`). The arithmetic is numpy's and `shade.sample_bilinear`'s, in the
same order and precision, so the images are the same (a test compares them to the torch path).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit

from reinead.world.raycast import Hits
from reinead.world.scene import SceneGeometry

NO_TINTS = np.zeros((0, 9), np.float32)
NO_TEXTURE = np.zeros((1, 1, 3), np.float32)
NO_IMAGE = np.zeros((3, 1), np.float32)
NO_BACKGROUND = np.zeros(3, np.float32)
NO_LAYERS = np.zeros((1, 1, 1, 3), np.float32)


@dataclass(frozen=True)
class SceneFragments:
    """The S hits of one scene's N rays, or only the patch's where the others were drawn
    (`Fragments` concatenates a batch of them).

    Attributes:
        pixel: S int64 the ray (sample) of each hit, in raster order.
        face: S int64 the hit face, in the scene's tables.
        facing: S bool the face's normal points towards the camera.
        grid: S x 2 float32 the hit's texture coordinates, in grid_sample's [-1, 1].
        patch: S bool the hit is the front of the patch.
        layer: S int64 the face's layer of the surroundings' textures, -1 on the target.
        shading: S x C float32 Lambert plus ambient light, times the vertex colours (C = 3 when
            the scene has them, else 1).
    """

    pixel: np.ndarray
    face: np.ndarray
    facing: np.ndarray
    grid: np.ndarray
    patch: np.ndarray
    layer: np.ndarray
    shading: np.ndarray


def scene_fragments(geometry: SceneGeometry, hits: Hits, camera: np.ndarray, light: np.ndarray, ambient: float,
                    masks: np.ndarray, texture: np.ndarray | None = None, canvas: np.ndarray | None = None,
                    background: np.ndarray | None = None, layers: np.ndarray | None = None,
                    patch: np.ndarray | None = None) -> SceneFragments:
    """Interpolate and shade a scene's hits, and write its `masks` (3 x N float32: the target's
    coverage, the visible patch's, the target's depth; 0 where they are not). With its object
    `texture` (T x T x 3 float32), also draw the object's hits into `canvas` (3 x N float32, the
    scene's slice of the batch's image), and its surroundings' hits from their texture `layers`
    (L x T x T x 3 float32, when it has surroundings), over `background` (3 float32) where no ray
    hits; the patch's hits are drawn from its `patch` texels (h x w x 3 float32) when they are given,
    else left as background, for torch to paint, and only they are returned (the drawn ones need
    nothing more, and the batch's main thread then gathers a few hits, not all).

    A face is lit on the side the camera sees (for a planar triangle one side for all its points),
    so open meshes are lit on both sides; the patch is printed on its front only: where a sticker
    that overhangs the object is seen from behind, its back shows the object's texture and does not
    count as patch.

    Args:
        camera, light: 3 float64 camera position and world direction towards the light.
    """
    tints = NO_TINTS if geometry.tint_planes is None else geometry.tint_planes
    draw = texture is not None
    fields = _scene_fragments(hits.face_index, hits.u, hits.v, hits.distance, geometry.grid_planes, tints,
                              geometry.face_normals, geometry.position_planes, geometry.face_layers,
                              geometry.object_faces, camera, light, ambient, masks, draw,
                              texture if draw else NO_TEXTURE, NO_LAYERS if layers is None else layers,
                              canvas if draw else NO_IMAGE, background if draw else NO_BACKGROUND,
                              draw and patch is not None, NO_TEXTURE if patch is None else patch)
    return SceneFragments(*fields)


@njit(nogil=True, cache=True)
def _scene_fragments(face_index, u, v, distance, grid_planes, tint_planes, normals, positions, layers, object_faces,
                     camera, light, ambient, masks, draw, texture, surroundings, image, background, draw_patch,
                     patch_texture):  # pragma: no cover - compiled
    """`scene_fragments`'s loop, its arguments unpacked into arrays for numba: a count of the hits,
    then one pass over the rays."""
    count = 0
    for ray in range(face_index.shape[0]):
        if face_index[ray] >= 0:
            count += 1
    channels = 3 if tint_planes.shape[0] > 0 else 1
    pixel = np.empty(count, np.int64)
    face = np.empty(count, np.int64)
    facing = np.empty(count, np.bool_)
    grid = np.empty((count, 2), np.float32)
    patch = np.empty(count, np.bool_)
    layer = np.empty(count, np.int64)
    shading = np.empty((count, channels), np.float32)
    hit = 0
    for ray in range(face_index.shape[0]):
        if draw:
            for c in range(3):
                image[c, ray] = background[c]
        f = face_index[ray]
        for k in range(3):
            masks[k, ray] = 0.0
        if f < 0:
            continue
        a, b = u[ray], v[ray]
        gx = grid_planes[f, 0] + a * grid_planes[f, 2] + b * grid_planes[f, 4]
        gy = grid_planes[f, 1] + a * grid_planes[f, 3] + b * grid_planes[f, 5]
        towards, lit = 0.0, 0.0
        for k in range(3):
            towards += (camera[k] - np.float64(positions[f, k])) * np.float64(normals[f, k])
            lit += np.float64(normals[f, k]) * light[k]
        front = towards > 0
        light_level = ambient + (1.0 - ambient) * max((1.0 if front else -1.0) * lit, 0.0)
        if channels == 3:
            for c in range(3):
                tint = tint_planes[f, c] + a * tint_planes[f, 3 + c] + b * tint_planes[f, 6 + c]
                shading[hit, c] = np.float32(light_level * tint)
        else:
            shading[hit, 0] = np.float32(light_level)
        on_patch = f >= object_faces and layers[f] < 0 and front
        pixel[hit], face[hit], facing[hit], patch[hit] = ray, f, front, on_patch
        grid[hit, 0], grid[hit, 1], layer[hit] = gx, gy, layers[f]
        if layers[f] < 0:
            masks[0, ray], masks[1, ray], masks[2, ray] = 1.0, np.float32(on_patch), distance[ray]
        if draw and (draw_patch or not on_patch):
            # Each source named apart, not picked into one variable: a view made in the loop costs
            # numba a reference count a hit.
            if on_patch:
                _draw_texel(patch_texture, 0, gx, gy, shading, hit, image, ray)
            elif layers[f] < 0:
                _draw_texel(texture, 0, gx, gy, shading, hit, image, ray)
            else:
                _draw_texel(surroundings, layers[f], gx, gy, shading, hit, image, ray)
            continue  # drawn: its slot is the next hit's
        hit += 1
    return pixel[:hit], face[:hit], facing[:hit], grid[:hit], patch[:hit], layer[:hit], shading[:hit]


@njit(nogil=True, cache=True)
def _draw_texel(textures, which, gx, gy, shading, hit, image, ray):  # pragma: no cover - compiled
    """image[:, ray] = the bilinear lookup at (gx, gy) of texture `which` of `textures` (H x W x 3,
    or K x H x W x 3) times the hit's `shading`, in `sample_bilinear`'s float32 arithmetic
    (grid_sample, border padding, align_corners=False)."""
    height, width = textures.shape[-3], textures.shape[-2]
    one, two = np.float32(1.0), np.float32(2.0)
    x = min(max(((gx + one) * np.float32(width) - one) / two, np.float32(0.0)), np.float32(width - 1))
    y = min(max(((gy + one) * np.float32(height) - one) / two, np.float32(0.0)), np.float32(height - 1))
    x0, y0 = np.floor(x), np.floor(y)
    wx, wy = x - x0, y - y0
    left, top = int(x0), int(y0)
    right, bottom = min(left + 1, width - 1), min(top + 1, height - 1)
    w00, w01, w10, w11 = (one - wx) * (one - wy), wx * (one - wy), (one - wx) * wy, wx * wy
    gray = shading.shape[1] == 1
    for c in range(3):
        if textures.ndim == 3:
            color = (textures[top, left, c] * w00 + textures[top, right, c] * w01
                     + textures[bottom, left, c] * w10 + textures[bottom, right, c] * w11)
        else:
            color = (textures[which, top, left, c] * w00 + textures[which, top, right, c] * w01
                     + textures[which, bottom, left, c] * w10 + textures[which, bottom, right, c] * w11)
        image[c, ray] = color * shading[hit, 0 if gray else c]
