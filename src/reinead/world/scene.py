"""A scene x of the paper: one object, its label, and (optionally) a patch on its surface.

The scene owns the geometry the renderer needs: the object's triangles followed by the
patch's, then (in the detection world) those of the surroundings, per-face tables to
interpolate from (corner texture coordinates, normals, colours, texture layers) and the
Embree ray caster, all built once on first use.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np
import torch

from reinead.world.mesh import TexturedMesh
from reinead.world.patch import Patch
from reinead.world.raycast import RayCaster
from reinead.world.surroundings import Surroundings


@dataclass(frozen=True)
class ObjectAsset:
    """An object of the library: its mesh and what it is.

    Attributes:
        class_name: the class a person would name ("mug").
        label: the class index in the library's class list.
        name: a unique, readable instance name ("mug/test/003" or a file path).
        mesh: the textured mesh, centred and scaled to a unit box.
    """

    class_name: str
    label: int
    name: str
    mesh: TexturedMesh


def absent_asset(asset: ObjectAsset) -> ObjectAsset:
    """The asset with its object taken away: one triangle of no area at the origin, which no ray
    hits, with the object's texture (so a scene keeps its texture shape). Its scene shows only
    its surroundings, and its object mask is empty."""
    mesh = asset.mesh
    empty = TexturedMesh(np.zeros((3, 3), np.float32), np.array([[0, 1, 2]]), np.zeros((1, 3, 2), np.float32),
                         mesh.texture)
    return ObjectAsset(asset.class_name, asset.label, f"{asset.name} (absent)", empty)


def corner_planes(corners: np.ndarray) -> np.ndarray:
    """F x 3 x C per-corner values as F x 3C (corner 0, corner 1 - corner 0, corner 2 - corner 0),
    so a value at Embree barycentrics (u, v) is plane[:C] + u plane[C:2C] + v plane[2C:]
    (`at_barycentrics`)."""
    return np.concatenate([corners[:, 0], corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0]], axis=1)


def at_barycentrics(planes, u, v):
    """The S x C values at barycentrics (u, v), each S x 1, of S x 3C `corner_planes` rows, in
    numpy or in torch (differentiable in u and v there)."""
    channels = planes.shape[1] // 3
    return planes[:, :channels] + u * planes[:, channels:2 * channels] + v * planes[:, 2 * channels:]


@dataclass(frozen=True)
class SceneGeometry:
    """Per-face tables of a scene's triangles (object faces first, then the patch's, then the
    surroundings').

    Attributes:
        grid_planes: F x 6 float32 `corner_planes` of the texture coordinates in grid_sample's
            [-1, 1] (object texture for object faces, patch texture for patch faces, the
            face's layer of the surroundings' textures for theirs).
        tint_planes: F x 9 float32 `corner_planes` of the vertex colours that multiply the
            texture, or None when the mesh has none.
        face_normals: F x 3 float32 unit normals.
        position_planes: F x 9 float32 `corner_planes` of the corners' positions: corner 0 (which
            side of its plane a camera is) and the two edges from it, from which the renderer
            recomputes a hit in torch when it differentiates in the camera.
        object_faces: how many of the F faces belong to the object.
        face_layers: F int64 layer of the surroundings' textures of each surroundings face,
            -1 on the target's (object and patch) faces.
        caster: the Embree scene of all F triangles.
    """

    grid_planes: np.ndarray
    tint_planes: np.ndarray | None
    face_normals: np.ndarray
    position_planes: np.ndarray
    object_faces: int
    face_layers: np.ndarray
    caster: RayCaster


@dataclass(frozen=True, eq=False)
class Scene:
    """An object (the target) with an optional patch and optional surroundings; compare scenes
    by identity."""

    asset: ObjectAsset
    patch: Patch | None = None
    surroundings: Surroundings | None = None

    @property
    def label(self) -> int:
        return self.asset.label

    @cached_property
    def texture(self) -> torch.Tensor:
        """T x T x 3 float32 object texels, channels last as the renderer samples them."""
        return torch.from_numpy(np.ascontiguousarray(self.asset.mesh.texture, dtype=np.float32))

    @cached_property
    def geometry(self) -> SceneGeometry:
        mesh = self.asset.mesh
        triangles, uvs, normals = [mesh.triangles], [mesh.face_uvs], [mesh.face_normals()]
        tints = [None if mesh.vertex_colors is None else mesh.vertex_colors[mesh.faces]]
        if self.patch is not None:
            patch = self.patch
            triangles.append(patch.vertices[patch.faces])
            uvs.append(patch.corner_uvs)
            normals.append(np.broadcast_to(patch.normal, (len(patch.faces), 3)))
            tints.append(None)
        target_faces = sum(len(t) for t in triangles)
        layers = [np.full(target_faces, -1, np.int64)]
        if self.surroundings is not None:
            around = self.surroundings
            triangles.append(around.triangles)
            uvs.append(around.face_uvs)
            normals.append(around.face_normals)
            tints.append(around.face_tints)
            layers.append(around.face_layers)
        all_triangles = np.concatenate(triangles).astype(np.float32)
        grid = 2.0 * np.concatenate(uvs) - 1.0
        tint_planes = None
        if any(t is not None for t in tints):  # white where a part has no vertex colours
            corners = [np.ones((len(f), 3, 3), np.float32) if t is None else t
                       for f, t in zip(triangles, tints, strict=True)]
            tint_planes = corner_planes(np.concatenate(corners)).astype(np.float32)
        return SceneGeometry(
            grid_planes=corner_planes(grid).astype(np.float32),
            tint_planes=tint_planes,
            face_normals=np.concatenate(normals).astype(np.float32),
            position_planes=corner_planes(all_triangles).astype(np.float32),
            object_faces=len(mesh.faces),
            face_layers=np.concatenate(layers),
            caster=RayCaster(all_triangles),
        )
