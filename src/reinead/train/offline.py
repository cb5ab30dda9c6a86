"""The offline phase (appendix C.5, "curriculum training"): perception first, from a random policy.

Episodes are rolled out with actions uniform over the bounds; the perception model (token
embedding, transformer, task head) is trained on J_percep over every step. The policy and
value heads are untouched, so the online phase starts from a perception model that can
already supervise it.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import torch

from reinead.distributed import average_gradients, share
from reinead.errors import check_at_least, check_positive, check_within
from reinead.models.backbone import Backbone
from reinead.models.defender import ActiveDefender
from reinead.progress import progress
from reinead.rollout import replay, rollout
from reinead.tasks.base import Task
from reinead.train.checkpoint import Resumable, check_finite, resume_state, snapshot
from reinead.train.episodes import sample_episodes
from reinead.train.oapa import PatchBank
from reinead.train.perception import perception_objective
from reinead.world.dynamics import OrbitDynamics
from reinead.world.world import World


@dataclass(frozen=True)
class OfflineConfig:
    """The offline phase.

    Attributes:
        iterations: optimiser steps, each on a fresh batch of random-policy episodes.
        batch: episodes per step (dealt out across the ranks of a distributed run).
        lr: AdamW learning rate of the perception model.
        entropy_weight: lambda, the weight of the predictive entropy in J_percep.
        r_patch: share of episodes carrying an OAPA bank patch.
    """

    iterations: int = 150
    batch: int = 64
    lr: float = 1e-3
    entropy_weight: float = 0.1
    r_patch: float = 0.8

    def __post_init__(self) -> None:
        check_at_least(0, **{"offline.iterations": self.iterations})
        check_at_least(1, **{"offline.batch": self.batch})
        check_positive(**{"offline.lr": self.lr})
        check_at_least(0, **{"offline.entropy_weight": self.entropy_weight})
        check_within(0, 1, **{"offline.r_patch": self.r_patch})


def train_offline(world: World, backbone: Backbone, defender: ActiveDefender, task: Task, bank: PatchBank | None,
                  dynamics: OrbitDynamics, horizon: int, config: OfflineConfig, rng: np.random.Generator,
                  generator: torch.Generator, log: Callable[[dict], None] | None = None,
                  resumable: Resumable | None = None) -> None:
    """Train the perception model on random-policy episodes (iterations start..config.iterations)."""
    optimizer = torch.optim.AdamW(defender.perception_parameters(), lr=config.lr)
    start = resume_state(resumable, defender, optimizer, rng, generator)
    for iteration in progress(range(start, config.iterations), "offline phase"):
        episodes = sample_episodes(world, task, bank, share(config.batch), config.r_patch, dynamics, rng)
        with torch.no_grad():
            trajectory = rollout(world, backbone, defender, episodes.scenes, episodes.patches,
                                 episodes.initial_states, dynamics, horizon, "uniform", generator)
        defender.train()
        out = replay(defender, trajectory)
        loss = perception_objective(task, out.outputs.transpose(0, 1), episodes.labels, config.entropy_weight)
        optimizer.zero_grad()
        loss.backward()
        average_gradients(defender.perception_parameters())
        check_finite("offline", iteration, loss, defender.perception_parameters())
        optimizer.step()
        defender.eval()
        snapshot(resumable, iteration + 1, defender, optimizer, rng, generator)
        if log is not None:
            final = task.correct(out.outputs[:, -1], episodes.labels).float().mean()
            log({"phase": "offline", "iteration": iteration, "losses/perception": loss.item(),
                 "charts/final_accuracy": final.item()})
