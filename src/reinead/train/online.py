"""The online phase, algorithm 1: roll out the current policy, reward, GAE, PPO and J_percep.

Every iteration rolls out B episodes with Gaussian exploration around the policy's mean,
computes the dense reward r_t = L(y_{t-1}, y) - gamma L(y_t, y) from the perception model's
own losses (or an alternative of appendix C.10), estimates advantages with GAE (episodes end
at the horizon), and takes n updates: PPO-clip on the policy head, a value loss on the value
head, and J_percep on the perception model, each loss on its own parameters.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import torch

from reinead.defenses.base import Embodiment
from reinead.defenses.rein_ead import ReinEAD
from reinead.distributed import average_gradients, share
from reinead.errors import ConfigError, check_at_least, check_positive, check_within
from reinead.models.backbone import Backbone
from reinead.models.defender import ActiveDefender
from reinead.progress import progress
from reinead.rollout import Trajectory, replay, rollout
from reinead.tasks.base import Task
from reinead.train.checkpoint import Resumable, check_finite, resume_state, snapshot
from reinead.train.episodes import sample_episodes
from reinead.train.gae import generalized_advantage_estimate
from reinead.train.oapa import PatchBank, refresh_patch_bank
from reinead.train.perception import PERCEPTION_STEPS, perception_objective
from reinead.train.ppo import normalize_advantages, policy_loss, value_loss
from reinead.train.rewards import REWARDS, compute_rewards
from reinead.world.dynamics import OrbitDynamics
from reinead.world.world import World

REFRESH_ATTACKS = ("usp", "full_pipeline")
"""The attacks the bank refresh may make its patches with (`train.oapa.refresh_patch_bank`)."""


@dataclass(frozen=True)
class OnlineConfig:
    """The online phase (algorithm 1; paper table: gamma 0.95, n = 2).

    Attributes:
        iterations: roll-out and update rounds.
        batch: episodes per round (dealt out across the ranks of a distributed run).
        lr: AdamW learning rate of the perception model (the paper's lr_online).
        policy_lr: AdamW learning rate of the action and value heads. Beyond the paper, which
            gives one rate: the heads start from scratch where the perception model is already
            trained, and with the episode budget cut to fit 2 cores they need larger steps.
        updates: n, passes per round over the same episodes.
        perception_updates: beyond the paper, which takes J_percep on every pass (None): the
            number of the round's first passes that take it; the later ones train the action and
            value heads alone, so the policy gets more steps from its episodes without the
            perception model fitting them more often.
        minibatches: beyond the paper (one step a pass): each pass is split into this many
            minibatches of episodes, one optimiser step each, as CleanRL's PPO does, so a
            round takes updates x minibatches steps from the data it paid for.
        gamma: the return attenuation factor of the reward and of GAE.
        gae_lambda: GAE's lambda.
        clip: PPO's epsilon.
        value_weight: weight of the value loss.
        entropy_weight: lambda of J_percep.
        perception_steps: where J_percep is taken (`train.perception`): "every" step, as
            algorithm 1 writes it, or the "last" alone, as eq. (7) does.
        r_patch: share of episodes carrying an OAPA bank patch.
        reward: "dense" (eq. 11), "entropy" or "binary" (appendix C.10).
        kappa: the binary reward's confidence threshold.
        refresh_every: beyond the paper, off at 0: every this many iterations, re-make
            `refresh_count` bank patches by USP (`refresh_steps` steps) against the current
            defender. Refreshed patches live in this phase only (a resumed run starts again
            from the OAPA bank).
        refresh_attack: how the refresh makes its patches (`REFRESH_ATTACKS`): "usp" over
            uniform random trajectories, or "full_pipeline" along the defender's own as this
            phase samples them, which learns to steer its policy.
    """

    iterations: int = 100
    batch: int = 64
    lr: float = 3e-4
    policy_lr: float = 3e-4
    updates: int = 2
    perception_updates: int | None = None
    minibatches: int = 4
    gamma: float = 0.95
    gae_lambda: float = 0.95
    clip: float = 0.2
    value_weight: float = 0.5
    entropy_weight: float = 0.1
    perception_steps: str = "every"
    r_patch: float = 0.8
    reward: str = "dense"
    kappa: float = 0.95
    refresh_every: int = 0
    refresh_count: int = 128
    refresh_steps: int = 10
    refresh_attack: str = "usp"

    def __post_init__(self) -> None:
        named = {f"online.{key}": value for key, value in vars(self).items()}
        check_at_least(0, **{k: named[k] for k in ("online.iterations", "online.refresh_every",
                                                   "online.entropy_weight", "online.value_weight")})
        check_at_least(1, **{k: named[k] for k in ("online.batch", "online.updates", "online.minibatches",
                                                   "online.refresh_count", "online.refresh_steps")})
        check_positive(**{k: named[k] for k in ("online.lr", "online.policy_lr", "online.clip")})
        check_within(0, 1, **{k: named[k] for k in ("online.gamma", "online.gae_lambda", "online.r_patch",
                                                    "online.kappa")})
        if self.refresh_attack not in REFRESH_ATTACKS:
            raise ConfigError(f"unknown online.refresh_attack {self.refresh_attack!r}; choose from "
                              f"{', '.join(REFRESH_ATTACKS)}")
        if self.perception_steps not in PERCEPTION_STEPS:
            raise ConfigError(f"unknown online.perception_steps {self.perception_steps!r}; choose from "
                              f"{', '.join(PERCEPTION_STEPS)}")
        if self.reward not in REWARDS:
            raise ConfigError(f"unknown online.reward {self.reward!r}; choose from {', '.join(REWARDS)}")
        if self.perception_updates is not None and not 1 <= self.perception_updates <= self.updates:
            raise ConfigError(f"online.perception_updates must lie in [1, online.updates = {self.updates}], "
                              f"got {self.perception_updates}")
        if self.minibatches > self.batch:
            raise ConfigError(f"online.minibatches ({self.minibatches}) cannot exceed online.batch ({self.batch})")


def episode_rewards(task: Task, trajectory: Trajectory, labels: torch.Tensor, config: OnlineConfig) -> torch.Tensor:
    """H x B rewards of the trajectory's H + 1 predictions."""
    steps, batch = trajectory.outputs.shape[:2]
    flat, targets = trajectory.outputs.reshape(steps * batch, -1), torch.cat([labels] * steps)
    per_step = [f(flat, targets).view(steps, batch) for f in (task.loss, lambda o, _: task.entropy(o),
                                                             task.target_probability)]
    return compute_rewards(config.reward, *per_step, config.gamma, config.kappa)


def _apply(parameters: list[torch.nn.Parameter], loss: torch.Tensor) -> None:
    gradients = torch.autograd.grad(loss, parameters, retain_graph=True, allow_unused=True)
    for parameter, gradient in zip(parameters, gradients, strict=True):
        parameter.grad = gradient


def minibatch_rows(batch: int, minibatches: int, generator: torch.Generator) -> list[torch.Tensor]:
    """The episodes 0..batch-1 dealt into `minibatches` random parts of near-equal size (one part
    in order, drawing nothing, when there is one)."""
    if minibatches == 1:
        return [torch.arange(batch)]
    return list(torch.randperm(batch, generator=generator).tensor_split(minibatches))


def train_online(world: World, backbone: Backbone, defender: ActiveDefender, task: Task, bank: PatchBank | None,
                 dynamics: OrbitDynamics, horizon: int, config: OnlineConfig, rng: np.random.Generator,
                 generator: torch.Generator, log: Callable[[dict], None] | None = None,
                 resumable: Resumable | None = None) -> None:
    """Algorithm 1 for iterations start..config.iterations."""
    perception, policy = defender.perception_parameters(), defender.policy_parameters() + defender.value_parameters()
    optimizer = torch.optim.AdamW([{"params": perception, "lr": config.lr},
                                   {"params": policy, "lr": config.policy_lr}])
    start = resume_state(resumable, defender, optimizer, rng, generator)
    for iteration in progress(range(start, config.iterations), "online phase"):
        if bank is not None and config.refresh_every and iteration % config.refresh_every == 0:
            # the defender as this phase rolls it out, sampling its actions (USP draws its own)
            defense = ReinEAD(Embodiment(world, backbone, task, dynamics), defender, horizon, policy="sample")
            bank = refresh_patch_bank(bank, world, defense, config.refresh_count, config.refresh_steps, rng,
                                      generator, config.refresh_attack)
        episodes = sample_episodes(world, task, bank, share(config.batch), config.r_patch, dynamics, rng)
        with torch.no_grad():
            trajectory = rollout(world, backbone, defender, episodes.scenes, episodes.patches,
                                 episodes.initial_states, dynamics, horizon, "sample", generator)
            rewards = episode_rewards(task, trajectory, episodes.labels, config)
            advantages, returns = generalized_advantage_estimate(
                rewards, trajectory.values[:horizon], torch.zeros_like(trajectory.values[-1]), config.gamma,
                config.gae_lambda)
            advantages = normalize_advantages(advantages)
        defender.train()
        for update in range(config.updates):
            learns_perception = config.perception_updates is None or update < config.perception_updates
            learning = perception + policy if learns_perception else policy
            for rows in minibatch_rows(len(episodes.scenes), config.minibatches, generator):
                part = trajectory.select(rows)
                out = replay(defender, part)
                log_prob = defender.log_prob(out.action_mean[:, :horizon], part.actions.transpose(0, 1))
                ppo, stats = policy_loss(log_prob, part.log_probs.transpose(0, 1), advantages[:, rows].T,
                                         config.clip)
                critic = value_loss(out.value[:, :horizon], returns[:, rows].T)
                percep = perception_objective(task, out.outputs.transpose(0, 1), episodes.labels[rows],
                                              config.entropy_weight, config.perception_steps)
                optimizer.zero_grad()  # a part without gradients this pass is left as it is by AdamW
                if learns_perception:
                    _apply(perception, percep)
                _apply(policy, ppo + config.value_weight * critic)
                average_gradients(learning)
                check_finite("online", iteration, percep + ppo + config.value_weight * critic, learning)
                optimizer.step()
        defender.eval()
        snapshot(resumable, iteration + 1, defender, optimizer, rng, generator)
        if log is not None:
            final = task.correct(trajectory.outputs[-1], episodes.labels).float().mean()
            log({"phase": "online", "iteration": iteration, "losses/policy": ppo.item(), "losses/value": critic.item(),
                 "losses/perception": percep.item(), "losses/clip_fraction": stats.clip_fraction,
                 "losses/approx_kl": stats.approx_kl, "charts/mean_reward": rewards.sum(0).mean().item(),
                 "charts/final_accuracy": final.item(),
                 "charts/mean_abs_action": trajectory.actions.abs().mean().item()})
