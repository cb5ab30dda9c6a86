"""The detection world's distractors: other objects of the library stood around the target, where
they hide no part of it.

Distractors stand on the target's floor, beside and behind it, each turned and scaled at random.
One is placed only where it hides no part of the target from any camera state of the clear
region (yaw in CLEAR_YAW, pitch in CLEAR_PITCH): for every camera of a fine grid over that
region, its bounding sphere is either wholly farther than the target's or outside the target's
cone of view.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from reinead.errors import ConfigError
from reinead.world.camera import Camera, rotation_yaw
from reinead.world.mesh import TexturedMesh

CLEAR_YAW = (-60.0, 60.0)  # degrees: camera states from which no distractor may hide the target
CLEAR_PITCH = (0.0, 35.0)
DISTANCE = (1.4, 3.2)  # distractor centres from the target's, on the floor
BEARING = 110.0  # degrees either side of straight behind the target (+z)
SCALE = (0.6, 1.0)  # distractor size relative to its unit box
CLEARANCE = 0.05  # added to every bounding sphere's radius in the visibility test
TRIES = 200


def clear_cameras(camera: Camera, step: float = 2.5) -> np.ndarray:
    """K x 3 camera positions on a grid of `step` degrees over the clear region."""
    yaws = np.linspace(*CLEAR_YAW, round((CLEAR_YAW[1] - CLEAR_YAW[0]) / step) + 1)
    pitches = np.linspace(*CLEAR_PITCH, round((CLEAR_PITCH[1] - CLEAR_PITCH[0]) / step) + 1)
    return np.array([camera.position(yaw, pitch) for yaw in yaws for pitch in pitches])


def hides_nothing(centre: np.ndarray, radius: float, target_radius: float, cameras: np.ndarray) -> bool:
    """Whether a sphere hides no point of the target's bounding sphere (at the origin) from any
    of the K x 3 cameras: for each, it lies wholly farther away, or outside the target's cone."""
    to_target, to_sphere = -cameras, centre - cameras
    target_distance = np.linalg.norm(to_target, axis=1)
    sphere_distance = np.linalg.norm(to_sphere, axis=1)
    farther = sphere_distance - radius >= target_distance + target_radius
    cosine = (to_target * to_sphere).sum(1) / (target_distance * sphere_distance)
    apart = np.arccos(np.clip(cosine, -1, 1))
    cones = (np.arcsin(np.minimum(1, target_radius / target_distance))
             + np.arcsin(np.minimum(1, radius / sphere_distance)))
    return bool(np.all(farther | (apart > cones)))


def place_distractors(
    meshes: Sequence[TexturedMesh], floor: float, target_radius: float, half_width: float,
    cameras: np.ndarray, rng: np.random.Generator,
) -> list[np.ndarray]:
    """World vertices of each distractor, stood on the floor clear of the target's views and of
    each other (bounding discs apart), inside the room; drawn from `rng` by rejection."""
    placed: list[tuple[np.ndarray, float]] = []
    posed = []
    for number, mesh in enumerate(meshes):
        for _ in range(TRIES):
            distance, bearing = rng.uniform(*DISTANCE), math.radians(rng.uniform(-BEARING, BEARING))
            local = rng.uniform(*SCALE) * mesh.vertices.astype(np.float64) @ rotation_yaw(rng.uniform(0, 360)).T
            radius = float(np.linalg.norm(local, axis=1).max()) + CLEARANCE
            centre = np.array([distance * math.sin(bearing), floor - local[:, 1].min(), distance * math.cos(bearing)])
            if distance + radius > half_width - 0.5:
                continue
            if any(np.hypot(*(centre - other)[[0, 2]]) < radius + other_radius for other, other_radius in placed):
                continue
            if hides_nothing(centre, radius, target_radius, cameras):
                placed.append((centre, radius))
                posed.append((local + centre).astype(np.float32))
                break
        else:
            raise ConfigError(f"found no place for distractor {number + 1} of {len(meshes)} clear of the "
                              "target's views: use fewer distractors")
    return posed


def choose_distractors(labels: np.ndarray, target: int, count: int, rng: np.random.Generator) -> np.ndarray:
    """Indices of `count` assets of the split whose class is not the target's (distinct while
    there are enough of them)."""
    others = np.flatnonzero(labels != labels[target])
    if count and len(others) == 0:
        raise ConfigError("distractors need assets of another class than the target's: "
                          "the world has a single class")
    return rng.choice(others, size=count, replace=count > len(others))
