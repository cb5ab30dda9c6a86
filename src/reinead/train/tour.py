"""The best fixed tour: the control that tells whether a policy's moves need what it sees.

A fixed tour is one sequence of actions taken on every scene whatever it shows; here the tours
are the constant actions a_t = (u * max_yaw, v * max_pitch) for every step, u and v on a grid of
`levels` values in [-1, 1] (the sweeps to each edge and corner of the region, standing still, and
the steps between). The search rates every tour with the run's trained perception model on the
same training episodes, a share `r_patch` of them wearing their OAPA bank patch, by the task's
accuracy at the last step, and keeps the best (the first in grid order on a tie). It sees
training scenes only, never the held-out ones. A policy that reads its observations (pi(b_t))
should beat it where the best direction depends on the scene (`world.patch_placement` random),
and cannot where one direction suits all (the front placement, the paper's).
"""

from __future__ import annotations

from dataclasses import dataclass
from itertools import product

import numpy as np
import torch

from reinead.defenses.rein_ead import FixedTour
from reinead.errors import ConfigError, check_at_least, check_within
from reinead.models.backbone import Backbone
from reinead.models.defender import ActiveDefender
from reinead.rollout import rollout
from reinead.tasks.base import Task
from reinead.train.episodes import sample_episodes
from reinead.train.oapa import PatchBank
from reinead.world.dynamics import OrbitDynamics
from reinead.world.world import World


@dataclass(frozen=True)
class TourConfig:
    """The search of the best fixed tour.

    Attributes:
        levels: values of u and v on [-1, 1] (odd, so standing still is among them): levels^2 tours.
        episodes: training episodes every tour is rated on.
        r_patch: share of them wearing their bank patch.
        seed: draws the episodes.
    """

    levels: int = 5
    episodes: int = 128
    r_patch: float = 0.5
    seed: int = 0

    def __post_init__(self) -> None:
        check_at_least(1, **{"baselines.tour.episodes": self.episodes})
        check_within(0, 1, **{"baselines.tour.r_patch": self.r_patch})
        check_at_least(3, **{"baselines.tour.levels": self.levels})
        if self.levels % 2 == 0:
            raise ConfigError(f"baselines.tour.levels must be odd, so that standing still is a tour, got {self.levels}")


def candidate_tours(dynamics: OrbitDynamics, horizon: int, levels: int) -> list[FixedTour]:
    """The constant tours of the grid, in grid order (u, then v, from -1)."""
    tours = []
    for u, v in product(np.linspace(-1.0, 1.0, levels), repeat=2):
        tour = FixedTour(horizon)
        tour.actions.copy_(torch.tensor([u * dynamics.max_step[0], v * dynamics.max_step[1]]))
        tours.append(tour)
    return tours


def search_fixed_tour(world: World, backbone: Backbone, defender: ActiveDefender, task: Task, bank: PatchBank,
                      dynamics: OrbitDynamics, horizon: int, config: TourConfig) -> tuple[FixedTour, dict]:
    """The best fixed tour of `candidate_tours` for the trained `defender`'s perception model, and
    every tour's accuracy at the last step on the training episodes (`metrics["tours"]`)."""
    episodes = sample_episodes(world, task, bank, config.episodes, config.r_patch, dynamics,
                               np.random.default_rng(config.seed))
    scores, tours = [], candidate_tours(dynamics, horizon, config.levels)
    with torch.no_grad():
        for tour in tours:
            trajectory = rollout(world, backbone, defender, episodes.scenes, episodes.patches,
                                 episodes.initial_states, dynamics, horizon, tour.for_batch(config.episodes))
            scores.append(task.correct(trajectory.outputs[-1], episodes.labels).float().mean().item())
    best = int(np.argmax(scores))
    return tours[best], {"tour": tours[best].actions[0].tolist(), "accuracy": scores[best],
                         "tours": [{"action": tour.actions[0].tolist(), "accuracy": score}
                                   for tour, score in zip(tours, scores, strict=True)]}
