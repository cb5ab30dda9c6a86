"""Where the camera may go and how fast: the feasible region of states (yaw, pitch), the per-step
bound of an action, the horizon, and the paper's region of each task (appendix B).

The transition T(s, a) = clip(s + clip(a)) lives here, below the environments, the defenders and
the trainers that all move the camera by it.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from reinead.errors import ConfigError


@dataclass(frozen=True)
class OrbitDynamics:
    """Where the camera may go and how fast.

    Attributes:
        yaw_range: feasible yaw (min, max) in degrees. The defaults are the `visible` region of
            `GEOMETRIES`, where the patch stays visible throughout; the run presets use
            the paper's region of their task.
        pitch_range: feasible pitch (min, max) in degrees; positive looks down from above.
        max_step: largest |d_yaw| and |d_pitch| of one action, in degrees.
        horizon: steps per episode H; the episode is truncated after H actions. 4, the demo's and
            every preset's but `full` (8); the paper's Rein-EAD takes 16 in face recognition.
        initial_spread: the initial state is the front view (0, 0) plus a uniform offset
            of at most this many degrees in yaw and pitch, clipped to the region.
    """

    yaw_range: tuple[float, float] = (-35.0, 35.0)
    pitch_range: tuple[float, float] = (0.0, 30.0)
    max_step: tuple[float, float] = (10.0, 10.0)
    horizon: int = 4
    initial_spread: tuple[float, float] = (5.0, 5.0)

    def __post_init__(self) -> None:
        for name in ("yaw_range", "pitch_range"):
            low, high = getattr(self, name)
            if not low < high:
                raise ConfigError(f"{name} is inverted or empty: ({low}, {high})")
        if min(self.max_step) <= 0:
            raise ConfigError(f"max_step must be positive, got {self.max_step}")
        if self.horizon < 1:
            raise ConfigError(f"horizon must be at least 1, got {self.horizon}")
        if min(self.initial_spread) < 0:
            raise ConfigError(f"initial_spread must not be negative, got {self.initial_spread}")

    @property
    def low(self) -> np.ndarray:
        return np.array([self.yaw_range[0], self.pitch_range[0]])

    @property
    def high(self) -> np.ndarray:
        return np.array([self.yaw_range[1], self.pitch_range[1]])

    def sample_states(self, rng: np.random.Generator, count: int) -> np.ndarray:
        """count x 2 states drawn uniformly from the feasible region."""
        return rng.uniform(self.low, self.high, size=(count, 2))

    def initial_states(self, rng: np.random.Generator, count: int) -> np.ndarray:
        """count x 2 initial states: the front view plus a uniform offset, clipped to the region."""
        spread = np.asarray(self.initial_spread)
        return np.clip(rng.uniform(-spread, spread, size=(count, 2)), self.low, self.high)

    def clip_actions(self, actions: np.ndarray) -> np.ndarray:
        """The actions clipped to the per-step bounds: what the camera really turns by."""
        bound = np.asarray(self.max_step)
        return np.clip(actions, -bound, bound)

    def transition(self, states: np.ndarray, actions: np.ndarray) -> np.ndarray:
        """T(s, a) = clip(s + clip(a)), with the action clipped to its bounds first."""
        return np.clip(states + self.clip_actions(actions), self.low, self.high)


GEOMETRIES: dict[str, dict[str, tuple[float, float]]] = {
    "classification": {"yaw_range": (-90.0, 90.0), "pitch_range": (0.0, 90.0), "max_step": (45.0, 45.0)},
    "face": {"yaw_range": (-20.0, 20.0), "pitch_range": (-14.0, 14.0), "max_step": (10.0, 7.0)},
    "detection": {"yaw_range": (-60.0, 60.0), "pitch_range": (0.0, 30.0), "max_step": (30.0, 15.0)},
    "visible": {"yaw_range": (-35.0, 35.0), "pitch_range": (0.0, 30.0), "max_step": (10.0, 10.0)},
}
"""The feasible regions of the paper's hyper-parameter tables, by name, and `visible`.

- classification: yaw [-90, 90], pitch [0, 90] degrees (object classification table).
- face: [-0.35, 0.35] x [-0.25, 0.25] of the face-recognition table, read as radians (about
  +-20 and +-14 degrees).
- detection: yaw [-60, 60], pitch [0, 30] degrees (EG3D detection table).
- visible: the region in which the patch keeps at least a quarter of its pixels in every view
  (the paper's face-recognition footnote: no "cheating" by turning away from the patch), the
  hard case where moving cannot hide the patch; the default of `OrbitDynamics` and so of the
  Gymnasium environments.

The paper gives no per-step bound; in its regions ours is half the distance from the front view (0, 0) to the
far edge of each range, so that every edge is two actions away from the front view and every
state is reachable within any horizon of two or more."""


def with_geometry(dynamics: OrbitDynamics, name: str) -> OrbitDynamics:
    """The dynamics with the feasible region and per-step bound of `GEOMETRIES[name]` (the horizon
    and the initial spread are kept)."""
    if name not in GEOMETRIES:
        raise ConfigError(f"unknown geometry {name!r}; choose from {', '.join(GEOMETRIES)}")
    return replace(dynamics, **GEOMETRIES[name])
