"""The embedded object library: classes, determinism, unit box, split by instance."""

import numpy as np
import pytest

from reinead.errors import ConfigError
from reinead.world.library import ProceduralLibrary
from reinead.world.objects import CLASSES, build_object
from reinead.world.textures import PATTERNS, procedural_texture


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
