"""The physics of the patch: coverage, foreshortening, occlusion, shapes, and refusals."""

import math

import numpy as np
import pytest
import torch

from reinead.errors import ConfigError
from reinead.world.patch import SHAPES, front_box, outline, polygon_area, texture_mask


def patch_pixels(world, scene, states):
    grey = torch.full((3, 4, 4), 0.5)
    out = world.render([scene] * len(states), np.asarray(states, dtype=float), grey)
    return out.patch_mask.sum(dim=(1, 2, 3)).numpy()


@pytest.mark.parametrize("shape", SHAPES)
@pytest.mark.parametrize("fraction", [0.1, 0.3])
def test_front_view_coverage_is_the_requested_share_of_the_box(sharp_world, shape, fraction):
    for index in range(2):
        scene = sharp_world.scene("train", index, shape=shape, fraction=fraction)
        low, high = front_box(scene.asset.mesh, sharp_world.camera)
        box = float(np.prod(high - low))
        covered = patch_pixels(sharp_world, scene, [(0, 0)])[0]
        assert covered / box == pytest.approx(fraction, rel=0.15), (shape, index)


def test_patch_covers_fewer_pixels_from_the_side(sharp_world):
    scene = sharp_world.scene("train", 2)  # a house: a flat wall
    states = [(0, 0), (45, 0), (70, 0)]
    front, side, steep = patch_pixels(sharp_world, scene, states)
    assert front > side > steep
    # The pixel counts follow the perspective projection of the sticker's outline.
    for (yaw, pitch), count in zip(states, (front, side, steep), strict=True):
        projected = sharp_world.camera.project(scene.patch.vertices[1:].astype(float), yaw, pitch)
        assert count == pytest.approx(abs(polygon_area(projected)), rel=0.1)
    assert side / front < math.cos(math.radians(45)) + 0.05


def test_patch_is_hidden_from_behind(sharp_world):
    for index in range(sharp_world.num_scenes("train")):
        scene = sharp_world.scene("train", index)
        behind = patch_pixels(sharp_world, scene, [(180, 0), (160, 10)])
        assert behind.max() == 0


def test_patch_normal_faces_the_front_camera(sharp_world):
    scene = sharp_world.scene("train", 0)
    assert scene.patch.normal[2] < -0.5  # the front view looks along +z


@pytest.mark.parametrize("shape", SHAPES)
def test_texture_mask_matches_outline_area(shape):
    mask = texture_mask(shape, 64, 64)
    assert mask.mean() == pytest.approx(abs(polygon_area(outline(shape))) / 4.0, abs=0.03)


def test_rectangle_mask_is_full_and_star_is_smallest():
    assert texture_mask("rectangle", 8, 8).all()
    areas = {shape: texture_mask(shape, 32, 32).mean() for shape in SHAPES}
    assert min(areas, key=areas.get) == "star"


@pytest.mark.parametrize("fraction", [0.0, -0.1, 0.61, 1.0])
def test_fraction_outside_range_is_refused(small_world, fraction):
    with pytest.raises(ConfigError, match="fraction"):
        small_world.scene("train", 0, fraction=fraction)


def test_unknown_shape_is_refused(small_world):
    with pytest.raises(ConfigError, match="unknown patch shape 'blob'"):
        small_world.scene("train", 0, shape="blob")


def test_world_patch_mask_is_the_shape_on_the_texture_grid(small_world):
    mask = small_world.patch_mask("ellipse")
    assert mask.shape == (1, 32, 32) and mask[0, 16, 16] == 1 and mask[0, 0, 0] == 0
    assert small_world.patch_mask().all()  # the default rectangle covers its texture
