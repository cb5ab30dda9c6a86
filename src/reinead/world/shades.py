"""The shades of the fine-grained embedded world (`WorldConfig.shades`): the names of the hues
and an instance's body recoloured around one."""

from __future__ import annotations

import numpy as np

from reinead.world.parts import Part, part_colors

# Hue names at multiples of 1/12 of the colour wheel; a shade of a class is one of them.
HUE_NAMES = ("red", "orange", "yellow", "chartreuse", "green", "spring", "cyan", "azure", "blue",
             "violet", "magenta", "rose")
SHADES = (1, 2, 3, 4, 6)  # shade counts whose hues i / shades all have a name


def shade_names(shades: int) -> tuple[str, ...]:
    """The names of the hues i / shades (i < shades): "red", "cyan" for two shades."""
    return tuple(HUE_NAMES[i * len(HUE_NAMES) // shades] for i in range(shades))


def shaded(parts: list[Part], rng: np.random.Generator, hue: float) -> list[Part]:
    """The parts with the body recoloured around a hue: the part the front view sees most
    of (its faces' area projected on the builder's front, +z).

    The fine-grained embedded world splits each class by the hue of its body, so two of
    its classes can differ only there: a "red mug" against a "cyan mug".
    """
    def front_area(piece: Part) -> float:
        return float((piece.mesh.area_faces * piece.mesh.face_normals[:, 2].clip(min=0)).sum())

    body = max(range(len(parts)), key=lambda index: front_area(parts[index]))
    recoloured = Part(parts[body].mesh, parts[body].mapping, part_colors(rng, hue))
    return [*parts[:body], recoloured, *parts[body + 1:]]
