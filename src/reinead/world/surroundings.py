"""The detection world's surroundings: a textured room around the target and distractor objects.

The target (the scene's object, centred at the origin in its unit box) stands on the floor
of a closed room (`room`), and distractors, other objects of the library, stand on the same
floor beside and behind it where they hide no part of it from any camera state of the clear
region (`distractors`). So the target's silhouette, its patch and `place_patch` (which sees the
target alone) are what they are without surroundings, while distractors show around and behind it.

The surroundings have no gradient: their texels are a stack of layers (ground, backdrop,
then one per distractor, all T x T x 3), each face naming its layer, so their lookups are
the same bilinear ones as the object's, with each distractor's own uvs unchanged.

The detection target is the scene's object: `boxes.boxes_from_mask` turns the renderer's
`object_mask` (the target and its patch, never the surroundings) into its box per image.
"""

from __future__ import annotations

import numbers
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from reinead.errors import ConfigError
from reinead.world.camera import Camera
from reinead.world.distractors import CLEARANCE, DISTANCE, clear_cameras, place_distractors
from reinead.world.mesh import TexturedMesh, triangle_normals
from reinead.world.room import backdrop_texture, ground_texture, room

MAX_DISTRACTORS = 6
GROUND_GAP = 1e-3  # the floor lies this far under the target's lowest point (no z-fighting)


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
