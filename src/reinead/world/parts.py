"""The parts an embedded object is built from: trimesh primitives of one material each.

A builder (`objects`) models an object with y up and its front towards +z from these primitives,
and groups them into `Part`s, each with its uv mapping and the two colours of its texture, drawn
from the builder's random generator.
"""

from __future__ import annotations

import colorsys
import math
from dataclasses import dataclass

import numpy as np
import trimesh


@dataclass(frozen=True)
class Part:
    """A piece of one material: its mesh, its uv mapping and the colours of its texture."""

    mesh: trimesh.Trimesh
    mapping: str  # "box" or "cylinder"
    colors: tuple[np.ndarray, np.ndarray]


_UP = trimesh.transformations.rotation_matrix(-math.pi / 2, [1, 0, 0])  # maps +z to +y


def at(mesh: trimesh.Trimesh, centre: tuple[float, float, float]) -> trimesh.Trimesh:
    """The mesh moved by `centre`, in place."""
    mesh.apply_translation(centre)
    return mesh


def box(extents: tuple[float, float, float], centre: tuple[float, float, float]) -> trimesh.Trimesh:
    """An axis-aligned box with the given (x, y, z) extents."""
    return at(trimesh.creation.box(extents=extents), centre)


def cylinder(
    radius: float, height: float, centre: tuple[float, float, float], axis: str = "y"
) -> trimesh.Trimesh:
    """A cylinder along the y (upright) or z (facing the camera) or x axis."""
    mesh = trimesh.creation.cylinder(radius=radius, height=height, sections=24)
    if axis == "y":
        mesh.apply_transform(_UP)
    elif axis == "x":
        mesh.apply_transform(trimesh.transformations.rotation_matrix(math.pi / 2, [0, 1, 0]))
    return at(mesh, centre)


def cone(radius: float, height: float, base: tuple[float, float, float]) -> trimesh.Trimesh:
    """An upright cone whose base centre is at `base`."""
    mesh = trimesh.creation.cone(radius=radius, height=height, sections=24)
    mesh.apply_transform(_UP)
    return at(mesh, base)


def sphere(radius: float, centre: tuple[float, float, float]) -> trimesh.Trimesh:
    return at(trimesh.creation.icosphere(subdivisions=2, radius=radius), centre)


def lathe(profile: list[tuple[float, float]]) -> trimesh.Trimesh:
    """An upright solid of revolution of a (radius, height) profile, bottom to top."""
    mesh = trimesh.creation.revolve(np.asarray(profile, dtype=np.float64), sections=24)
    mesh.apply_transform(_UP)
    return mesh


def color(rng: np.random.Generator, hue: float | None = None) -> np.ndarray:
    """An RGB colour in [0, 1]: of a random hue, or of one near `hue`."""
    hue = rng.random() if hue is None else (hue + rng.uniform(-0.05, 0.05)) % 1.0
    rgb = colorsys.hsv_to_rgb(hue, rng.uniform(0.35, 0.9), rng.uniform(0.45, 1.0))
    return np.array(rgb, dtype=np.float32)


def part_colors(rng: np.random.Generator, hue: float | None = None) -> tuple[np.ndarray, np.ndarray]:
    """The two colours of a part's texture, the second's hue a little past the first's."""
    return color(rng, hue), color(rng, None if hue is None else hue + 0.08)


def part(
    rng: np.random.Generator, meshes: list[trimesh.Trimesh], mapping: str = "box",
    hue: float | None = None,
) -> Part:
    return Part(trimesh.util.concatenate(meshes), mapping, part_colors(rng, hue))
