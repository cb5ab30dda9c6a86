"""The face budget: vertex clustering keeps the shape and the texture of a mesh with too many faces."""

import numpy as np
import pytest
import trimesh
from PIL import Image

from reinead.errors import ConfigError
from reinead.world.decimate import clustered, decimated
from reinead.world.meshfolder import to_textured_mesh
from reinead.world.world import World, WorldConfig


def textured_sphere(subdivisions: int = 4) -> trimesh.Trimesh:
    """An icosphere (5,120 faces at 4 subdivisions) textured by height: its upper half reads the
    texture's top row, its lower half the bottom row."""
    sphere = trimesh.creation.icosphere(subdivisions=subdivisions, radius=2.0)
    uv = np.stack([np.full(len(sphere.vertices), 0.5), (sphere.vertices[:, 1] > 0) * 0.5 + 0.25], axis=1)
    texture = Image.fromarray(np.concatenate([np.full((4, 8, 3), (0, 0, 255)), np.full((4, 8, 3), (255, 0, 0))])
                              .astype(np.uint8)[::-1].copy())
    sphere.visual = trimesh.visual.TextureVisuals(uv=uv, image=texture)
    return sphere


def area(mesh) -> float:
    corners = mesh.triangles.astype(np.float64)
    return 0.5 * np.linalg.norm(np.cross(corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0]), axis=1).sum()


def test_a_mesh_over_its_face_budget_keeps_its_shape_and_its_faces_texture():
    """5,120 faces to at most 500: the vertices stay on the sphere (radius 0.5 in the unit box), the
    surface's area within 5 %, each surviving face with its own corners' texture coordinates."""
    sphere = to_textured_mesh(textured_sphere(), 8)
    small = decimated(sphere, 500)
    assert 250 <= len(small.faces) <= 500 < len(sphere.faces)
    radius = np.linalg.norm(small.vertices, axis=1)
    assert radius.min() > 0.45 and radius.max() <= 0.5 + 1e-5
    assert abs(area(small) / area(sphere) - 1) < 0.05
    rows = {corners.tobytes() for corners in sphere.face_uvs}
    assert all(corners.tobytes() in rows for corners in small.face_uvs)
    assert decimated(sphere, 10_000) is sphere


def test_a_finer_grid_keeps_more_faces():
    sphere = to_textured_mesh(textured_sphere(), 8)
    counts = [len(clustered(sphere, cells).faces) for cells in (4, 8, 16, 32)]
    assert counts == sorted(counts) and counts[0] < counts[-1]


def test_the_world_reads_a_folder_within_its_face_budget(tmp_path):
    for i in range(2):
        (tmp_path / "ball").mkdir(exist_ok=True)
        textured_sphere().export(tmp_path / "ball" / f"ball_{i}.obj")
    world = World(WorldConfig(source=str(tmp_path), face_budget=300))
    assert len(world.scene("train", 0, patched=False).asset.mesh.faces) <= 300
    assert len(World(WorldConfig(source=str(tmp_path))).scene("train", 0, patched=False).asset.mesh.faces) == 5120
    with pytest.raises(ConfigError, match=r"world\.face_budget"):
        WorldConfig(source=str(tmp_path), face_budget=10)
