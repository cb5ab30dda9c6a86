"""Rein-EAD as a defense: the trained active defender, moving by its policy's mean actions as the
paper tests it (registered as `rein_ead`; EAD's, the same architecture trained by `train.ead`,
moves the same way), by actions drawn from its policy (the sided variant, `rein_ead_sided`), or
by a control's."""

from __future__ import annotations

from contextlib import nullcontext

import torch
from torch import nn

from reinead.defenses.base import Defense, Embodiment, Response, temporarily
from reinead.models.defender import ActiveDefender
from reinead.rollout import rollout

TEST_POLICIES = ("mean", "sample", "uniform", "sweep", "sided_sweep", "tour")


class FixedTour(nn.Module):
    """A fixed tour's H x 2 actions in degrees, taken on every scene (`train.tour` searches the best);
    a buffer, so it saves and loads as a model does."""

    def __init__(self, horizon: int) -> None:
        super().__init__()
        self.register_buffer("actions", torch.zeros(horizon, 2))

    def for_batch(self, batch: int) -> torch.Tensor:
        """H x B x 2: the tour for B episodes."""
        return self.actions[:, None].expand(-1, batch, -1).clone()


class ReinEAD(Defense):
    """The perception and policy models of the paper; horizon 0 is the `rein_ead_single_view`
    control: the same trained model stopped after its first observation. With `policy="uniform"`
    the perception model moves at random instead (the "perception model only" row of the
    ablation), which makes the defender stochastic; with `policy="sweep"` it turns to the
    region's edge at full speed (`rollout.sweep_actions`), and with `policy="sided_sweep"` to the
    edge of a side a fair coin picks per episode (stochastic: no attack can know the side). These
    are the policy-free controls that tell what the learned policy adds to the same perception
    model. `policy="mean"` (`rein_ead`, the paper's test: "we use it directly as the actual
    action value") takes the mean actions, one deterministic trajectory per scene, which an attack
    that follows it can exploit (docs/results.md); one of two, by the episode's coin, where the
    policy is sided (`DefenderConfig.sided`). With `policy="sample"` (`rein_ead_sided`) the
    learned policy draws its actions around its mean with its std, a_t ~ pi(.), as it explores
    in training: a trajectory an attacker cannot know in advance. With `policy="tour"` it takes
    the H x 2 actions of `tour` on every scene (`rein_ead_tour`, the best fixed tour)."""

    def __init__(self, body: Embodiment, defender: ActiveDefender, horizon: int,
                 name: str = "rein_ead", policy: str = "sample", tour: FixedTour | None = None) -> None:
        super().__init__(body)
        if policy not in TEST_POLICIES:
            raise ValueError(f"unknown test policy {policy!r}; choose from {TEST_POLICIES}")
        if (policy == "tour") != (tour is not None) or (tour is not None and tour.actions.shape != (horizon, 2)):
            raise ValueError(f"the tour policy takes an H x 2 tour of horizon {horizon}, and only it takes one")
        self.defender, self.horizon, self.name, self.policy, self.tour = defender, horizon, name, policy, tour
        draws = policy in ("uniform", "sample", "sided_sweep") or (policy == "mean" and defender.config.sided)
        self.stochastic = horizon > 0 and draws  # one that never moves draws nothing

    @property
    def perception_key(self) -> object:
        return ("rein_ead", id(self.defender), self.horizon)

    @property
    def steered_by_views(self) -> bool:
        """Only the learned policy reading the belief b_t (the paper's pi(b_t)) sees the patch; the
        one reading the camera state (`DefenderConfig.policy_input`) and the controls do not."""
        return self.horizon > 0 and self.policy in ("mean", "sample") and self.defender.config.policy_input == "belief"

    def softened(self, temperature):
        """The views fusion's softmax at `temperature` (`DefenderConfig.fusion`); the task head's
        answer averages nothing and stays as it is."""
        views = self.defender.config.fusion == "views"
        return temporarily(self.defender, "view_temperature", temperature) if views else nullcontext()

    def respond(self, scenes, patches, initial_states, generator=None, actions=None, checkpointing=False,
                follow_camera=False):
        policy = self.policy if actions is None else actions
        if actions is None and self.tour is not None:
            policy = self.tour.for_batch(len(scenes))
        trajectory = rollout(self.world, self.backbone, self.defender, scenes, patches, initial_states,
                             self.dynamics, self.horizon, policy, self.random_source(generator), checkpointing,
                             follow_camera)
        return Response(trajectory.outputs, trajectory.beliefs, trajectory.actions, trajectory.states)
