"""Where the patch sits: the paper's front placement, and a placement drawn per scene whose patch
faces its own view, shows at t = 0 and hides when the camera turns the other way."""

import re

import numpy as np
import pytest
import torch

from reinead.errors import ConfigError
from reinead.world.patch import FRONT, front_box
from reinead.world.placement import PlacementConfig, placement_views
from reinead.world.world import World, WorldConfig

RANDOM = PlacementConfig(mode="random")
CONFIG = WorldConfig(classes=("mug", "house", "bottle", "car"), train_instances=6, test_instances=6,
                     image_size=96, patch_placement=RANDOM)


@pytest.fixture(scope="module")
def placed() -> World:
    return World(CONFIG)


def patch_pixels(world: World, scene, states) -> np.ndarray:
    out = world.render([scene] * len(states), np.asarray(states, dtype=float), torch.full((3, 2, 2), 0.5))
    return out.patch_mask.sum(dim=(1, 2, 3)).numpy()


def scenes(world: World, split: str) -> list:
    return [world.scene(split, index) for index in range(world.num_scenes(split))]


def test_the_paper_places_every_patch_from_the_front(small_world):
    assert small_world.config.patch_placement.mode == "front"
    assert list(placement_views(small_world.config.patch_placement, 0, "test", 3)) == []
    assert {small_world.scene("train", index).patch.view for index in range(4)} == {FRONT}


def test_random_placements_are_the_scenes_own_and_reproducible(placed):
    views = [scene.patch.view for scene in scenes(placed, "test")]
    assert len(set(views)) == len(views)  # one placement a scene
    again = World(CONFIG)
    for index, view in enumerate(views):
        scene = again.scene("test", index)
        assert scene.patch.view == view
        np.testing.assert_array_equal(scene.patch.vertices, placed.scene("test", index).patch.vertices)
    train = [scene.patch.view for scene in scenes(placed, "train")]
    assert not set(train) & set(views)  # the test split draws from its own stream
    yaws = np.array([view[0] for view in views + train])
    assert yaws.min() < -20 and yaws.max() > 20 and np.abs(yaws).max() <= 75


def test_a_placed_patch_faces_its_view_is_in_the_first_view_and_hides_to_the_other_side(placed):
    turned_away = []
    for scene in scenes(placed, "test") + scenes(placed, "train"):
        yaw, pitch = scene.patch.view
        own, front = patch_pixels(placed, scene, [(yaw, pitch), FRONT])
        assert front >= RANDOM.min_front_share * own > 0  # in sight at t = 0
        if abs(yaw) > 30:  # a patch on one side: turning towards it shows more than turning away
            toward, away = patch_pixels(placed, scene, [(np.sign(yaw) * 60, 0), (-np.sign(yaw) * 60, 0)])
            turned_away.append(toward > away)
    assert len(turned_away) >= 6 and np.mean(turned_away) >= 0.9


def test_a_placed_patch_covers_its_share_of_the_box_in_its_own_view(placed):
    for scene in scenes(placed, "test")[:6]:
        if scene.patch.view == FRONT:
            continue
        low, high = front_box(scene.asset.mesh, placed.camera, scene.patch.view)
        own = patch_pixels(placed, scene, [scene.patch.view])[0]
        assert own / float(np.prod(high - low)) == pytest.approx(CONFIG.patch_fraction, rel=0.2)


@pytest.mark.parametrize("settings, message", [
    ({"mode": "side"}, "world.patch_placement.mode must be one of front, random, got 'side'"),
    ({"yaw_range": (30.0, -30.0)}, "world.patch_placement.yaw_range is inverted"),
    ({"min_front_share": 0.0}, "world.patch_placement.min_front_share must lie in (0, 1]"),
])
def test_bad_placements_are_refused_by_name(settings, message):
    with pytest.raises(ConfigError, match=re.escape(message)):
        PlacementConfig(**settings)
