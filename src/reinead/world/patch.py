"""The adversarial patch as geometry: a planar sticker on the object's surface.

Following the paper (appendix D.3: "locate it on the center of the bounding box", sized as
a share of that box), the sticker is anchored where the ray through the centre of the
object's bounding box in its placement view first hits the object (the front view (0, 0), the
paper's; `World` may place it from another view, `WorldConfig.patch_placement`), lies in the
tangent plane there (lifted a little along the normal so it does not z-fight with the surface)
and is scaled so its projection in that view covers the requested share of the box. Because it is geometry
the renderer gives occlusion and foreshortening for free: seen from the side it covers
fewer pixels, and the object hides it from behind.

The outline of every shape lives in the patch plane's coordinates (s, t) in [-1, 1]^2, s to
the right and t up; the texture (h x w x 3) spans the square, u = (s + 1) / 2 to the right
and v = (1 - t) / 2 downwards, and the shape masks its corners off.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from matplotlib.path import Path

from reinead.errors import ConfigError
from reinead.world.camera import Camera
from reinead.world.mesh import TexturedMesh
from reinead.world.raycast import RayCaster

SHAPES = ("rectangle", "ellipse", "diamond", "pentagon", "octagon", "star")
MAX_FRACTION = 0.6
SURFACE_OFFSET = 0.004  # lift along the normal, in units of the object's unit box
FRONT = (0.0, 0.0)
"""The front view (yaw, pitch): the paper's placement view, and the first view of an episode."""


def _regular(corners: int, start_deg: float, radius: float = 1.0) -> np.ndarray:
    angles = np.radians(start_deg) + 2.0 * np.pi * np.arange(corners) / corners
    return radius * np.stack([np.cos(angles), np.sin(angles)], axis=1)


def outline(shape: str) -> np.ndarray:
    """K x 2 counter-clockwise outline of a shape in the patch square [-1, 1]^2.

    Every outline is star-shaped about the centre, so a fan from (0, 0) triangulates it.
    """
    if shape == "rectangle":
        return np.array([[1.0, -1.0], [1.0, 1.0], [-1.0, 1.0], [-1.0, -1.0]])
    if shape == "ellipse":
        return _regular(48, 0.0)
    if shape == "diamond":
        return _regular(4, 0.0)
    if shape == "pentagon":
        return _regular(5, 90.0)
    if shape == "octagon":
        return _regular(8, 22.5) / math.cos(math.radians(22.5))  # edges touch the square
    if shape == "star":
        points = _regular(10, 90.0)
        points[1::2] *= 0.45
        return points
    raise ConfigError(f"unknown patch shape {shape!r}; choose from {', '.join(SHAPES)}")


def polygon_area(points: np.ndarray) -> float:
    """Shoelace area of a K x 2 polygon (positive when counter-clockwise)."""
    x, y = points[:, 0], points[:, 1]
    return 0.5 * float(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1)))


def texture_mask(shape: str, height: int, width: int) -> np.ndarray:
    """height x width bool: the texels of the patch texture that the shape shows."""
    u = (np.arange(width) + 0.5) / width
    v = (np.arange(height) + 0.5) / height
    uu, vv = np.meshgrid(u, v)
    points = np.stack([2.0 * uu - 1.0, 1.0 - 2.0 * vv], axis=-1).reshape(-1, 2)
    return Path(outline(shape)).contains_points(points).reshape(height, width)


def check_fraction(fraction: float) -> float:
    if not 0.0 < fraction <= MAX_FRACTION:
        raise ConfigError(f"patch fraction must lie in (0, {MAX_FRACTION}], got {fraction}")
    return float(fraction)


@dataclass(frozen=True)
class Patch:
    """A placed sticker: a fan of triangles in the world with texture coordinates.

    Attributes:
        shape: one of SHAPES.
        fraction: share of the object's bounding box in the placement view that its projection
            there covers.
        vertices: (K + 1) x 3 float32, the centre first, then the outline.
        faces: K x 3 int64 fan triangles, counter-clockwise seen from the normal's side.
        corner_uvs: K x 3 x 2 float32 texture coordinates of the faces' corners.
        normal: 3 float32 unit normal, pointing away from the object.
        view: the view (yaw, pitch in degrees) it was placed from and faces.
    """

    shape: str
    fraction: float
    vertices: np.ndarray
    faces: np.ndarray
    corner_uvs: np.ndarray
    normal: np.ndarray
    view: tuple[float, float] = FRONT


def front_box(mesh: TexturedMesh, camera: Camera, view: tuple[float, float] = FRONT
              ) -> tuple[np.ndarray, np.ndarray]:
    """Pixel corners (column, row) of the object's bounding box seen from `view` (yaw, pitch in
    degrees; the front view by default).

    Every vertex lies inside the silhouette, so the box of the projected vertices is the
    silhouette's box, without rendering and whatever the resolution.
    """
    pixels = camera.project(mesh.vertices.astype(np.float64), *view)
    return pixels.min(axis=0), pixels.max(axis=0)


def _surface_hits(
    caster: RayCaster, normals: np.ndarray, camera: Camera, view: tuple[float, float], pixels: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Hits through N x 2 pixels of the view: the pixels hit, the points, the normals facing the camera."""
    origins, directions = camera.pixel_rays(pixels, *view)
    hits = caster.cast(origins, directions)
    hit = hits.face_index >= 0
    points = origins[hit] + hits.distance[hit, None] * directions[hit]
    facing = normals[hits.face_index[hit]].astype(np.float64)
    facing *= -np.sign((facing * directions[hit]).sum(axis=1, keepdims=True))
    return pixels[hit], points.astype(np.float64), facing


def _grid(low: np.ndarray, high: np.ndarray, count: int) -> np.ndarray:
    axes = [np.linspace(low[k], high[k], count) for k in range(2)]
    return np.stack(np.meshgrid(*axes), axis=-1).reshape(-1, 2)


def sticker_plane(
    mesh: TexturedMesh, camera: Camera, view: tuple[float, float], low: np.ndarray, high: np.ndarray,
    fraction: float,
) -> tuple[np.ndarray, np.ndarray]:
    """The centre and normal of the sticker's plane.

    The anchor is where the ray through the box centre first hits the object (when that ray
    passes through a gap, between a table's legs say, the hit nearest the centre on a grid
    of rays over the box). The sticker is a rigid flat card pressed on the surface there:
    its normal is the mean surface normal under its footprint in the view (a cylinder hit
    off its axis does not tilt it sideways), and it rests on the most protruding point of
    that footprint, lifted a little against z-fighting, so no surface pokes through it.
    """
    caster, normals = RayCaster(mesh.triangles), mesh.face_normals()
    centre = (low + high) / 2.0
    pixels, points, _ = _surface_hits(caster, normals, camera, view, centre[None])
    if len(points) == 0:
        pixels, points, _ = _surface_hits(caster, normals, camera, view, _grid(low, high, 65))
        if len(points) == 0:
            raise ConfigError(f"the object is not visible from (yaw, pitch) {view}: no place for a patch")
        best = np.argmin(np.linalg.norm(pixels - centre, axis=1))
        pixels, points = pixels[best:best + 1], points[best:best + 1]
    half = (high - low) * math.sqrt(fraction) / 2.0
    _, under, under_normals = _surface_hits(caster, normals, camera, view,
                                         _grid(pixels[0] - half, pixels[0] + half, 17))
    normal = under_normals.mean(axis=0)
    normal /= np.linalg.norm(normal)
    lift = max(0.0, float(((under - points[0]) @ normal).max()))
    return points[0] + (lift + SURFACE_OFFSET) * normal, normal


def tangent_frame(normal: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Right (e_u) and up (e_v) unit vectors of the plane, up as close to world +y as it can be.

    e_u = e_v x n is the image's right when the normal faces the camera, so the texture
    appears unmirrored.
    """
    up = np.array([0.0, 1.0, 0.0])
    if abs(np.dot(up, normal)) > 0.99:
        up = np.array([0.0, 0.0, -1.0])  # a horizontal surface: its "up" points away
    e_v = up - np.dot(up, normal) * normal
    e_v /= np.linalg.norm(e_v)
    return np.cross(e_v, normal), e_v


def place_patch(mesh: TexturedMesh, camera: Camera, fraction: float, shape: str,
                view: tuple[float, float] = FRONT) -> Patch:
    """Place a sticker of the given shape covering `fraction` of the object's box seen from `view`
    (yaw, pitch in degrees; the front view, the paper's, by default).

    The sticker's bounding square is stretched to the box's aspect ratio, and its size is
    refined until the projected outline's area (shoelace, in pixels) matches the target.
    """
    fraction = check_fraction(fraction)
    points = outline(shape)
    low, high = front_box(mesh, camera, view)
    box_w, box_h = high - low
    target = fraction * box_w * box_h
    centre, normal = sticker_plane(mesh, camera, view, low, high, fraction)
    e_u, e_v = tangent_frame(normal)
    aspect = math.sqrt(box_w / box_h)
    depth = camera.to_camera(centre[None], *view)[0, 2]
    scale = math.sqrt(target / abs(polygon_area(points))) * depth / camera.focal

    def corners(size: float) -> np.ndarray:
        return centre + size * (points[:, :1] * aspect * e_u + points[:, 1:] / aspect * e_v)

    for _ in range(4):
        area = abs(polygon_area(camera.project(corners(scale), *view)))
        scale *= math.sqrt(target / area)
    vertices = np.concatenate([centre[None], corners(scale)]).astype(np.float32)
    count = len(points)
    ring = np.arange(count)
    faces = np.stack([np.zeros(count, dtype=np.int64), ring + 1, (ring + 1) % count + 1], axis=1)
    uvs = np.concatenate([[[0.0, 0.0]], points])
    uvs = np.stack([(uvs[:, 0] + 1.0) / 2.0, (1.0 - uvs[:, 1]) / 2.0], axis=1)
    return Patch(shape, fraction, vertices, faces, uvs[faces].astype(np.float32), normal.astype(np.float32),
                 (float(view[0]), float(view[1])))
