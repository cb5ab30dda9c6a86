"""A face budget for meshes as they come: scans and game art can hold hundreds of thousands of
faces, which the renderer pays for on every view; the paper simplifies its scans to 10k faces.

Vertex clustering (Rossignac and Borrel, 1993): the unit box is cut into n^3 cells, every vertex
moves to the mean of its cell's vertices, and faces whose corners fall in fewer than three cells
vanish. Each surviving face keeps its own corners' texture coordinates (they are stored per
corner), so the texture stays where it was on the faces that remain. The finest grid whose mesh
fits the budget is found by bisection on n.
"""

from __future__ import annotations

import numpy as np

from reinead.world.mesh import TexturedMesh

FEWEST_FACES = 100
"""The smallest face budget a world takes: below it the clustering leaves no object to see."""
FINEST_GRID = 1024
"""The most cells a side the bisection tries: finer than any render the world makes."""


def clustered(mesh: TexturedMesh, cells: int) -> TexturedMesh:
    """The mesh with its vertices merged on a grid of `cells` a side over its bounding box."""
    low, high = mesh.vertices.min(0), mesh.vertices.max(0)
    grid = np.floor((mesh.vertices - low) / np.maximum(high - low, 1e-9) * (cells - 1e-6)).astype(np.int64)
    _, cluster, sizes = np.unique(grid, axis=0, return_inverse=True, return_counts=True)
    cluster = cluster.reshape(-1)
    vertices = np.zeros((len(sizes), 3))
    np.add.at(vertices, cluster, mesh.vertices)
    vertices /= sizes[:, None]
    faces = cluster[mesh.faces]
    kept = (faces[:, 0] != faces[:, 1]) & (faces[:, 1] != faces[:, 2]) & (faces[:, 0] != faces[:, 2])
    colors = None
    if mesh.vertex_colors is not None:
        colors = np.zeros((len(sizes), 3))
        np.add.at(colors, cluster, mesh.vertex_colors)
        colors = (colors / sizes[:, None]).astype(np.float32)
    return TexturedMesh(vertices.astype(np.float32), faces[kept], mesh.face_uvs[kept], mesh.texture, colors)


def decimated(mesh: TexturedMesh, face_budget: int) -> TexturedMesh:
    """The mesh itself if it has at most `face_budget` faces, else its clustering on the finest
    grid that leaves at most that many."""
    if len(mesh.faces) <= face_budget:
        return mesh
    coarse, fine = 1, FINEST_GRID
    while fine - coarse > 1:
        middle = (coarse + fine) // 2
        if len(clustered(mesh, middle).faces) <= face_budget:
            coarse = middle
        else:
            fine = middle
    return clustered(mesh, coarse)
