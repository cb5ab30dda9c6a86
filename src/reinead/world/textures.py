"""Procedural textures for the embedded objects: stripes, checks, dots and smooth noise.

Each texture is an S x S x 3 float32 image in [0, 1], drawn from two colours and a
random number generator, so an object's look is fixed by its seed.
"""

from __future__ import annotations

import numpy as np

PATTERNS = ("plain", "stripes", "checks", "dots", "noise")


def _grid(size: int) -> tuple[np.ndarray, np.ndarray]:
    coords = (np.arange(size) + 0.5) / size
    return np.meshgrid(coords, coords)


def _mix(weight: np.ndarray, first: np.ndarray, second: np.ndarray) -> np.ndarray:
    return weight[..., None] * first + (1.0 - weight[..., None]) * second


def smooth_noise(rng: np.random.Generator, size: int, cells: int) -> np.ndarray:
    """Value noise in [0, 1]: a cells x cells random grid, bilinearly upsampled to size."""
    grid = rng.random((cells + 1, cells + 1))
    position = np.linspace(0.0, cells, size, endpoint=False) + cells / (2.0 * size)
    index = np.minimum(position.astype(int), cells - 1)
    frac = position - index
    rows = grid[index] * (1 - frac)[:, None] + grid[index + 1] * frac[:, None]
    return rows[:, index] * (1 - frac)[None, :] + rows[:, index + 1] * frac[None, :]


def procedural_texture(
    rng: np.random.Generator,
    size: int,
    first: np.ndarray,
    second: np.ndarray,
    pattern: str | None = None,
) -> np.ndarray:
    """One texture of the given (or a random) pattern, in the two colours.

    Args:
        rng: the generator every random choice is drawn from.
        size: side of the square texture in texels.
        first, second: RGB colours in [0, 1].
        pattern: one of PATTERNS, or None for a random one.
    """
    pattern = PATTERNS[rng.integers(len(PATTERNS))] if pattern is None else pattern
    x, y = _grid(size)
    if pattern == "plain":
        weight = 0.9 + 0.1 * smooth_noise(rng, size, 4)
        return (weight[..., None] * first).clip(0, 1).astype(np.float32)
    if pattern == "stripes":
        frequency = rng.integers(2, 7)
        angle = rng.choice([0.0, np.pi / 2, np.pi / 4])
        phase = np.cos(angle) * x + np.sin(angle) * y
        weight = (np.floor(phase * frequency * 2) % 2).astype(np.float64)
    elif pattern == "checks":
        frequency = rng.integers(2, 6)
        weight = ((np.floor(x * frequency) + np.floor(y * frequency)) % 2).astype(np.float64)
    elif pattern == "dots":
        frequency = rng.integers(3, 7)
        radius = rng.uniform(0.18, 0.35)
        cx, cy = (x * frequency) % 1.0 - 0.5, (y * frequency) % 1.0 - 0.5
        weight = (np.hypot(cx, cy) < radius).astype(np.float64)
    elif pattern == "noise":
        weight = smooth_noise(rng, size, int(rng.integers(3, 8)))
    else:
        raise ValueError(f"unknown texture pattern {pattern!r}; choose from {PATTERNS}")
    return _mix(weight, first, second).clip(0, 1).astype(np.float32)
