"""Where a scene's patch sits: the view it is placed from (`patch.place_patch`).

- `front`: the paper's (appendix D.3), the sticker at the centre of the object's front-view box.
  Every scene's patch faces the first view, so one scene-independent tour ("turn to either side")
  is the best policy there is, and a policy never needs to look.
- `random`, beyond the paper: each scene's patch is placed as the front one is, but seen from a
  view drawn for that scene, yaw and pitch uniform in `PlacementConfig`'s ranges, so it faces
  that view and the views that hide it lie on the other side: where to turn depends on where the
  patch is, which only the images show. The draw is fixed by (world seed, split, scene index), so
  held-out scenes draw theirs from the test split's stream. A patch must be in sight at t = 0
  (the attack acts on the first view): a placement whose patch shows in the front view fewer
  than `min_front_share` of the pixels it covers in its own view is drawn again, at most
  `PLACEMENT_DRAWS` times, then the scene keeps the front placement.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np

from reinead.errors import ConfigError
from reinead.world.library import check_split

PLACEMENTS = ("front", "random")
PLACEMENT_STREAM = 0x9A7C  # keeps the placements' random numbers apart from the objects' and surroundings'
PLACEMENT_DRAWS = 8


@dataclass(frozen=True)
class PlacementConfig:
    """Where each scene's patch sits.

    Attributes:
        mode: "front" (the paper's) or "random" (a view drawn per scene; see the module).
        yaw_range: the placement view's yaw (min, max) in degrees, under `random`.
        pitch_range: its pitch (min, max) in degrees (positive looks down from above).
        min_front_share: under `random`, the least share of its own view's patch pixels that the
            patch must show in the front view (0, 1].
    """

    mode: str = "front"
    yaw_range: tuple[float, float] = (-75.0, 75.0)
    pitch_range: tuple[float, float] = (0.0, 45.0)
    min_front_share: float = 0.15

    def __post_init__(self) -> None:
        if self.mode not in PLACEMENTS:
            raise ConfigError(f"world.patch_placement.mode must be one of {', '.join(PLACEMENTS)}, got {self.mode!r}")
        for name in ("yaw_range", "pitch_range"):
            low, high = getattr(self, name)
            if low > high:
                raise ConfigError(f"world.patch_placement.{name} is inverted: ({low}, {high})")
        if not 0.0 < self.min_front_share <= 1.0:
            raise ConfigError(f"world.patch_placement.min_front_share must lie in (0, 1], got {self.min_front_share}")


def placement_views(config: PlacementConfig, seed: int, split: str, index: int) -> Iterator[tuple[float, float]]:
    """The views (yaw, pitch) to try placing the index-th scene's patch from, in order, before the
    front view: none under `front`; under `random`, `PLACEMENT_DRAWS` draws of the scene's own
    stream."""
    if config.mode == "random":
        rng = np.random.default_rng(np.random.SeedSequence([PLACEMENT_STREAM, seed, check_split(split), index]))
        low, high = (np.array(edge) for edge in zip(config.yaw_range, config.pitch_range, strict=True))
        for view in rng.uniform(low, high, size=(PLACEMENT_DRAWS, 2)):
            yield float(view[0]), float(view[1])
