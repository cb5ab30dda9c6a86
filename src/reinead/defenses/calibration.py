"""Clean training views, on which the rule-based purifiers (PAD, LGS) set their thresholds.

The published thresholds of PAD and LGS were set for photographs of hundreds of pixels in which
the object fills the frame; on a small render, in which the object is a fifth of the image and
mostly outline, they cut into the object itself (PAD at its published 80th percentile kept 26 %
clean accuracy, LGS at its published 0.1 80 %, against the undefended 94 %). Each therefore takes
its threshold from the world it defends: the level that a small share of the clean training
views exceed, as one would tune it on a validation set. Only the training split is read, never the
held-out scenes the evaluation judges; no patch is needed, as these defences' premise has it.
"""

from __future__ import annotations

import numpy as np
import torch

from reinead.defenses.base import Embodiment
from reinead.errors import check_at_least

CALIBRATION_VIEWS = 240
"""Training scenes whose clean first views a purifier is calibrated on."""
CALIBRATION_SEED = 0
"""Seeds the first views' offsets from the front view (as the held-out scenes draw theirs)."""


def clean_training_views(body: Embodiment, count: int = CALIBRATION_VIEWS) -> torch.Tensor:
    """count x 3 x H x W clean first views of training scenes spread evenly over the world's
    training split (each scene once while there are enough), each from the front view plus an
    offset drawn as the held-out scenes' are (`OrbitDynamics.initial_states`)."""
    check_at_least(1, views=count)
    world, total = body.world, body.world.num_scenes("train")
    indices = np.linspace(0, total - 1, count).round().astype(int)
    scenes = [world.scene("train", int(index), patched=False) for index in indices]
    states = body.dynamics.initial_states(np.random.default_rng(CALIBRATION_SEED), count)
    with torch.no_grad():
        return world.render(scenes, states).image.detach()
