"""EAD (Wu et al. 2024), the paper's predecessor and main baseline: the policy trained by
backpropagation through a differentiable environment.

EAD minimises eq. (2) of the paper, the expected task loss L(y_t, y) at a step t drawn uniformly
from {0..H}, over the perception parameters theta and the policy parameters phi at once. What
makes phi learn is the gradient of the later losses with respect to the actions that chose the
later views: the camera moves in torch and every observation is rendered differentiably in the
camera state (`rollout(follow_camera=True)`, `world.follow`), so d L(y_t) / d a_s reaches the
policy head through the renderer, the backbone and the transformer. Rein-EAD replaces this path
by PPO on a reward (no gradient of the environment needed).

Here the phase starts from the run's offline-phase perception model (the same backbone, OAPA
bank and random-policy perception training as Rein-EAD; the paper trains EAD for "50 + 50"
epochs, the same two stages), with actions sampled around the policy's mean by the
reparameterisation a = mu + sigma * eps (the policy's fixed std), so exploration keeps the
gradient. Silhouette edges carry no camera gradient (`world.follow`): where a view's loss
changes only as the object's outline moves, EAD's policy learns nothing from it.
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
from reinead.rollout import rollout
from reinead.tasks.base import Task
from reinead.train.checkpoint import check_finite
from reinead.train.episodes import sample_episodes
from reinead.train.oapa import PatchBank
from reinead.train.perception import perception_objective
from reinead.world.dynamics import OrbitDynamics
from reinead.world.world import World


@dataclass(frozen=True)
class EADConfig:
    """EAD's training by backpropagation through the environment.

    The defaults match the demo's online phase in episodes (100 steps of 64, 6,400 episodes),
    cut from the paper's 50 epochs to fit 2 cores like the rest of the demo.

    Attributes:
        iterations: optimiser steps, each on a fresh batch of episodes.
        batch: episodes per step (dealt out across the ranks of a distributed run).
        lr: AdamW learning rate of the perception model and the policy head together (EAD
            trains both on one objective).
        entropy_weight: weight of the predictive entropy beside the loss; 0, EAD's objective
            (eq. 2) being the loss alone (J_percep's entropy term is Rein-EAD's).
        r_patch: share of episodes carrying an OAPA bank patch.
    """

    iterations: int = 100
    batch: int = 64
    lr: float = 3e-4
    entropy_weight: float = 0.0
    r_patch: float = 0.8

    def __post_init__(self) -> None:
        check_at_least(0, **{"ead.iterations": self.iterations, "ead.entropy_weight": self.entropy_weight})
        check_at_least(1, **{"ead.batch": self.batch})
        check_positive(**{"ead.lr": self.lr})
        check_within(0, 1, **{"ead.r_patch": self.r_patch})


def ead_parameters(defender: ActiveDefender) -> list[torch.nn.Parameter]:
    """What EAD trains: the perception model and the policy head (it has no use for the value head)."""
    return defender.perception_parameters() + defender.policy_parameters()


def train_ead(world: World, backbone: Backbone, defender: ActiveDefender, task: Task, bank: PatchBank | None,
              dynamics: OrbitDynamics, horizon: int, config: EADConfig, rng: np.random.Generator,
              generator: torch.Generator, log: Callable[[dict], None] | None = None) -> dict[str, float]:
    """Train `defender` in place by EAD's objective; returns the means over the last (up to) ten
    steps of the objective, the accuracy at t = H and the mean |action| of the training episodes."""
    parameters = ead_parameters(defender)
    optimizer = torch.optim.AdamW(parameters, lr=config.lr)
    recent: list[dict[str, float]] = []
    for iteration in progress(range(config.iterations), "EAD"):
        episodes = sample_episodes(world, task, bank, share(config.batch), config.r_patch, dynamics, rng)
        defender.train()
        trajectory = rollout(world, backbone, defender, episodes.scenes, episodes.patches, episodes.initial_states,
                             dynamics, horizon, "sample", generator, follow_camera=True)
        loss = perception_objective(task, trajectory.outputs, episodes.labels, config.entropy_weight)
        optimizer.zero_grad()
        loss.backward()
        average_gradients(parameters)
        check_finite("ead", iteration, loss, parameters)
        optimizer.step()
        defender.eval()
        entry = {"objective": loss.item(),
                 "final_accuracy": task.correct(trajectory.outputs[-1].detach(), episodes.labels).float().mean().item(),
                 "mean_abs_action": trajectory.actions.detach().abs().mean().item()}
        recent = [*recent[-9:], entry]
        if log is not None:
            log({"phase": "ead", "iteration": iteration, "losses/perception": entry["objective"],
                 "charts/final_accuracy": entry["final_accuracy"], "charts/mean_abs_action": entry["mean_abs_action"]})
    return {key: float(np.mean([entry[key] for entry in recent])) for key in recent[0]} if recent else {}
