"""The detection world's surroundings: a textured room around the target and distractor objects.

The target (the scene's object, centred at the origin in its unit box) stands on the floor
of a closed room: a ground plane just under its lowest point and walls and a ceiling far
beyond it, so every ray from a camera inside hits something and no view shows the
background colour (a ground plane alone cannot do that: at pitch 0 its horizon crosses the
middle of the image). Floor and walls are tiled with seamless procedural textures.

Distractors are other objects of the library stood on the same floor, beside and behind the
target, each turned and scaled at random. A distractor is placed only where it hides no
part of the target from any camera state of the clear region (yaw in CLEAR_YAW, pitch in
CLEAR_PITCH): for every camera of a fine grid over that region, its bounding sphere is
either wholly farther than the target's or outside the target's cone of view. So the
target's silhouette, its patch and `place_patch` (which sees the target alone) are what they
are without surroundings, while distractors show around and behind it.

The surroundings have no gradient: their texels are a stack of layers (ground, backdrop,
then one per distractor, all T x T x 3), each face naming its layer, so their lookups are
the same bilinear ones as the object's, with each distractor's own uvs unchanged.

The detection target is the scene's object: `boxes_from_mask` turns the renderer's
`object_mask` (the target and its patch, never the surroundings) into its box per image.
"""

from __future__ import annotations

import colorsys
import math
import numbers
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import torch

from reinead.errors import ConfigError
from reinead.world.camera import Camera, rotation_yaw
from reinead.world.mesh import TexturedMesh, triangle_normals

MAX_DISTRACTORS = 6
CLEAR_YAW = (-60.0, 60.0)  # degrees: camera states from which no distractor may hide the target
CLEAR_PITCH = (0.0, 35.0)
GROUND_GAP = 1e-3  # the floor lies this far under the target's lowest point (no z-fighting)
FLOOR_TILE = 1.0  # side of one repeat of the ground texture, in units of the target's box
WALL_TILE = 3.0
ROOM_HEIGHT = 6.0
DISTANCE = (1.4, 3.2)  # distractor centres from the target's, on the floor
BEARING = 110.0  # degrees either side of straight behind the target (+z)
SCALE = (0.6, 1.0)  # distractor size relative to its unit box
CLEARANCE = 0.05  # added to every bounding sphere's radius in the visibility test
TRIES = 200
GROUND, BACKDROP = 0, 1  # texture layers of the room


def check_surroundings(distractors: int, ground: bool) -> None:
    """Refuse surroundings settings that are out of range, naming the field."""
    if isinstance(distractors, bool) or not isinstance(distractors, numbers.Integral) \
            or not 0 <= distractors <= MAX_DISTRACTORS:
        raise ConfigError(f"distractors must be an integer in [0, {MAX_DISTRACTORS}], got {distractors!r}")
    if not isinstance(ground, bool):
        raise ConfigError(f"ground must be true or false, got {ground!r}")


@dataclass(frozen=True)
class Surroundings:
    """Everything of a scene that is not the target or its patch, in world coordinates.

    Attributes:
        triangles: F x 3 x 3 float32 corner positions.
        face_uvs: F x 3 x 2 float32 texture coordinates in [0, 1] of each face's layer.
        face_layers: F int64 texture layer of each face.
        face_normals: F x 3 float32 unit normals.
        face_tints: F x 3 x 3 float32 vertex colours (white where a mesh has none), or None
            when no distractor has vertex colours.
        textures: L x T x T x 3 float32 texels in [0, 1] (ground and backdrop first when
            the room is on, then one layer per distractor).
    """

    triangles: np.ndarray
    face_uvs: np.ndarray
    face_layers: np.ndarray
    face_normals: np.ndarray
    face_tints: np.ndarray | None
    textures: np.ndarray


def _colour(rng: np.random.Generator, saturation: tuple[float, float], value: tuple[float, float]) -> np.ndarray:
    rgb = colorsys.hsv_to_rgb(rng.random(), rng.uniform(*saturation), rng.uniform(*value))
    return np.array(rgb)


def tileable_noise(rng: np.random.Generator, size: int, cells: int) -> np.ndarray:
    """size x size value noise in [0, 1] on a cells x cells random grid that wraps around, so
    copies of it side by side join without a seam."""
    grid = rng.random((cells, cells))
    position = (np.arange(size) + 0.5) * cells / size
    low = np.floor(position).astype(int)
    frac = position - low
    low, high = low % cells, (low + 1) % cells
    rows = grid[low] * (1 - frac)[:, None] + grid[high] * frac[:, None]
    return rows[:, low] * (1 - frac)[None, :] + rows[:, high] * frac[None, :]


def ground_texture(rng: np.random.Generator, size: int) -> np.ndarray:
    """size x size x 3 float32 floor tiles: checks of two colours, mottled by seamless noise."""
    first, second = _colour(rng, (0.1, 0.5), (0.3, 0.8)), _colour(rng, (0.1, 0.5), (0.3, 0.8))
    frequency = int(rng.integers(1, 4))
    x = (np.arange(size) + 0.5) / size
    checks = (np.floor(x[None, :] * frequency * 2) + np.floor(x[:, None] * frequency * 2)) % 2
    weight = 0.6 * checks + 0.4 * tileable_noise(rng, size, int(rng.integers(3, 9)))
    return (weight[..., None] * first + (1 - weight[..., None]) * second).clip(0, 1).astype(np.float32)


def backdrop_texture(rng: np.random.Generator, size: int) -> np.ndarray:
    """size x size x 3 float32 walls: one muted colour, brightened and darkened by seamless noise."""
    colour = _colour(rng, (0.05, 0.4), (0.45, 0.9))
    weight = 0.75 + 0.5 * tileable_noise(rng, size, int(rng.integers(2, 6)))
    return (weight[..., None] * colour).clip(0, 1).astype(np.float32)


def tiled_quad(
    origin: np.ndarray, edge_u: np.ndarray, edge_v: np.ndarray, tile: float
) -> tuple[np.ndarray, np.ndarray]:
    """A parallelogram cut into tiles of about `tile` a side, each showing its whole texture.

    Returns:
        triangles: 2 n x 3 x 3 corner positions; uvs: 2 n x 3 x 2 texture coordinates.
    """
    count_u = max(1, round(float(np.linalg.norm(edge_u)) / tile))
    count_v = max(1, round(float(np.linalg.norm(edge_v)) / tile))
    i, j = (k.ravel() for k in np.meshgrid(np.arange(count_u), np.arange(count_v), indexing="ij"))
    step_u, step_v = edge_u / count_u, edge_v / count_v
    p00 = origin + i[:, None] * step_u + j[:, None] * step_v
    p10, p01, p11 = p00 + step_u, p00 + step_v, p00 + step_u + step_v
    triangles = np.concatenate([np.stack([p00, p10, p11], 1), np.stack([p00, p11, p01], 1)])
    corner_uvs = np.array([[[0, 0], [1, 0], [1, 1]], [[0, 0], [1, 1], [0, 1]]], np.float64)
    uvs = np.repeat(corner_uvs, len(p00), axis=0)
    return triangles, uvs


def room(floor: float, half_width: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Triangles, uvs and layers of a closed box: the floor at height `floor`, walls at
    x, z = +-half_width and a ceiling ROOM_HEIGHT above the floor."""
    low = np.array([-half_width, floor, -half_width])
    across_x, across_z = np.array([2 * half_width, 0, 0]), np.array([0, 0, 2 * half_width])
    up = np.array([0.0, ROOM_HEIGHT, 0.0])
    parts = [
        (tiled_quad(low, across_x, across_z, FLOOR_TILE), GROUND),
        (tiled_quad(low + up, across_x, across_z, WALL_TILE), BACKDROP),
        (tiled_quad(low, across_x, up, WALL_TILE), BACKDROP),
        (tiled_quad(low + across_z, across_x, up, WALL_TILE), BACKDROP),
        (tiled_quad(low, across_z, up, WALL_TILE), BACKDROP),
        (tiled_quad(low + across_x, across_z, up, WALL_TILE), BACKDROP),
    ]
    triangles = np.concatenate([t for (t, _), _ in parts])
    uvs = np.concatenate([u for (_, u), _ in parts])
    layers = np.concatenate([np.full(len(t), layer) for (t, _), layer in parts])
    return triangles, uvs, layers


def clear_cameras(camera: Camera, step: float = 2.5) -> np.ndarray:
    """K x 3 camera positions on a grid of `step` degrees over the clear region."""
    yaws = np.linspace(*CLEAR_YAW, round((CLEAR_YAW[1] - CLEAR_YAW[0]) / step) + 1)
    pitches = np.linspace(*CLEAR_PITCH, round((CLEAR_PITCH[1] - CLEAR_PITCH[0]) / step) + 1)
    return np.array([camera.position(yaw, pitch) for yaw in yaws for pitch in pitches])


def hides_nothing(centre: np.ndarray, radius: float, target_radius: float, cameras: np.ndarray) -> bool:
    """Whether a sphere hides no point of the target's bounding sphere (at the origin) from any
    of the K x 3 cameras: for each, it lies wholly farther away, or outside the target's cone."""
    to_target, to_sphere = -cameras, centre - cameras
    target_distance = np.linalg.norm(to_target, axis=1)
    sphere_distance = np.linalg.norm(to_sphere, axis=1)
    farther = sphere_distance - radius >= target_distance + target_radius
    cosine = (to_target * to_sphere).sum(1) / (target_distance * sphere_distance)
    apart = np.arccos(np.clip(cosine, -1, 1))
    cones = (np.arcsin(np.minimum(1, target_radius / target_distance))
             + np.arcsin(np.minimum(1, radius / sphere_distance)))
    return bool(np.all(farther | (apart > cones)))


def place_distractors(
    meshes: Sequence[TexturedMesh], floor: float, target_radius: float, half_width: float,
    cameras: np.ndarray, rng: np.random.Generator,
) -> list[np.ndarray]:
    """World vertices of each distractor, stood on the floor clear of the target's views and of
    each other (bounding discs apart), inside the room; drawn from `rng` by rejection."""
    placed: list[tuple[np.ndarray, float]] = []
    posed = []
    for number, mesh in enumerate(meshes):
        for _ in range(TRIES):
            distance, bearing = rng.uniform(*DISTANCE), math.radians(rng.uniform(-BEARING, BEARING))
            local = rng.uniform(*SCALE) * mesh.vertices.astype(np.float64) @ rotation_yaw(rng.uniform(0, 360)).T
            radius = float(np.linalg.norm(local, axis=1).max()) + CLEARANCE
            centre = np.array([distance * math.sin(bearing), floor - local[:, 1].min(), distance * math.cos(bearing)])
            if distance + radius > half_width - 0.5:
                continue
            if any(np.hypot(*(centre - other)[[0, 2]]) < radius + other_radius for other, other_radius in placed):
                continue
            if hides_nothing(centre, radius, target_radius, cameras):
                placed.append((centre, radius))
                posed.append((local + centre).astype(np.float32))
                break
        else:
            raise ConfigError(f"found no place for distractor {number + 1} of {len(meshes)} clear of the "
                              "target's views: use fewer distractors")
    return posed


def choose_distractors(labels: np.ndarray, target: int, count: int, rng: np.random.Generator) -> np.ndarray:
    """Indices of `count` assets of the split whose class is not the target's (distinct while
    there are enough of them)."""
    others = np.flatnonzero(labels != labels[target])
    if count and len(others) == 0:
        raise ConfigError("distractors need assets of another class than the target's: "
                          "the world has a single class")
    return rng.choice(others, size=count, replace=count > len(others))


def _layer(texture: np.ndarray, size: int) -> np.ndarray:
    """A texture as a size x size layer (nearest texels when its size differs)."""
    rows = (np.arange(size) * texture.shape[0]) // size
    cols = (np.arange(size) * texture.shape[1]) // size
    return texture[np.ix_(rows, cols)].astype(np.float32)


def build_surroundings(
    target: TexturedMesh, distractors: Sequence[TexturedMesh], camera: Camera,
    seed: np.random.SeedSequence, ground: bool = True,
) -> Surroundings:
    """The room (when `ground`) and the distractors around a target.

    Args:
        target: the scene's object, in its unit box at the origin.
        distractors: the meshes to stand around it (unit boxes too), in order.
        camera: gives the orbit's distance (the clear region's camera positions).
        seed: spawns the room's generator and the placement's, so the room looks the same
            whatever the distractors.
        ground: build the room (floor, walls, ceiling); without it the distractors still
            stand on the target's floor level, over the background colour.
    """
    room_rng, placement_rng = (np.random.default_rng(child) for child in seed.spawn(2))
    size = target.texture.shape[0]
    floor = float(target.vertices[:, 1].min()) - GROUND_GAP
    half_width = max(camera.distance, DISTANCE[1]) + 2.0
    triangles, uvs, layers, tints, textures = [], [], [], [], []
    if ground:
        textures += [ground_texture(room_rng, size), backdrop_texture(room_rng, size)]
        room_triangles, room_uvs, room_layers = room(floor, half_width)
        triangles.append(room_triangles)
        uvs.append(room_uvs)
        layers.append(room_layers)
        tints.append(None)
    target_radius = float(np.linalg.norm(target.vertices, axis=1).max()) + 2 * CLEARANCE
    posed = place_distractors(distractors, floor, target_radius, half_width, clear_cameras(camera), placement_rng)
    for mesh, vertices in zip(distractors, posed, strict=True):
        triangles.append(vertices[mesh.faces])
        uvs.append(mesh.face_uvs)
        layers.append(np.full(len(mesh.faces), len(textures)))
        tints.append(None if mesh.vertex_colors is None else mesh.vertex_colors[mesh.faces])
        textures.append(_layer(mesh.texture, size))
    if not triangles:
        raise ConfigError("surroundings need the ground or at least one distractor")
    all_triangles = np.concatenate(triangles).astype(np.float32)
    face_tints = None
    if any(t is not None for t in tints):
        face_tints = np.concatenate([np.ones((len(f), 3, 3)) if t is None else t
                                     for f, t in zip(triangles, tints, strict=True)]).astype(np.float32)
    return Surroundings(
        triangles=all_triangles,
        face_uvs=np.concatenate(uvs).astype(np.float32),
        face_layers=np.concatenate(layers).astype(np.int64),
        face_normals=triangle_normals(all_triangles),
        face_tints=face_tints,
        textures=np.stack(textures),
    )


def boxes_from_mask(mask: torch.Tensor, threshold: float = 0.5) -> tuple[torch.Tensor, torch.Tensor]:
    """The bounding box of each image's mask (the detection target's box from `object_mask`).

    A pixel (row r, column c) spans [c, c + 1) x [r, r + 1), as in `Camera.project`, so the
    box (x0, y0, x1, y1) of the pixels whose value exceeds `threshold` holds all of them.

    Args:
        mask: B x 1 x H x W (or B x H x W) coverage in [0, 1].
        threshold: a pixel belongs to the mask where its value is above this.

    Returns:
        boxes: B x 4 float32 (x0, y0, x1, y1) in pixels, zeros where the mask is empty.
        present: B bool, the mask has a pixel above the threshold.
    """
    if mask.dim() == 4 and mask.shape[1] == 1:
        mask = mask[:, 0]
    if mask.dim() != 3:
        raise ConfigError(f"mask must be B x 1 x H x W or B x H x W, got {tuple(mask.shape)}")
    on = mask.detach() > threshold
    rows, cols = on.any(dim=2), on.any(dim=1)
    present = rows.any(dim=1)

    def span(hit: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        positions = torch.arange(hit.shape[1], device=hit.device)
        low = torch.where(hit, positions, hit.shape[1]).amin(dim=1)
        high = torch.where(hit, positions, -1).amax(dim=1) + 1
        return low, high

    (x0, x1), (y0, y1) = span(cols), span(rows)
    boxes = torch.stack([x0, y0, x1, y1], dim=1).float()
    return torch.where(present[:, None], boxes, torch.zeros_like(boxes)), present
