"""The Gymnasium environments: API conformance, dynamics, autoreset and the feasible region."""

import gymnasium as gym
import numpy as np
import pytest
import torch
from gymnasium.utils.env_checker import check_env

import reinead
from reinead.env import EmbodiedEnv, EmbodiedVectorEnv
from reinead.errors import ConfigError
from reinead.world.dynamics import OrbitDynamics
from reinead.world.world import World, WorldConfig


@pytest.fixture
def env(small_world):
    return EmbodiedEnv(small_world)


def test_check_env_passes(small_world):
    check_env(EmbodiedEnv(small_world), skip_render_check=False)


def test_registered_id_builds_both_envs(small_world):
    single = gym.make(reinead.ENV_ID, world=small_world)
    assert isinstance(single.unwrapped, EmbodiedEnv)
    vector = gym.make_vec(reinead.ENV_ID, num_envs=3, vectorization_mode="vector_entry_point", world=small_world)
    assert isinstance(vector, EmbodiedVectorEnv) and vector.num_envs == 3


def test_reset_and_info(env):
    observation, info = env.reset(seed=3)
    assert observation.shape == (64, 64, 3) and observation.dtype == np.uint8
    assert set(info) >= {"label", "state", "patch_visible_fraction"}
    assert isinstance(info["label"], int) and info["state"].shape == (2,)
    assert abs(info["state"][0]) <= 5 and 0 <= info["state"][1] <= 5  # near the front view
    assert 0.5 < info["patch_visible_fraction"] <= 1.2


def test_seeded_reset_is_reproducible(env):
    first, info = env.reset(seed=11)
    again, info_again = env.reset(seed=11)
    assert np.array_equal(first, again) and info["scene"] == info_again["scene"]


def test_step_moves_clips_and_truncates_at_the_horizon(env):
    env.reset(seed=0, options={"state": (0.0, 0.0), "scene": 1})
    _, reward, terminated, truncated, info = env.step(np.array([100.0, -100.0], np.float32))
    assert info["state"].tolist() == pytest.approx([10.0, 0.0])  # action clipped, then state clipped
    assert reward == 0.0 and not terminated and not truncated
    horizon = env.unwrapped.dynamics.horizon
    assert horizon == 4  # OrbitDynamics' default, the runs'
    for step in range(2, horizon + 1):
        _, _, _, truncated, info = env.step(np.array([10.0, 10.0], np.float32))
        assert truncated == (step == horizon)
    assert info["state"].tolist() == pytest.approx([35.0, 30.0])  # the feasible region's corner


def test_observation_changes_with_the_view(env):
    before, _ = env.reset(seed=0, options={"state": (0.0, 0.0)})
    after, *_ = env.step(np.array([10.0, 10.0], np.float32))
    assert np.abs(before.astype(int) - after.astype(int)).mean() > 1


def test_reset_options_choose_scene_patch_and_texture(env):
    black = np.zeros((32, 32, 3))
    _, info = env.reset(seed=0, options={"scene": 2, "patched": False})
    assert info["scene"] == 2 and not info["patched"] and info["patch_visible_fraction"] == 0
    dark, info = env.reset(seed=0, options={"scene": 2, "patch": black, "state": (0, 0)})
    bright, _ = env.reset(seed=0, options={"scene": 2, "patch": black + 1, "state": (0, 0)})
    assert info["patched"] and bright.mean() > dark.mean()
    with pytest.raises(ConfigError, match="patch texture must be"):
        env.reset(options={"patch": np.zeros((8, 8, 3))})


def test_vector_env_renders_all_and_autoresets_next_step(small_world):
    vector = EmbodiedVectorEnv(4, small_world, dynamics=OrbitDynamics(horizon=2))
    observations, info = vector.reset(seed=0)
    assert observations.shape == (4, 64, 64, 3) and info["label"].shape == (4,) and info["_label"].all()
    actions = np.zeros((4, 2), np.float32)
    _, _, _, truncated, _ = vector.step(actions)
    assert not truncated.any()
    _, _, _, truncated, info = vector.step(actions)
    assert truncated.all()
    _, rewards, _, truncated, info = vector.step(np.full((4, 2), 10.0, np.float32))
    assert not truncated.any() and (rewards == 0).all()
    assert np.abs(info["state"]).max() <= 5  # reset near the front view, the action ignored


def test_vector_env_matches_single_env(small_world):
    single = EmbodiedEnv(small_world)
    vector = EmbodiedVectorEnv(1, small_world)
    options = {"scene": 1, "state": (5.0, 5.0), "patch": np.full((32, 32, 3), 0.3)}
    a, _ = single.reset(seed=0, options=options)
    b, _ = vector.reset(seed=0, options=options)
    assert np.array_equal(a, b[0])


@pytest.mark.parametrize("bad", [
    {"yaw_range": (10.0, -10.0)}, {"pitch_range": (30.0, 0.0)}, {"max_step": (0.0, 5.0)}, {"horizon": 0},
])
def test_bad_dynamics_are_refused(bad):
    with pytest.raises(ConfigError):
        OrbitDynamics(**bad)


def test_tensor_api_gives_gradients_for_a_batch(small_world):
    scenes = [small_world.scene("test", i) for i in range(4)]
    textures = torch.rand(4, 3, 32, 32, requires_grad=True)
    out = small_world.render(scenes, torch.tensor([[0.0, 0.0], [10, 5], [-20, 20], [30, 30]]), textures)
    out.image.mean().backward()
    assert (textures.grad.flatten(1).abs().sum(1) > 0).all()


@pytest.mark.slow
def test_patch_stays_visible_over_the_feasible_region():
    """No reachable view hides the patch: >= 1/4 of its front-view pixels for every
    instance checked, >= 60 % on average over the region."""
    world = World(WorldConfig(train_instances=3, test_instances=3))
    dynamics = OrbitDynamics()
    yaws = np.linspace(*dynamics.yaw_range, 8)
    pitches = np.linspace(*dynamics.pitch_range, 4)
    states = np.array([(yaw, pitch) for yaw in yaws for pitch in pitches])
    texture = torch.rand(3, 32, 32)
    for split in ("train", "test"):
        for index in range(world.num_scenes(split)):
            scene = world.scene(split, index)
            with torch.no_grad():
                out = world.render([scene] * len(states), states, texture)
            visible = world.patch_visible_fraction([scene] * len(states), out)
            name = scene.asset.name
            assert visible.min() >= 0.25, f"{name}: {visible.min():.2f} at {states[visible.argmin()]}"
            assert visible.mean() >= 0.6, f"{name}: mean {visible.mean():.2f}"
