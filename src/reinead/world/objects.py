"""The embedded object library: twelve classes built from trimesh primitives.

Every class is a small function of a random generator that returns the object's parts:
proportions, colours and procedural textures are drawn from the generator, so an
instance is fixed by its seed and the library needs nothing downloaded. Builders model an
object with y up and its front towards +z; `assemble` turns it by 180 degrees about y, so
the front faces -z, the side the camera sees at yaw = pitch = 0 (see `camera`).
Parts of one material (a chair's legs) share a tile of the object's texture atlas (`parts`). A
shade (`shades.shaded`) recolours an instance's body around a given hue: the fine-grained world's
classes.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
import trimesh

from reinead.world.mesh import (
    TexturedMesh,
    box_projection_uvs,
    cylinder_projection_uvs,
    normalized,
)
from reinead.world.parts import Part, at, box, cone, cylinder, lathe, part, sphere
from reinead.world.shades import shaded
from reinead.world.textures import procedural_texture


def mug(rng: np.random.Generator) -> list[Part]:
    radius, height = rng.uniform(0.3, 0.45), rng.uniform(0.6, 1.0)
    major = height * rng.uniform(0.17, 0.23)
    handle = trimesh.creation.torus(major, rng.uniform(0.04, 0.07), 24, 12)
    body = cylinder(radius, height, (0, height / 2, 0))
    return [part(rng, [body], "cylinder"), part(rng, [at(handle, (radius + major * 0.6, height / 2, 0))])]


def bottle(rng: np.random.Generator) -> list[Part]:
    radius, body = rng.uniform(0.18, 0.28), rng.uniform(0.55, 0.85)
    neck_radius, shoulder, neck = radius * rng.uniform(0.3, 0.45), rng.uniform(0.1, 0.2), rng.uniform(0.15, 0.3)
    top = body + shoulder + neck
    profile = [(0, 0), (radius, 0), (radius, body), (neck_radius, body + shoulder), (neck_radius, top), (0, top)]
    cap = cylinder(neck_radius * 1.15, 0.06, (0, top + 0.03, 0))
    return [part(rng, [lathe(profile)], "cylinder"), part(rng, [cap], "cylinder")]


def chair(rng: np.random.Generator) -> list[Part]:
    width, depth, seat = rng.uniform(0.45, 0.65), rng.uniform(0.45, 0.6), rng.uniform(0.42, 0.55)
    back, leg = rng.uniform(0.4, 0.6), rng.uniform(0.04, 0.06)
    legs = [box((leg, seat, leg), (sx * (width - leg) / 2, seat / 2, sz * (depth - leg) / 2))
            for sx in (-1, 1) for sz in (-1, 1)]
    apron = box((width * 0.9, 0.08, 0.03), (0, seat - 0.08, depth / 2 - 0.03))
    return [
        part(rng, [box((width, 0.06, depth), (0, seat, 0)), apron]),
        part(rng, legs),
        part(rng, [box((width, back, 0.05), (0, seat + back / 2, -depth / 2 + 0.025))]),
    ]


def table(rng: np.random.Generator) -> list[Part]:
    width, depth, height = rng.uniform(0.8, 1.2), rng.uniform(0.5, 0.8), rng.uniform(0.55, 0.8)
    leg = rng.uniform(0.05, 0.08)
    legs = [box((leg, height, leg), (sx * (width - leg) / 2, height / 2, sz * (depth - leg) / 2))
            for sx in (-1, 1) for sz in (-1, 1)]
    panel = box((width * 0.9, height * 0.35, 0.03), (0, height * 0.45, depth / 2 - leg))
    return [part(rng, [box((width, 0.06, depth), (0, height, 0))]), part(rng, legs), part(rng, [panel])]


def lamp(rng: np.random.Generator) -> list[Part]:
    pole, base = rng.uniform(0.85, 1.2), rng.uniform(0.18, 0.28)
    bottom, top, shade = rng.uniform(0.2, 0.28), rng.uniform(0.08, 0.15), rng.uniform(0.2, 0.3)
    shade_mesh = lathe([(0, 0), (bottom, 0), (top, shade), (0, shade)])
    shade_mesh.apply_translation((0, pole - shade * 0.4, 0))
    return [
        part(rng, [cylinder(base, 0.05, (0, 0.025, 0)), cylinder(0.03, pole, (0, pole / 2, 0))], "cylinder"),
        part(rng, [shade_mesh], "cylinder"),
    ]


def car(rng: np.random.Generator) -> list[Part]:
    length, height, width = rng.uniform(1.0, 1.4), rng.uniform(0.25, 0.35), rng.uniform(0.5, 0.6)
    wheel = rng.uniform(0.12, 0.17)
    cabin = rng.uniform(0.2, 0.28)
    wheels = [cylinder(wheel, 0.08, (sx * length * 0.32, wheel, sz * width / 2), axis="z")
              for sx in (-1, 1) for sz in (-1, 1)]
    body = box((length, height, width), (0, wheel + height / 2, 0))
    top = box((length * rng.uniform(0.45, 0.6), cabin, width * 0.9),
              (rng.uniform(-0.1, 0.05) * length, wheel + height + cabin / 2, 0))
    return [part(rng, [body]), part(rng, [top]), part(rng, wheels, hue=0.0)]


def house(rng: np.random.Generator) -> list[Part]:
    width, depth, height = rng.uniform(0.8, 1.1), rng.uniform(0.7, 0.9), rng.uniform(0.5, 0.8)
    roof = rng.uniform(0.3, 0.5)
    w, d = width / 2 + 0.05, depth / 2 + 0.05
    vertices = np.array([[-w, height, -d], [w, height, -d], [w, height, d], [-w, height, d],
                         [-w, height + roof, 0], [w, height + roof, 0]])
    faces = np.array([[0, 1, 2], [0, 2, 3], [3, 2, 5], [3, 5, 4], [1, 0, 4], [1, 4, 5],
                      [0, 3, 4], [2, 1, 5]])
    door = box((width * 0.2, height * 0.55, 0.03), (rng.uniform(-0.25, 0.25) * width, height * 0.275, depth / 2))
    chimney = box((0.1, roof, 0.1), (width * 0.3, height + roof * 0.8, -depth * 0.2))
    return [
        part(rng, [box((width, height, depth), (0, height / 2, 0)), door]),
        part(rng, [trimesh.Trimesh(vertices, faces, process=False), chimney], hue=0.02),
    ]


def tree(rng: np.random.Generator) -> list[Part]:
    trunk, radius = rng.uniform(0.2, 0.35), rng.uniform(0.06, 0.1)
    crown = rng.uniform(0.35, 0.5)
    if rng.random() < 0.5:
        levels = int(rng.integers(2, 4))
        foliage = [cone(crown * (1 - 0.2 * i), crown * 1.1, (0, trunk + i * crown * 0.55, 0)) for i in range(levels)]
    else:
        foliage = [sphere(crown, (0, trunk + crown * 0.8, 0))]
    return [part(rng, [cylinder(radius, trunk, (0, trunk / 2, 0))], "cylinder", hue=0.08),
            part(rng, foliage, "cylinder", hue=0.33)]


def rocket(rng: np.random.Generator) -> list[Part]:
    radius, body, nose = rng.uniform(0.12, 0.18), rng.uniform(0.7, 1.0), rng.uniform(0.25, 0.4)
    fins = int(rng.integers(3, 5))
    fin_meshes = []
    for i in range(fins):
        fin = box((0.02, 0.25, 0.2), (0, 0.125, radius + 0.1))
        fin.apply_transform(trimesh.transformations.rotation_matrix(2 * math.pi * i / fins + math.pi / fins, [0, 1, 0]))
        fin_meshes.append(fin)
    window = cylinder(radius * 0.45, 0.04, (0, body * 0.65, radius), axis="z")
    return [part(rng, [cylinder(radius, body, (0, body / 2, 0))], "cylinder"),
            part(rng, [cone(radius, nose, (0, body, 0)), *fin_meshes], "cylinder"),
            part(rng, [window])]


def snowman(rng: np.random.Generator) -> list[Part]:
    bottom = rng.uniform(0.3, 0.38)
    middle = bottom * rng.uniform(0.68, 0.8)
    head = middle * rng.uniform(0.65, 0.78)
    y1, y2 = bottom, 2 * bottom + middle * 0.85
    y3 = y2 + middle + head * 0.85
    nose = trimesh.creation.cone(radius=head * 0.18, height=head * 0.9, sections=12)
    hat = cylinder(head * 0.7, head * 0.8, (0, y3 + head * 1.2, 0))
    return [
        part(rng, [sphere(bottom, (0, y1, 0)), sphere(middle, (0, y2, 0)), sphere(head, (0, y3, 0))], "cylinder"),
        part(rng, [at(nose, (0, y3, head * 0.9))], hue=0.07),
        part(rng, [hat, cylinder(head * 1.0, 0.03, (0, y3 + head * 0.8, 0))], "cylinder"),
    ]


def bench(rng: np.random.Generator) -> list[Part]:
    length, depth, seat = rng.uniform(1.2, 1.6), rng.uniform(0.35, 0.45), rng.uniform(0.38, 0.45)
    back = rng.uniform(0.3, 0.45)
    planks = [box((length, 0.05, depth / 3 - 0.02), (0, seat, (i - 1) * depth / 3)) for i in range(3)]
    backrest = [box((length, back / 3 - 0.03, 0.04), (0, seat + 0.1 + (i + 0.5) * back / 3, -depth / 2))
                for i in range(3)]
    legs = [box((0.06, seat, depth), (sx * length * 0.4, seat / 2, 0)) for sx in (-1, 1)]
    posts = [box((0.05, back + 0.1, 0.05), (sx * length * 0.4, seat + (back + 0.1) / 2, -depth / 2 - 0.04))
             for sx in (-1, 1)]
    return [part(rng, planks + backrest, hue=0.08), part(rng, legs + posts)]


def mushroom(rng: np.random.Generator) -> list[Part]:
    stem, radius = rng.uniform(0.5, 0.65), rng.uniform(0.17, 0.24)
    cap, flat = rng.uniform(0.27, 0.35), rng.uniform(0.5, 0.8)
    angles = np.linspace(0.0, math.pi / 2, 10)
    profile = [(0.0, 0.0)] + [(cap * math.cos(a), cap * flat * math.sin(a)) for a in angles]
    cap_mesh = lathe(profile)
    cap_mesh.apply_translation((0, stem * 0.9, 0))
    return [part(rng, [cylinder(radius, stem, (0, stem / 2, 0))], "cylinder"),
            part(rng, [cap_mesh], "cylinder")]


CLASSES: dict[str, Callable[[np.random.Generator], list[Part]]] = {
    builder.__name__: builder
    for builder in (mug, bottle, chair, table, lamp, car, house, tree, rocket, snowman, bench, mushroom)
}


def assemble(parts: list[Part], rng: np.random.Generator, texture_size: int) -> TexturedMesh:
    """One textured mesh from the parts: each part gets a tile of a square texture atlas."""
    grid = math.ceil(math.sqrt(len(parts)))
    tile = texture_size // grid
    atlas = np.zeros((texture_size, texture_size, 3), dtype=np.float32)
    vertices, faces, uvs, offset = [], [], [], 0
    margin = 1.0 / tile  # keep bilinear lookups inside the tile
    for index, piece in enumerate(parts):
        row, col = divmod(index, grid)
        atlas[row * tile:(row + 1) * tile, col * tile:(col + 1) * tile] = procedural_texture(
            rng, tile, *piece.colors)
        mapping = cylinder_projection_uvs if piece.mapping == "cylinder" else box_projection_uvs
        local = mapping(piece.mesh.vertices, piece.mesh.faces)
        local = margin + local * (1.0 - 2.0 * margin)
        uvs.append((np.stack([col + local[..., 0], row + local[..., 1]], -1) * tile) / texture_size)
        vertices.append(piece.mesh.vertices)
        faces.append(piece.mesh.faces + offset)
        offset += len(piece.mesh.vertices)
    facing_camera = np.array([-1.0, 1.0, -1.0])  # 180 degrees about y: the front to -z
    mesh = TexturedMesh(
        (np.concatenate(vertices) * facing_camera).astype(np.float32),
        np.concatenate(faces).astype(np.int64),
        np.concatenate(uvs).astype(np.float32),
        atlas,
    )
    return normalized(mesh)


def build_object(class_name: str, seed: int | np.random.SeedSequence, texture_size: int = 128,
                 hue: float | None = None) -> TexturedMesh:
    """The instance of a class that a seed fixes; with a hue, its body is of that shade."""
    rng = np.random.default_rng(seed)
    parts = CLASSES[class_name](rng)
    return assemble(parts if hue is None else shaded(parts, rng, hue), rng, texture_size)
