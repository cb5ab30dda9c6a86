"""The paper's camera, against matrices worked out by hand."""

import math

import numpy as np
import pytest

from reinead.errors import ConfigError
from reinead.world.camera import Camera, rotation_pitch, rotation_yaw


def test_yaw_and_pitch_matrices_match_the_paper():
    c, s = math.cos(math.radians(30)), math.sin(math.radians(30))
    assert np.allclose(rotation_yaw(30), [[c, 0, s], [0, 1, 0], [-s, 0, c]])
    assert np.allclose(rotation_pitch(30), [[1, 0, 0], [0, c, -s], [0, s, c]])
    assert np.allclose(Camera().rotation(90, 0), [[0, 0, 1], [0, 1, 0], [-1, 0, 0]])


def test_extrinsic_at_yaw_90_pitch_90_by_hand():
    camera = Camera(distance=2.0)
    # R^y(90) R^x(90) = [[0,0,1],[0,1,0],[-1,0,0]] @ [[1,0,0],[0,0,-1],[0,1,0]] = [[0,1,0],[0,0,-1],[-1,0,0]]
    rotation = np.array([[0, 1, 0], [0, 0, -1], [-1, 0, 0]])
    assert np.allclose(camera.rotation(90, 90), rotation)
    expected = np.eye(4)
    expected[:3, :3] = rotation.T
    expected[:3, 3] = (0, 0, 2.0)
    assert np.allclose(camera.extrinsic(90, 90), expected)


def test_front_view_extrinsic_is_a_pure_translation():
    camera = Camera(distance=1.5)
    assert np.allclose(camera.extrinsic(0, 0), [[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 1.5], [0, 0, 0, 1]])


def test_intrinsic_has_fov_60():
    camera = Camera(image_size=64)
    focal = 32 / math.tan(math.radians(30))
    assert np.allclose(camera.intrinsic(), [[focal, 0, 32], [0, focal, 32], [0, 0, 1]])


def test_camera_orbits_at_fixed_distance_looking_at_the_centre():
    camera = Camera(distance=1.5)
    assert np.allclose(camera.position(0, 0), [0, 0, -1.5])
    above = camera.position(0, 30)
    assert above[1] == pytest.approx(1.5 * 0.5) and np.linalg.norm(above) == pytest.approx(1.5)
    assert camera.position(90, 0) == pytest.approx([-1.5, 0, 0])
    for yaw, pitch in [(0, 0), (-35, 30), (20, 10)]:
        assert np.allclose(camera.project(np.zeros((1, 3)), yaw, pitch), [[32, 32]])


def test_projection_and_rays_agree():
    camera = Camera(image_size=64)
    origins, directions = camera.rays(np.array([[20.0, 10.0]]))
    points = origins[0] + 2.0 * directions[0]  # depth 2 along the optical axis
    assert np.allclose(camera.to_camera(points, 20, 10)[:, 2], 2.0, atol=1e-5)
    cols, rows = np.meshgrid(np.arange(64) + 0.5, np.arange(64) + 0.5)
    assert np.allclose(camera.project(points, 20, 10), np.stack([cols.ravel(), rows.ravel()], 1), atol=1e-3)


def test_world_up_is_image_up_and_no_roll():
    camera = Camera()
    top = camera.project(np.array([[0.0, 0.4, 0.0]]), -35, 30)[0]
    bottom = camera.project(np.array([[0.0, -0.4, 0.0]]), -35, 30)[0]
    assert top[1] < bottom[1]
    assert top[0] == pytest.approx(bottom[0], abs=1e-6)  # the vertical axis stays vertical


def test_small_image_is_refused():
    with pytest.raises(ConfigError, match="at least 16"):
        Camera(image_size=15)
