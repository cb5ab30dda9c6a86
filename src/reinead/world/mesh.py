"""The mesh every part of the world agrees on: triangles, per-corner texture coordinates, a texture.

A procedural object and a scanned mesh end up in the same `TexturedMesh`, centred and scaled
to a unit box as in appendix D.1, so the renderer, the patch placement and every command
treat them alike. Texture coordinates are stored per face corner (F x 3 x 2), which keeps
seams exact without splitting vertices; u runs left to right and v top to bottom of the
texture image, both in [0, 1].
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from reinead.errors import AssetError


@dataclass(frozen=True)
class TexturedMesh:
    """A triangle mesh with a texture image and optional vertex colours.

    Attributes:
        vertices: V x 3 float32 positions.
        faces: F x 3 int64 vertex indices.
        face_uvs: F x 3 x 2 float32 texture coordinates of each face corner, in [0, 1].
        texture: T x T x 3 float32 albedo in [0, 1]; the renderer differentiates it.
        vertex_colors: V x 3 float32 in [0, 1] that multiply the texture, or None.
    """

    vertices: np.ndarray
    faces: np.ndarray
    face_uvs: np.ndarray
    texture: np.ndarray
    vertex_colors: np.ndarray | None = None

    def __post_init__(self) -> None:
        if self.faces.ndim != 2 or self.faces.shape[1] != 3 or len(self.faces) == 0:
            raise AssetError("the mesh has no triangular faces")
        if self.vertices.ndim != 2 or self.vertices.shape[1] != 3:
            raise AssetError(f"vertices must be V x 3, got shape {self.vertices.shape}")
        if self.faces.min() < 0 or self.faces.max() >= len(self.vertices):
            raise AssetError("a face refers to a vertex that does not exist")
        if self.face_uvs.shape != (len(self.faces), 3, 2):
            raise AssetError(f"face_uvs must be F x 3 x 2, got shape {self.face_uvs.shape}")
        if self.texture.ndim != 3 or self.texture.shape[2] != 3:
            raise AssetError(f"texture must be T x T x 3, got shape {self.texture.shape}")

    @property
    def triangles(self) -> np.ndarray:
        """F x 3 x 3 float32 corner positions."""
        return self.vertices[self.faces]

    def face_normals(self) -> np.ndarray:
        """F x 3 unit normals by the right-hand rule (degenerate faces get +z)."""
        return triangle_normals(self.triangles)


def triangle_normals(triangles: np.ndarray) -> np.ndarray:
    """F x 3 float32 unit normals of F x 3 x 3 triangles by the right-hand rule (degenerate faces get +z)."""
    tri = triangles.astype(np.float64)
    normals = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    norm = np.linalg.norm(normals, axis=1, keepdims=True)
    normals = np.where(norm > 1e-12, normals / np.maximum(norm, 1e-12), [0.0, 0.0, 1.0])
    return normals.astype(np.float32)


def unit_box_transform(vertices: np.ndarray) -> tuple[np.ndarray, float]:
    """Centre and scale that put the bounding box at the origin with its longest side 1."""
    low, high = vertices.min(axis=0), vertices.max(axis=0)
    extent = float((high - low).max())
    if not np.isfinite(extent) or extent <= 0.0:
        raise AssetError("the mesh is degenerate: its bounding box has no extent")
    return (low + high) / 2.0, 1.0 / extent


def normalized(mesh: TexturedMesh) -> TexturedMesh:
    """The mesh centred on its bounding box and scaled to a unit box (appendix D.1)."""
    centre, scale = unit_box_transform(mesh.vertices)
    vertices = ((mesh.vertices - centre) * scale).astype(np.float32)
    return TexturedMesh(vertices, mesh.faces, mesh.face_uvs, mesh.texture, mesh.vertex_colors)


def box_projection_uvs(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Per-corner uvs by projecting each face along its dominant normal axis.

    Each face is projected onto the plane of the two other axes and those coordinates are
    scaled by the part's bounding box into [0, 1]: a seam-free mapping within each face,
    usable for any mesh that has no texture coordinates of its own.
    """
    tri = vertices[faces].astype(np.float64)
    normals = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    axis = np.abs(normals).argmax(axis=1)
    low, high = vertices.min(axis=0), vertices.max(axis=0)
    unit = (tri - low) / np.maximum(high - low, 1e-9)
    # For a face facing x the texture spans (z, y); facing y, (x, z); facing z, (x, y).
    plane_axes = np.array([[2, 1], [0, 2], [0, 1]])[axis]
    u = np.take_along_axis(unit, plane_axes[:, None, 0:1].repeat(3, axis=1), axis=2)[..., 0]
    v = np.take_along_axis(unit, plane_axes[:, None, 1:2].repeat(3, axis=1), axis=2)[..., 0]
    return np.stack([u, 1.0 - v], axis=-1).astype(np.float32)


def cylinder_projection_uvs(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Per-corner uvs by the angle around the vertical axis (u) and the height (v).

    Faces that straddle the seam at the back get the corners past the seam pinned to u = 1,
    so no face spans the whole texture (a one-face-wide stretch at the back, out of sight).
    """
    tri = vertices[faces].astype(np.float64)
    centre = (vertices.min(axis=0) + vertices.max(axis=0)) / 2.0
    angle = np.arctan2(tri[..., 0] - centre[0], tri[..., 2] - centre[2])
    u = (angle / (2.0 * np.pi)) % 1.0
    wraps = (u.max(axis=1) - u.min(axis=1)) > 0.5
    u[wraps] = np.where(u[wraps] < 0.5, 1.0, u[wraps])
    low, high = vertices[:, 1].min(), vertices[:, 1].max()
    v = 1.0 - (tri[..., 1] - low) / max(high - low, 1e-9)
    return np.stack([u, v], axis=-1).astype(np.float32)
