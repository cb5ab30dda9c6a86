"""A scene x of the paper: one object, its label, and (optionally) a patch on its surface.

The scene owns the geometry the renderer needs: the object's triangles followed by the
patch's, per-face tables to interpolate from (corner texture coordinates, normals, colours)
and the Embree ray caster, all built once on first use.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np

from reinead.world.mesh import TexturedMesh
from reinead.world.patch import Patch
from reinead.world.raycast import RayCaster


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


@dataclass(frozen=True)
class SceneGeometry:
    """Per-face tables of a scene's triangles (object faces first, then the patch's).

    Attributes:
        corner_uvs: F x 3 x 2 float32 texture coordinates (object texture for object faces,
            patch texture for patch faces).
        corner_tints: F x 3 x 3 float32 colours that multiply the texture (vertex colours; 1
            where the mesh has none).
        face_normals: F x 3 float32 unit normals.
        object_faces: how many of the F faces belong to the object.
        caster: the Embree scene of all F triangles.
    """

    corner_uvs: np.ndarray
    corner_tints: np.ndarray
    face_normals: np.ndarray
    object_faces: int
    caster: RayCaster


@dataclass(frozen=True, eq=False)
class Scene:
    """An object with an optional patch; compare scenes by identity."""

    asset: ObjectAsset
    patch: Patch | None = None

    @property
    def label(self) -> int:
        return self.asset.label

    @cached_property
    def geometry(self) -> SceneGeometry:
        mesh = self.asset.mesh
        tints = np.ones((len(mesh.faces), 3, 3), np.float32)
        if mesh.vertex_colors is not None:
            tints = mesh.vertex_colors[mesh.faces].astype(np.float32)
        triangles, uvs, normals = [mesh.triangles], [mesh.face_uvs], [mesh.face_normals()]
        if self.patch is not None:
            patch = self.patch
            triangles.append(patch.vertices[patch.faces])
            uvs.append(patch.corner_uvs)
            normals.append(np.broadcast_to(patch.normal, (len(patch.faces), 3)))
            tints = np.concatenate([tints, np.ones((len(patch.faces), 3, 3), np.float32)])
        all_triangles = np.concatenate(triangles).astype(np.float32)
        return SceneGeometry(
            corner_uvs=np.concatenate(uvs).astype(np.float32),
            corner_tints=tints,
            face_normals=np.concatenate(normals).astype(np.float32),
            object_faces=len(mesh.faces),
            caster=RayCaster(all_triangles),
        )
