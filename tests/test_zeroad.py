"""0 A.D.'s meshes: the PMD reader on files written here by hand, and `reinead data 0ad` on a small
archive of the same layout as Debian's `0ad-data` (no game data is downloaded or shipped)."""

import struct

import numpy as np
import pytest

from reinead.errors import AssetError
from reinead.world.pmd import read_pmd

SQUARE = np.array([[-1, 0, 0], [1, 0, 0], [1, 2, 0], [-1, 2, 0]], np.float32)
"""A 2 x 2 square standing in the plane z = 0 (Y up), its UVs the corners of the texture."""
SQUARE_UVS = np.array([[0, 1], [1, 1], [1, 0], [0, 0]], np.float32)
SQUARE_FACES = np.array([[0, 1, 2], [0, 2, 3]])


def pmd_bytes(positions=SQUARE, uvs=SQUARE_UVS, faces=SQUARE_FACES, version=4, uv_sets=1) -> bytes:
    """A PMD file of a still mesh, written from its layout: no bones, no prop points; the second
    and later UV sets are junk a reader must skip."""
    vertices = b""
    for position, uv in zip(positions, uvs, strict=True):
        sets = [*uv] + [7.0, 7.0] * (uv_sets - 1)
        vertices += struct.pack(f"<6f{2 * uv_sets}f", *position, 0, 0, -1, *sets)
        vertices += struct.pack("<4B4f", 255, 255, 255, 255, 0, 0, 0, 0)
    counts = struct.pack("<II", len(positions), uv_sets) if version >= 4 else struct.pack("<I", len(positions))
    body = counts + vertices + struct.pack("<I", len(faces)) + np.asarray(faces, "<u2").tobytes()
    body += struct.pack("<I", 0) + (struct.pack("<I", 0) if version >= 2 else b"")
    return b"PSMD" + struct.pack("<II", version, len(body)) + body


@pytest.mark.parametrize(("version", "uv_sets"), [(4, 1), (4, 2), (3, 1), (1, 1)])
def test_a_pmd_file_reads_back_its_vertices_uvs_and_faces(version, uv_sets):
    mesh = read_pmd(pmd_bytes(version=version, uv_sets=uv_sets))
    assert np.array_equal(mesh.positions, SQUARE) and np.array_equal(mesh.uvs, SQUARE_UVS)
    assert np.array_equal(mesh.faces, SQUARE_FACES) and mesh.faces.dtype == np.int64
    assert np.array_equal(mesh.normals, np.tile([0, 0, -1], (4, 1)))


def test_a_pmd_reader_refuses_what_is_not_a_whole_pmd_file():
    good = pmd_bytes()
    with pytest.raises(AssetError, match="not a PMD file"):
        read_pmd(b"GLTF" + good[4:])
    with pytest.raises(AssetError, match="version 5"):
        read_pmd(good[:4] + struct.pack("<I", 5) + good[8:])
    with pytest.raises(AssetError, match="ends inside its faces"):
        read_pmd(good[:-14])
    with pytest.raises(AssetError, match="names vertex 9 of 4"):
        read_pmd(pmd_bytes(faces=[[0, 1, 9]]))
