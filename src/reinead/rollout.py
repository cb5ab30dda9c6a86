"""Episodes of the active defender in the world, batched: the loop of the paper's figure 1.

    o_t = render(s_t, x, patch) -> f_t = backbone(o_t) -> {y_t, a_t, V_t} = defender(f_t, s_t, a_{t-1})
    s_{t+1} = clip(s_t + a_t)

for t = 0..H: H + 1 observations and predictions, H actions. The same function serves the
trainer (actions sampled from the policy, no gradient), the evaluation (mean actions) and
the adaptive attacks (actions given, gradients flowing from the predictions back to the
patch textures through the defender, the backbone and the renderer).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import torch
from torch.utils.checkpoint import checkpoint

from reinead.autograd import straight_through
from reinead.models.backbone import Backbone
from reinead.models.defender import ActiveDefender, DefenderOutput
from reinead.world.dynamics import OrbitDynamics
from reinead.world.scene import Scene
from reinead.world.world import World

POLICIES = ("mean", "sample", "uniform", "sweep", "sided_sweep")


@dataclass(frozen=True)
class Trajectory:
    """A batch of B episodes of horizon H.

    Attributes:
        features: (H + 1) x B x D backbone features of the observations.
        states: (H + 1) x B x 2 camera states (yaw, pitch) in degrees.
        previous_actions: (H + 1) x B x 2 action before each step (zeros at t = 0).
        actions: H x B x 2 actions taken (as sampled, before the environment clips them).
        outputs: (H + 1) x B x K task outputs y_t.
        beliefs: (H + 1) x B x d the defender's beliefs b_t, which the heads read.
        values: (H + 1) x B value estimates.
        log_probs: H x B log-probabilities of the actions under the policy when sampled.
        sides: 1 x B the episodes' sides, +-1, of a sided policy (`DefenderConfig.sided`; ones
            otherwise).
    """

    features: torch.Tensor
    states: torch.Tensor
    previous_actions: torch.Tensor
    actions: torch.Tensor
    outputs: torch.Tensor
    beliefs: torch.Tensor
    values: torch.Tensor
    log_probs: torch.Tensor
    sides: torch.Tensor

    def select(self, episodes: torch.Tensor) -> Trajectory:
        """The sub-batch of the given episode indices (a PPO minibatch)."""
        return Trajectory(**{name: value[:, episodes] for name, value in vars(self).items()})


def replay(defender: ActiveDefender, trajectory: Trajectory) -> DefenderOutput:
    """The defender's outputs over every step of a recorded trajectory in one causal pass
    (batch first: B x (H + 1) x ...), with gradients: what the training updates work on."""
    return defender(trajectory.features.transpose(0, 1), trajectory.states.transpose(0, 1),
                    trajectory.previous_actions.transpose(0, 1), trajectory.sides[0])


def observe(world: World, backbone: Backbone, scenes: Sequence[Scene], states: np.ndarray | torch.Tensor,
            patch_textures: torch.Tensor | None, checkpointing: bool = False) -> torch.Tensor:
    """B x D backbone features of the scenes seen from the states (gradients reach the patches,
    and the states too when they are a tensor that requires them: `camera_gradient`).

    With `checkpointing`, the render and the backbone keep no activations for the backward
    pass and run again during it (Chen et al. 2016): what lets an attack backpropagate
    through a whole trajectory in bounded memory.
    """
    moving = isinstance(states, torch.Tensor) and states.requires_grad

    def features(textures: torch.Tensor | None, at: np.ndarray | torch.Tensor) -> torch.Tensor:
        return backbone.forward_features(world.render(scenes, at, textures, camera_gradient=moving).image)

    if checkpointing and patch_textures is not None and patch_textures.requires_grad:
        return checkpoint(features, patch_textures, states, use_reentrant=False)
    return features(patch_textures, states)


def move_camera(camera: torch.Tensor, action: torch.Tensor, dynamics: OrbitDynamics, reached: np.ndarray
           ) -> tuple[torch.Tensor, torch.Tensor]:
    """T(s, a) = clip(s + clip(a)) in torch: the next B x 2 states (float64) and the applied
    action clip(a) (float32), differentiable in the action and in the states `camera`; their
    values are the numpy transition's exactly (`reached`, the next states)."""
    bound = torch.tensor(dynamics.max_step, dtype=torch.float64)
    applied = torch.minimum(torch.maximum(action.cpu().double(), -bound), bound)
    low, high = (torch.from_numpy(edge) for edge in (dynamics.low, dynamics.high))
    moved = torch.minimum(torch.maximum(camera + applied, low), high)
    return straight_through(torch.from_numpy(reached), moved), applied.float()


def uniform_actions(generator: torch.Generator, horizon: int, batch: int, dynamics: OrbitDynamics) -> torch.Tensor:
    """H x B x 2 actions uniform over the action bounds (the uniform superset policy of appendix C.3)."""
    bound = torch.tensor(dynamics.max_step, dtype=torch.float32)
    return (2 * torch.rand(horizon, batch, 2, generator=generator) - 1) * bound


def fair_coin(batch: int, generator: torch.Generator) -> torch.Tensor:
    """B sides, +-1, a fair coin each."""
    return torch.where(torch.rand(batch, generator=generator) < 0.5, -1.0, 1.0)


def episode_sides(defender: ActiveDefender, batch: int, generator: torch.Generator | None) -> torch.Tensor:
    """B sides of a sided policy's episodes (`DefenderConfig.sided`, `fair_coin`); ones where the
    policy is not sided or no random source is given."""
    if not defender.config.sided or generator is None:
        return torch.ones(batch)
    return fair_coin(batch, generator)


def sweep_actions(horizon: int, batch: int, dynamics: OrbitDynamics, sides: torch.Tensor | None = None
                  ) -> torch.Tensor:
    """H x B x 2 actions of a fixed sweep: the largest yaw step every step, no pitch, so the camera
    turns to the region's edge as fast as it may (a policy-free control for the learned policy);
    towards each episode's side (B signs, +-1) where `sides` are given, else towards positive yaw."""
    actions = torch.tensor([dynamics.max_step[0], 0.0]).expand(horizon, batch, 2).clone()
    if sides is not None:
        actions[..., 0] *= sides
    return actions


def rollout(world: World, backbone: Backbone, defender: ActiveDefender, scenes: Sequence[Scene],
            patch_textures: torch.Tensor | None, initial_states: np.ndarray, dynamics: OrbitDynamics,
            horizon: int, policy: str | torch.Tensor = "mean", generator: torch.Generator | None = None,
            checkpointing: bool = False, follow_camera: bool = False) -> Trajectory:
    """Run B episodes of `horizon` actions.

    Args:
        policy: "mean" (test time), "sample" (training: Gaussian exploration with the
            defender's fixed std), "uniform" (actions uniform over the bounds), "sweep"
            (`sweep_actions`), "sided_sweep" (the sweep towards a side a fair coin picks per
            episode), or an H x B x 2 tensor of actions to take.
        generator: the random source of "sample", "uniform" and "sided_sweep".
        checkpointing: recompute each observation in the backward pass instead of storing it
            (`observe`); the outputs and gradients are the same.
        follow_camera: the camera moves in torch (`move_camera`) and every render follows it
            (`camera_gradient`), so the outputs are differentiable in where the actions take
            the camera, and the actions and states the defender reads carry their gradient;
            the outputs are the same.
    """
    if isinstance(policy, str) and policy not in POLICIES:
        raise ValueError(f"unknown policy {policy!r}; choose from {POLICIES} or give actions")
    batch = len(scenes)
    given = policy
    if isinstance(policy, str) and policy == "uniform":
        given = uniform_actions(generator, horizon, batch, dynamics)
    elif isinstance(policy, str) and policy == "sweep":
        given = sweep_actions(horizon, batch, dynamics)
    elif isinstance(policy, str) and policy == "sided_sweep":
        given = sweep_actions(horizon, batch, dynamics, fair_coin(batch, generator))
    sides = episode_sides(defender, batch, generator if isinstance(policy, str) and policy in ("mean", "sample")
                          else None)
    states = np.asarray(initial_states, dtype=np.float64)
    previous = torch.zeros(batch, 2)
    camera = torch.from_numpy(states) if follow_camera else None  # the states in torch, followed
    cache = None
    record: dict[str, list[torch.Tensor]] = {key: [] for key in ("features", "states", "previous", "actions",
                                                                  "outputs", "beliefs", "values", "log_probs")}
    for t in range(horizon + 1):
        features = observe(world, backbone, scenes, states if camera is None else camera, patch_textures,
                           checkpointing)
        state = torch.as_tensor(states, dtype=torch.float32) if camera is None else camera.float()
        out, cache = defender.step(features, state, previous, cache, sides)
        for key, value in (("features", features), ("states", state), ("previous", previous),
                           ("outputs", out.outputs), ("beliefs", out.belief), ("values", out.value)):
            record[key].append(value)
        if t == horizon:
            break
        if isinstance(given, torch.Tensor):
            action = given[t].to(out.action_mean.device)
        elif policy == "sample":
            noise = torch.randn(out.action_mean.shape, generator=generator).to(out.action_mean.device)
            action = out.action_mean + noise * defender.action_distribution(out.action_mean).stddev
        else:
            action = out.action_mean
        record["log_probs"].append(defender.log_prob(out.action_mean, action.detach()))
        record["actions"].append(action)
        applied = dynamics.clip_actions(action.detach().cpu().numpy().astype(np.float64))
        states = dynamics.transition(states, applied)
        previous = torch.as_tensor(applied, dtype=torch.float32)
        if camera is not None:
            camera, moved = move_camera(camera, action, dynamics, states)
            previous = straight_through(previous, moved).to(previous.device)
    empty = torch.zeros(0, batch, 2, device=features.device)
    return Trajectory(
        features=torch.stack(record["features"]),
        states=torch.stack(record["states"]),
        previous_actions=torch.stack(record["previous"]),
        actions=torch.stack(record["actions"]) if record["actions"] else empty,
        outputs=torch.stack(record["outputs"]),
        beliefs=torch.stack(record["beliefs"]),
        values=torch.stack(record["values"]),
        log_probs=torch.stack(record["log_probs"]) if record["log_probs"] else empty[..., 0],
        sides=sides[None].to(features.device),
    )
