"""The embodied environment: a camera orbiting an object that carries a patch (appendix B).

State s_t = (yaw, pitch) in degrees, action a_t = (d_yaw, d_pitch) bounded per step,
transition T(s, a) = clip(s + a) to the feasible region, observation o_t = Z(s_t, x), the
render of the scene x from s_t with the patch applied. `EmbodiedEnv` is a Gymnasium 1.x
`Env`; `EmbodiedVectorEnv` runs N of them and renders all in one renderer call. Both are
thin layers over `OrbitEpisodes`, which holds the episodes as arrays.

The paper's reward r_t = L(y_{t-1}) - gamma L(y_t) needs the perception model's loss, which
the environment does not have: the plain environments return 0, and the trainer computes
the reward from its own model's predictions on the observations (the `info` label is there
for that).
"""

from __future__ import annotations

from typing import Any, ClassVar

import gymnasium as gym
import numpy as np
import torch
from gymnasium import spaces
from gymnasium.vector.utils import batch_space

from reinead.errors import ConfigError
from reinead.world.dynamics import OrbitDynamics
from reinead.world.render import to_uint8
from reinead.world.scene import Scene
from reinead.world.world import World, WorldConfig


def finite_pairs(values: Any, count: int, what: str) -> np.ndarray:
    """`count` x 2 float64 pairs (camera states or actions, in degrees), or a ConfigError: a wrong
    shape, or a NaN or an infinity, which would leave the camera nowhere for the rest of the episode."""
    try:
        pairs = np.asarray(values, dtype=np.float64)
    except (TypeError, ValueError) as error:
        raise ConfigError(f"{what} must be numbers, got {values!r}") from error
    if pairs.size != 2 * count:
        raise ConfigError(f"{what} must hold {count} x 2 values, got shape {pairs.shape}")
    if not np.isfinite(pairs).all():
        raise ConfigError(f"{what} must be finite, got {pairs.reshape(-1).tolist()}")
    return pairs.reshape(count, 2)


class OrbitEpisodes:
    """B episodes side by side: scenes, states, step counts and patch textures as arrays."""

    def __init__(self, world: World, split: str, dynamics: OrbitDynamics, batch: int,
                 patch_probability: float) -> None:
        if not 0.0 <= patch_probability <= 1.0:
            raise ConfigError(f"patch_probability must lie in [0, 1], got {patch_probability}")
        if world.num_scenes(split) == 0:
            raise ConfigError(f"the {split} split of the world holds no scene")
        self.world, self.split, self.dynamics = world, split, dynamics
        self.patch_probability = patch_probability
        size = world.config.patch_texture_size
        self.scene_index = np.zeros(batch, dtype=np.int64)
        self.scenes: list[Scene] = [world.scene(split, 0)] * batch
        self.states = np.zeros((batch, 2))
        self.steps = np.zeros(batch, dtype=np.int64)
        self.patch_textures = torch.zeros(batch, 3, size, size)

    def start(self, i: int, rng: np.random.Generator, options: dict[str, Any] | None = None) -> None:
        """Begin episode i. Options: scene (index), patched (bool), patch (h x w x 3 texture
        in [0, 1]; default uniform noise), state ((yaw, pitch); default near the front view)."""
        options = options or {}
        index = int(options.get("scene", rng.integers(self.world.num_scenes(self.split))))
        patched = bool(options.get("patched", rng.random() < self.patch_probability))
        self.scene_index[i] = index
        self.scenes[i] = self.world.scene(self.split, index, patched=patched)
        size = self.patch_textures.shape[-1]
        texture = options.get("patch")
        if texture is None:
            texture = rng.random((size, size, 3))
        texture = torch.as_tensor(np.asarray(texture), dtype=torch.float32)
        if texture.shape != (size, size, 3):
            raise ConfigError(f"patch texture must be {size} x {size} x 3, got {tuple(texture.shape)}")
        self.patch_textures[i] = texture.permute(2, 0, 1)
        state = options.get("state", self.dynamics.initial_states(rng, 1)[0])
        state = finite_pairs(state, 1, "reset state (yaw, pitch)")[0]
        self.states[i] = np.clip(state, self.dynamics.low, self.dynamics.high)
        self.steps[i] = 0

    def move(self, actions: np.ndarray) -> np.ndarray:
        """Apply B actions; returns which episodes reached the horizon (truncation)."""
        self.states = self.dynamics.transition(self.states, finite_pairs(actions, len(self.states), "actions"))
        self.steps += 1
        return self.steps >= self.dynamics.horizon

    def observe(self) -> tuple[np.ndarray, dict[str, np.ndarray]]:
        """B x H x W x 3 uint8 observations and the per-episode info arrays."""
        with torch.no_grad():
            output = self.world.render(self.scenes, self.states, self.patch_textures)
        info = {
            "label": np.array([scene.label for scene in self.scenes], dtype=np.int64),
            "state": self.states.astype(np.float32),
            "patch_visible_fraction": self.world.patch_visible_fraction(self.scenes, output).astype(np.float32),
            "scene": self.scene_index.copy(),
            "patched": np.array([scene.patch is not None for scene in self.scenes]),
        }
        return to_uint8(output.image).numpy(), info


def _spaces(world: World, dynamics: OrbitDynamics) -> tuple[spaces.Box, spaces.Box]:
    size = world.config.image_size
    observation = spaces.Box(0, 255, (size, size, 3), dtype=np.uint8)
    bound = np.asarray(dynamics.max_step, dtype=np.float32)
    return observation, spaces.Box(-bound, bound, dtype=np.float32)


def _world(world: World | WorldConfig | None) -> World:
    return world if isinstance(world, World) else World(world)


class EmbodiedEnv(gym.Env[np.ndarray, np.ndarray]):
    """A camera orbiting an object with a patch on it.

    ## Action space
    `Box(-max_step, max_step, (2,), float32)`: the rotation (d_yaw, d_pitch) in degrees of
    one step; actions outside the box are clipped.

    ## Observation space
    `Box(0, 255, (H, W, 3), uint8)`: the rendered view (64 x 64 by default).

    ## Rewards
    0. The paper's dense reward needs the perception model; the trainer computes it.

    ## Episode end
    Never terminated; truncated after `horizon` steps (8 by default).

    ## Info
    `label` (int), `state` ((yaw, pitch) in degrees), `patch_visible_fraction` (visible
    patch pixels over its front-view pixel count), `scene` (index) and `patched` (bool).

    ## Reset options
    `scene`, `patched`, `patch` (h x w x 3 in [0, 1]) and `state`; see `OrbitEpisodes.start`.
    """

    metadata: ClassVar[dict[str, Any]] = {"render_modes": ["rgb_array"], "render_fps": 4}

    def __init__(self, world: World | WorldConfig | None = None, split: str = "train",
                 dynamics: OrbitDynamics | None = None, patch_probability: float = 1.0,
                 render_mode: str | None = None) -> None:
        self.world = _world(world)
        self.dynamics = dynamics or OrbitDynamics()
        self.observation_space, self.action_space = _spaces(self.world, self.dynamics)
        self.render_mode = render_mode
        self._episodes = OrbitEpisodes(self.world, split, self.dynamics, 1, patch_probability)
        self._observation: np.ndarray | None = None

    def _single(self) -> tuple[np.ndarray, dict[str, Any]]:
        images, info = self._episodes.observe()
        self._observation = images[0]
        single = {key: value[0] for key, value in info.items()}
        single["label"], single["scene"] = int(single["label"]), int(single["scene"])
        single["patched"] = bool(single["patched"])
        single["patch_visible_fraction"] = float(single["patch_visible_fraction"])
        return images[0], single

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        self._episodes.start(0, self.np_random, options)
        return self._single()

    def step(self, action: np.ndarray):
        truncated = bool(self._episodes.move(finite_pairs(action, 1, "action (d_yaw, d_pitch)"))[0])
        observation, info = self._single()
        return observation, 0.0, False, truncated, info

    def render(self) -> np.ndarray | None:
        return self._observation


class EmbodiedVectorEnv(gym.vector.VectorEnv):
    """N orbit episodes rendered together; autoreset in Gymnasium's next-step mode.

    After an episode ends, the next `step` resets that sub-environment (its action is
    ignored and its reward is 0), as `gymnasium.vector.AutoresetMode.NEXT_STEP` specifies.
    Info values are arrays over the sub-environments, each with its `_key` mask.
    """

    metadata: ClassVar[dict[str, Any]] = {
        "render_modes": ["rgb_array"], "autoreset_mode": gym.vector.AutoresetMode.NEXT_STEP}

    def __init__(self, num_envs: int = 1, world: World | WorldConfig | None = None, split: str = "train",
                 dynamics: OrbitDynamics | None = None, patch_probability: float = 1.0,
                 render_mode: str | None = None) -> None:
        if num_envs < 1:
            raise ConfigError(f"num_envs must be at least 1, got {num_envs}")
        self.num_envs = num_envs
        self.world = _world(world)
        self.dynamics = dynamics or OrbitDynamics()
        self.single_observation_space, self.single_action_space = _spaces(self.world, self.dynamics)
        self.observation_space = batch_space(self.single_observation_space, num_envs)
        self.action_space = batch_space(self.single_action_space, num_envs)
        self.render_mode = render_mode
        self._episodes = OrbitEpisodes(self.world, split, self.dynamics, num_envs, patch_probability)
        self._ended = np.zeros(num_envs, dtype=bool)
        self._observations: np.ndarray | None = None

    def _observe(self) -> tuple[np.ndarray, dict[str, np.ndarray]]:
        images, info = self._episodes.observe()
        self._observations = images
        mask = np.ones(self.num_envs, dtype=bool)
        return images, {**info, **{f"_{key}": mask for key in info}}

    def reset(self, *, seed: int | list[int] | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed if seed is None or isinstance(seed, int) else seed[0])
        for i in range(self.num_envs):
            self._episodes.start(i, self.np_random, options)
        self._ended[:] = False
        return self._observe()

    def step(self, actions: np.ndarray):
        actions = finite_pairs(actions, self.num_envs, "actions").copy()
        restarting = self._ended.copy()
        actions[restarting] = 0.0
        truncated = self._episodes.move(actions)
        for i in np.flatnonzero(restarting):
            self._episodes.start(i, self.np_random)
        truncated[restarting] = False
        self._ended = truncated.copy()
        observations, info = self._observe()
        rewards = np.zeros(self.num_envs)
        return observations, rewards, np.zeros(self.num_envs, dtype=bool), truncated, info

    def render(self) -> np.ndarray | None:
        return self._observations

