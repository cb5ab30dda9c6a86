"""The detection world's room: a closed box of tiled floor, walls and ceiling around the target.

The floor lies just under the target's lowest point and the walls and ceiling far beyond it, so
every ray from a camera inside hits something and no view shows the background colour (a ground
plane alone cannot do that: at pitch 0 its horizon crosses the middle of the image). Floor and
walls are tiled with seamless procedural textures (`surroundings` stacks them as its first two
layers).
"""

from __future__ import annotations

import colorsys

import numpy as np

FLOOR_TILE = 1.0  # side of one repeat of the ground texture, in units of the target's box
WALL_TILE = 3.0
ROOM_HEIGHT = 6.0
GROUND, BACKDROP = 0, 1  # texture layers of the room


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
