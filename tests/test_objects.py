"""The embedded object library: classes, determinism, unit box, split by instance."""

import colorsys

import numpy as np
import pytest

from reinead.errors import ConfigError
from reinead.world.library import ProceduralLibrary
from reinead.world.objects import CLASSES, build_object
from reinead.world.shades import shade_names, shaded
from reinead.world.textures import PATTERNS, procedural_texture
from reinead.world.world import WorldConfig


def test_at_least_twelve_named_classes():
    assert len(CLASSES) >= 12
    assert {"mug", "bottle", "chair", "table", "lamp", "car", "house", "tree"} <= set(CLASSES)


@pytest.mark.parametrize("name", list(CLASSES))
def test_object_is_deterministic_in_a_unit_box(name):
    first, again, other = build_object(name, 7), build_object(name, 7), build_object(name, 8)
    assert np.array_equal(first.vertices, again.vertices)
    assert np.array_equal(first.texture, again.texture)
    assert not np.array_equal(first.vertices, other.vertices) or not np.array_equal(first.texture, other.texture)
    low, high = first.vertices.min(0), first.vertices.max(0)
    assert (high - low).max() == pytest.approx(1.0, abs=1e-5)
    assert np.allclose((low + high) / 2, 0.0, atol=1e-5)
    assert first.texture.min() >= 0 and first.texture.max() <= 1
    assert first.face_uvs.min() >= 0 and first.face_uvs.max() <= 1


def test_split_by_instance():
    library = ProceduralLibrary(classes=("mug", "tree"), train_instances=3, test_instances=2)
    assert library.count("train") == 6 and library.count("test") == 4
    assert list(library.labels("test")) == [0, 0, 1, 1]
    train = library.asset("train", 0).mesh.vertices
    test = library.asset("test", 0).mesh.vertices
    assert library.asset("test", 2).class_name == "tree"
    assert train.shape != test.shape or not np.allclose(train, test)
    assert library.asset("train", 0) is library.asset("train", 0)  # built once


def test_default_split_is_40_and_10():
    library = ProceduralLibrary()
    assert library.count("train") == 40 * len(CLASSES) and library.count("test") == 10 * len(CLASSES)


def test_unknown_class_and_index_are_refused():
    with pytest.raises(ConfigError, match="unknown class teapot"):
        ProceduralLibrary(classes=("mug", "teapot"))
    with pytest.raises(ConfigError, match="out of range"):
        ProceduralLibrary(classes=("mug",), test_instances=1).asset("test", 1)
    with pytest.raises(ConfigError, match="unknown split"):
        ProceduralLibrary(classes=("mug",)).count("valid")


@pytest.mark.parametrize("pattern", PATTERNS)
def test_textures_are_two_coloured_images(pattern):
    red, blue = np.array([1.0, 0, 0]), np.array([0, 0, 1.0])
    texture = procedural_texture(np.random.default_rng(0), 32, red, blue, pattern)
    assert texture.shape == (32, 32, 3) and texture.min() >= 0 and texture.max() <= 1
    if pattern != "plain":
        assert texture[..., 0].std() > 0.05  # a pattern, not a flat colour


def _hue(rgb: np.ndarray) -> float:
    return colorsys.rgb_to_hsv(*rgb)[0]


@pytest.mark.parametrize("name", list(CLASSES))
def test_a_shade_recolours_the_body_and_nothing_else(name):
    parts = CLASSES[name](np.random.default_rng(3))
    recoloured = shaded(parts, np.random.default_rng(4), hue=0.5)
    pairs = enumerate(zip(parts, recoloured, strict=True))
    changed = [index for index, (old, new) in pairs if old.colors is not new.colors]
    assert len(changed) == 1 and recoloured[changed[0]].mesh is parts[changed[0]].mesh
    first, second = recoloured[changed[0]].colors
    assert abs(_hue(first) - 0.5) <= 0.05 + 1e-6 and abs(_hue(second) - 0.58) <= 0.05 + 1e-6


def test_the_body_is_the_part_the_front_view_sees_most():
    back = shaded(CLASSES["chair"](np.random.default_rng(3)), np.random.default_rng(4), hue=0.5)[2]
    assert abs(_hue(back.colors[0]) - 0.5) <= 0.05 + 1e-6  # the chair's back, not its seat


def test_shades_split_each_class_by_the_hue_of_its_body():
    library = ProceduralLibrary(classes=("mug", "house"), train_instances=3, test_instances=1, shades=2)
    assert library.class_names == ("red-mug", "cyan-mug", "red-house", "cyan-house")
    assert library.count("train") == 12 and list(library.labels("test")) == [0, 1, 2, 3]
    assert library.asset("test", 1).name == "cyan-mug/test/000"
    red, cyan = library.asset("train", 0).mesh, library.asset("train", 3).mesh
    assert not np.array_equal(red.vertices, cyan.vertices)  # shade k joins the seed
    assert shade_names(3) == ("red", "green", "blue") and shade_names(6)[1] == "yellow"


def test_one_shade_is_the_plain_world():
    plain = ProceduralLibrary(classes=("mug", "car"), train_instances=1, test_instances=1)
    assert plain.class_names == ("mug", "car")
    car = build_object("car", np.random.SeedSequence([0, list(CLASSES).index("car"), 1, 0]))
    assert np.array_equal(plain.asset("test", 1).mesh.texture, car.texture)  # no extra draw
    with pytest.raises(ConfigError, match="shades must be one of"):
        ProceduralLibrary(shades=5)
    with pytest.raises(ConfigError, match="shades split the embedded classes"):
        WorldConfig(source="/data/meshes", shades=2)


def test_the_world_keeps_a_bounded_number_of_built_objects():
    """Walking through 12 scenes with room for 4, the caches never hold more than 4; a forgotten
    scene is built again identical, down to its render."""
    import torch

    from reinead.world.cache import BoundedCache
    from reinead.world.world import World

    world = World(WorldConfig(classes=("mug", "car", "tree"), train_instances=4, test_instances=1, image_size=32),
                  cache_capacity=4)
    texture = torch.rand(3, 8, 8, generator=torch.Generator().manual_seed(0))
    first = world.render([world.scene("train", 0)], np.zeros((1, 2)), texture).image
    for index in range(12):
        world.scene("train", index)
        assert len(world._scenes) <= 4 and len(world.library._assets) <= 4
    again = world.render([world.scene("train", 0)], np.zeros((1, 2)), texture).image
    assert torch.equal(first, again)
    cache = BoundedCache(2)
    for key in ("a", "b", "a", "c"):  # "b" is the least recently used when "c" arrives
        cache.get(key, lambda key=key: key.upper())
    assert list(cache._values) == ["a", "c"]
    with pytest.raises(ConfigError, match="cache_capacity must be at least 1"):
        BoundedCache(0)
