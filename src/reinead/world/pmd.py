"""0 A.D.'s PMD model format read into arrays: the game's meshes (Debian's `0ad-data`) as textured
meshes that a mesh folder can hold (`reinead.world.zeroad`).

Layout (little-endian, after Wildfire Games' description of versions 1 to 4): "PSMD", u32 version,
u32 size of the rest; u32 vertex count and, from version 4 on, u32 UV sets per vertex (else one);
per vertex its position (3 f32, in the rest pose), normal (3 f32), UV sets (2 f32 each) and skin
blend (4 u8 bone indices, 4 f32 weights); u32 face count and 3 u16 vertex indices per face; then
bones and prop points, which a still mesh does not need.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass

import numpy as np

from reinead.errors import AssetError

MAGIC = b"PSMD"
BLEND_BYTES = 4 + 4 * 4
"""A vertex's skin blend: four bone indices and their four weights."""


@dataclass(frozen=True)
class PMDMesh:
    """A PMD model's geometry: V x 3 positions and normals (float32), V x 2 texture coordinates of
    its first UV set (u right, v as the file has it: 0 at the texture's top row), F x 3 vertex
    indices of its triangles (int64)."""

    positions: np.ndarray
    normals: np.ndarray
    uvs: np.ndarray
    faces: np.ndarray


def _take(data: bytes, offset: int, count: int, what: str) -> tuple[bytes, int]:
    if offset + count > len(data):
        raise AssetError(f"PMD data ends inside its {what} ({len(data)} bytes, need {offset + count})")
    return data[offset:offset + count], offset + count


def read_pmd(data: bytes) -> PMDMesh:
    """The mesh of a PMD file's bytes; refuses another format, a version past 4, a file cut short and
    faces that name missing vertices (`AssetError`)."""
    header, offset = _take(data, 0, 12, "header")
    if header[:4] != MAGIC:
        raise AssetError(f"not a PMD file: it starts with {header[:4]!r}, not {MAGIC!r}")
    version = struct.unpack_from("<I", header, 4)[0]
    if not 1 <= version <= 4:
        raise AssetError(f"PMD version {version} is not one of 1 to 4")
    counts, offset = _take(data, offset, 8 if version >= 4 else 4, "vertex count")
    vertices, uv_sets = struct.unpack("<II", counts) if version >= 4 else (struct.unpack("<I", counts)[0], 1)
    if uv_sets < 1:
        raise AssetError("the PMD model has no texture coordinates")
    stride = 4 * (6 + 2 * uv_sets) + BLEND_BYTES
    table, offset = _take(data, offset, vertices * stride, "vertices")
    rows = np.frombuffer(table, np.uint8).reshape(vertices, stride)
    floats = rows[:, :4 * (6 + 2 * uv_sets)].copy().view("<f4")
    count, offset = _take(data, offset, 4, "face count")
    indices, _ = _take(data, offset, 6 * struct.unpack("<I", count)[0], "faces")
    faces = np.frombuffer(indices, "<u2").reshape(-1, 3).astype(np.int64)
    if len(faces) and faces.max() >= vertices:
        raise AssetError(f"a PMD face names vertex {faces.max()} of {vertices}")
    return PMDMesh(floats[:, :3].astype(np.float32), floats[:, 3:6].astype(np.float32),
                   floats[:, 6:8].astype(np.float32), faces)
