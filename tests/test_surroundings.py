"""The detection world: the room fills the background, distractors show but never hide the target,
the masks and boxes are the target's, gradients still reach both textures, and refusals."""

import numpy as np
import pytest
import torch

from reinead.errors import ConfigError
from reinead.world.boxes import boxes_from_mask
from reinead.world.camera import Camera
from reinead.world.fragments import RenderSettings
from reinead.world.mesh import TexturedMesh
from reinead.world.scene import Scene
from reinead.world.surroundings import MAX_DISTRACTORS, build_surroundings
from reinead.world.world import World, WorldConfig

CLASSES = ("mug", "car", "table")  # the small world's, so the targets are the same objects
MAGENTA = (1.0, 0.0, 1.0)  # a background colour no surface of the world has


def world(**surroundings) -> World:
    return World(WorldConfig(classes=CLASSES, train_instances=2, test_instances=2,
                             render=RenderSettings(background=MAGENTA), **surroundings))


@pytest.fixture(scope="module")
def plain() -> World:
    return world()


@pytest.fixture(scope="module")
def room() -> World:
    return world(ground=True)


@pytest.fixture(scope="module")
def crowded() -> World:
    return world(ground=True, distractors=3)


def region_states() -> np.ndarray:
    """A grid over yaw [-60, 60] x pitch [0, 35], which holds OrbitDynamics' default region."""
    yaws, pitches = np.meshgrid(np.linspace(-60, 60, 7), np.linspace(0, 35, 4))
    return np.stack([yaws.ravel(), pitches.ravel()], axis=1)


def render(world: World, index: int, states: np.ndarray, patched: bool = False, split: str = "test"):
    scene = world.scene(split, index, patched=patched)
    texture = torch.full((3, 8, 8), 0.5) if patched else None
    with torch.no_grad():
        return world.render([scene] * len(states), states, texture)


def background_pixels(image: torch.Tensor) -> torch.Tensor:
    return (image == torch.tensor(MAGENTA)[:, None, None]).all(dim=-3)


def test_the_room_fills_the_background_of_every_view(plain, room):
    states = region_states()
    for index in range(0, 6, 2):
        assert background_pixels(render(plain, index, states).image).any()
        assert not background_pixels(render(room, index, states).image).any(), index


def test_object_mask_is_the_target_alone(plain, crowded):
    states = region_states()
    for index in range(6):
        bare, full = render(plain, index, states, patched=True), render(crowded, index, states, patched=True)
        assert torch.equal(full.object_mask, bare.object_mask), index
        assert torch.equal(full.patch_mask, bare.patch_mask), index
        assert torch.equal(full.depth, bare.depth), index
        off_target = (bare.object_mask == 0).expand_as(bare.image)
        assert (full.image != bare.image)[off_target].float().mean() > 0.9  # the ground shows there


def test_distractors_show_in_most_views_but_never_hide_the_target(room, crowded):
    states = region_states()
    shown = []
    for index in range(6):
        alone, among = render(room, index, states), render(crowded, index, states)
        assert torch.equal(among.object_mask, alone.object_mask), index
        target = alone.object_mask[:, 0] > 0
        assert torch.equal(among.depth, alone.depth), index  # every target pixel hit at the same point
        # The target's colours are the same but where two of its faces coincide (the same depth):
        # Embree breaks such ties by its BVH, which the distractors' geometry changes.
        recoloured = (among.image != alone.image).any(dim=1) & target
        assert recoloured.sum() <= 0.005 * target.sum(), index
        differs = (among.image != alone.image).any(dim=1) & ~target
        shown.append(differs.flatten(1).any(dim=1))
    assert torch.stack(shown).float().mean() > 0.6


def test_distractors_are_of_other_classes_and_fixed_by_the_seed(crowded):
    labels = crowded.library.labels("test")
    for index in range(len(labels)):
        chosen = crowded.distractors("test", index)
        assert len(chosen) == 3 and (labels[chosen] != labels[index]).all()
        assert chosen.tolist() == world(distractors=3).distractors("test", index).tolist()
    assert not np.array_equal(crowded.distractors("test", 0), crowded.distractors("train", 0))


def test_the_patch_is_placed_on_the_target_alone(plain, crowded):
    for index in range(6):
        assert np.array_equal(crowded.scene("test", index).patch.vertices, plain.scene("test", index).patch.vertices)


def test_same_scene_twice_renders_identically(crowded):
    states = region_states()[:6]
    first = render(crowded, 1, states, patched=True)
    again = render(world(ground=True, distractors=3), 1, states, patched=True)
    assert torch.equal(first.image, again.image) and torch.equal(first.object_mask, again.object_mask)
    assert crowded.scene("test", 1) is crowded.scene("test", 1)
    assert crowded.scene("test", 1).surroundings is crowded.scene("test", 1, patched=False).surroundings


def test_gradients_reach_the_patch_and_object_textures_among_surroundings(crowded):
    scene = crowded.scene("test", 0)
    patch = torch.rand(3, 16, 16, requires_grad=True)
    texture = scene.texture.permute(2, 0, 1)[None].clone().requires_grad_(True)
    out = crowded.render([scene], np.array([[20.0, 10.0]]), patch, texture)
    target = out.object_mask[0, 0] > 0
    (patch_grad, texture_grad) = torch.autograd.grad((out.image[0] * target).sum(), (patch, texture),
                                                     retain_graph=True)
    assert patch_grad.abs().sum() > 0 and texture_grad.abs().sum() > 0
    off = torch.autograd.grad((out.image[0] * ~target).sum(), (patch, texture), allow_unused=True)
    assert all(grad is None or grad.abs().sum() == 0 for grad in off)


def test_boxes_from_a_hand_drawn_mask():
    mask = torch.zeros(4, 1, 6, 8)
    mask[0, 0, 1:4, 2:5] = 1.0  # rows 1..3, columns 2..4
    mask[1, 0, 5, 0] = mask[1, 0, 0, 7] = 0.9  # two opposite corners
    mask[2, 0, 2, 3] = 0.5  # not above the threshold
    mask[3, 0, 3, 6] = 0.6
    boxes, present = boxes_from_mask(mask)
    assert present.tolist() == [True, True, False, True]
    assert boxes.tolist() == [[2, 1, 5, 4], [0, 0, 8, 6], [0, 0, 0, 0], [6, 3, 7, 4]]
    assert boxes_from_mask(mask, threshold=0.4)[0][2].tolist() == [3, 2, 4, 3]


def test_the_box_of_a_render_holds_its_mask_tightly(crowded):
    out = render(crowded, 3, region_states())
    boxes, present = boxes_from_mask(out.object_mask)
    assert present.all()
    rows, cols = torch.meshgrid(torch.arange(64) + 0.5, torch.arange(64) + 0.5, indexing="ij")
    for box, mask in zip(boxes, out.object_mask[:, 0] > 0.5, strict=True):
        inside = (cols >= box[0]) & (cols <= box[2]) & (rows >= box[1]) & (rows <= box[3])
        assert not (mask & ~inside).any()
        assert mask[:, int(box[0])].any() and mask[:, int(box[2]) - 1].any()
        assert mask[int(box[1])].any() and mask[int(box[3]) - 1].any()


def test_a_vertex_coloured_distractor_keeps_its_colours(plain):
    cube = np.array([[x, y, z] for x in (-0.5, 0.5) for y in (-0.5, 0.5) for z in (-0.5, 0.5)], np.float32)
    faces = np.array([[0, 1, 3], [0, 3, 2], [4, 6, 7], [4, 7, 5], [0, 4, 5], [0, 5, 1],
                      [2, 3, 7], [2, 7, 6], [0, 2, 6], [0, 6, 4], [1, 5, 7], [1, 7, 3]])
    red = np.tile(np.array([[1.0, 0.0, 0.0]], np.float32), (8, 1))
    painted = TexturedMesh(cube, faces, np.zeros((12, 3, 2), np.float32), np.ones((16, 16, 3), np.float32), red)
    target = plain.scene("test", 0, patched=False).asset
    around = build_surroundings(target.mesh, [painted], plain.camera, np.random.SeedSequence(0), ground=False)
    assert around.face_tints is not None
    out = plain.render([Scene(target, surroundings=around)] * 7, region_states()[:7])
    red_pixels = (out.image[:, 0] > 0.3) & (out.image[:, 1:].amax(dim=1) == 0) & (out.object_mask[:, 0] == 0)
    assert red_pixels.any()


@pytest.mark.parametrize(("settings", "field"), [
    ({"distractors": -1}, "distractors"),
    ({"distractors": MAX_DISTRACTORS + 1}, "distractors"),
    ({"distractors": 1.5}, "distractors"),
    ({"distractors": True}, "distractors"),
    ({"ground": "yes"}, "ground"),
    ({"ground": 1}, "ground"),
])
def test_bad_surroundings_settings_are_refused(settings, field):
    with pytest.raises(ConfigError, match=field):
        WorldConfig(**settings)


def test_distractors_need_another_class():
    with pytest.raises(ConfigError, match="another class"):
        World(WorldConfig(classes=("mug",), train_instances=2, test_instances=1, distractors=1))


def test_surroundings_work_with_any_camera_distance():
    far = Camera(image_size=32, distance=3.0)
    target = world().scene("test", 0, patched=False).asset.mesh
    around = build_surroundings(target, [], far, np.random.SeedSequence(1))
    assert np.abs(around.triangles[..., [0, 2]]).max() > far.distance + 1
