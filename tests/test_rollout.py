"""`rollout` on its own: the record PPO trains on is consistent with the episode that was played."""

import copy
from dataclasses import replace

import numpy as np
import pytest
import torch

from reinead.rollout import replay, rollout


@pytest.fixture(scope="module")
def parts(trained_run):
    trained, defenses = trained_run
    world = trained.world
    scenes = [world.scene("test", i) for i in range(6)]
    patches = torch.rand(6, 3, 32, 32, generator=torch.Generator().manual_seed(0))
    dynamics = defenses["rein_ead"].dynamics
    start = dynamics.initial_states(np.random.default_rng(0), 6)
    return trained, dynamics, scenes, patches, start


def play(parts, policy, generator=None, defender=None):
    trained, dynamics, scenes, patches, start = parts
    with torch.no_grad():
        return rollout(trained.world, trained.backbone, defender or trained.defender, scenes, patches, start,
                       dynamics, dynamics.horizon, policy, generator)


def sided(defender):
    """The same trained networks as a sided policy (`DefenderConfig.sided`)."""
    twin = copy.deepcopy(defender)
    twin.config = replace(defender.config, sided=True)
    return twin


@pytest.mark.parametrize("kind", ["gaussian", "sided"])
def test_the_ppo_ratio_is_one_at_the_first_update_on_fresh_data(parts, kind):
    """Replaying a sampled trajectory in one causal pass (what PPO's update does) gives back the
    log-probabilities recorded step by step with the key-value cache: the ratio starts at 1 (for a
    sided policy too, whose replay reads the episodes' recorded sides)."""
    defender, horizon = parts[0].defender, parts[1].horizon
    defender = sided(defender) if kind == "sided" else defender
    trajectory = play(parts, "sample", torch.Generator().manual_seed(1), defender)
    assert kind == "gaussian" or set(trajectory.sides[0].tolist()) == {-1.0, 1.0}
    with torch.no_grad():
        out = replay(defender, trajectory)
        log_prob = defender.log_prob(out.action_mean[:, :horizon], trajectory.actions.transpose(0, 1))
    ratio = (log_prob - trajectory.log_probs.transpose(0, 1)).exp()
    torch.testing.assert_close(ratio, torch.ones_like(ratio), rtol=0, atol=1e-4)
    torch.testing.assert_close(out.outputs.transpose(0, 1), trajectory.outputs, rtol=1e-4, atol=1e-4)
    assert not torch.allclose(trajectory.actions, play(parts, "mean", defender=defender).actions)  # it did explore


def test_a_sided_policy_turns_to_its_episodes_side(parts):
    """A sided policy's mean yaw steps point to each episode's side, a fair coin drawn from the
    random source (so a seed replays it), and to +1 without one; a Gaussian policy's sides are
    ones."""
    defender = sided(parts[0].defender)
    trajectory = play(parts, "mean", torch.Generator().manual_seed(7), defender)
    sides = trajectory.sides[0]
    assert set(sides.tolist()) == {-1.0, 1.0}
    assert torch.equal(torch.sign(trajectory.actions[..., 0]), sides.expand_as(trajectory.actions[..., 0]))
    assert torch.equal(play(parts, "mean", torch.Generator().manual_seed(7), defender).states, trajectory.states)
    assert (play(parts, "mean", defender=defender).actions[..., 0] > 0).all()
    assert torch.equal(play(parts, "sample", torch.Generator().manual_seed(7)).sides, torch.ones(1, 6))


def test_previous_actions_and_states_follow_the_clipped_actions(parts):
    """Step t + 1 sees the action of step t clipped to its bound, and the camera moved by it."""
    _, dynamics, *_ = parts
    trajectory = play(parts, "sample", torch.Generator().manual_seed(2))
    assert torch.equal(trajectory.previous_actions[0], torch.zeros(6, 2))
    states = trajectory.states.double().numpy()
    for t in range(dynamics.horizon):
        applied = dynamics.clip_actions(trajectory.actions[t].double().numpy())
        np.testing.assert_allclose(trajectory.previous_actions[t + 1].numpy(), applied, rtol=0, atol=1e-5)
        np.testing.assert_allclose(states[t + 1], dynamics.transition(states[t], applied), rtol=0, atol=1e-4)


def test_given_actions_are_clipped_like_the_policys(parts):
    """Actions three times the bound move the camera exactly as much as the bound itself; the
    record keeps them as given (their log-probability is the policy's density of them)."""
    _, dynamics, *_ = parts
    bound = torch.tensor(dynamics.max_step, dtype=torch.float32)
    signs = torch.tensor([[[1.0, -1.0]], [[-1.0, 1.0]]]).expand(dynamics.horizon, 6, 2)
    far, edge = play(parts, 3 * bound * signs), play(parts, bound * signs)
    assert torch.equal(far.states, edge.states) and torch.equal(far.previous_actions, edge.previous_actions)
    assert torch.equal(far.actions, 3 * bound * signs)
    assert (far.log_probs < edge.log_probs).all()


def test_uniform_and_sweep_policies(parts):
    """Uniform actions lie within the bounds and differ by seed; the sweep turns by the full yaw
    bound every step until the region's edge, without pitch."""
    _, dynamics, *_ = parts
    bound = torch.tensor(dynamics.max_step, dtype=torch.float32)
    first, second = (play(parts, "uniform", torch.Generator().manual_seed(s)) for s in (3, 4))
    assert (first.actions.abs() <= bound).all() and not torch.equal(first.actions, second.actions)
    sweep = play(parts, "sweep")
    start = torch.as_tensor(parts[4], dtype=torch.float32)
    expected = (start[:, 0] + dynamics.horizon * bound[0]).clamp(max=dynamics.high[0])
    torch.testing.assert_close(sweep.states[-1, :, 0], expected)
    torch.testing.assert_close(sweep.states[-1, :, 1], start[:, 1])


def test_the_sided_sweep_turns_to_a_coins_side_every_step(parts):
    """The sided sweep is the sweep with each episode's yaw signed by a fair coin: the same full
    step every step, both sides among the episodes, the same sides from the same seed, others from
    another."""
    _, dynamics, *_ = parts
    first, again, other = (play(parts, "sided_sweep", torch.Generator().manual_seed(s)) for s in (5, 5, 6))
    yaw = first.actions[..., 0]
    assert torch.equal(yaw.abs(), torch.full_like(yaw, dynamics.max_step[0])) and (first.actions[..., 1] == 0).all()
    assert set(yaw[0].sign().tolist()) == {-1.0, 1.0} and torch.equal(yaw.sign(), yaw[0].sign().expand_as(yaw))
    assert torch.equal(again.states, first.states) and not torch.equal(other.actions, first.actions)


def test_following_the_camera_keeps_the_episode_and_adds_the_path_through_where_it_looks(parts):
    """With `follow_camera` the episode is the same, number for number; the gradient of the final
    answer now reaches the actions that moved the camera (nothing does without it, where the
    camera's movement is a constant), and the patch's gradient changes by the path through the
    policy's actions. Given actions beyond the bound move the camera no further: no gradient."""
    trained, dynamics, scenes, patches, start = parts

    def final(follow: bool, actions: torch.Tensor | None = None):
        textures = patches.clone().requires_grad_(True)
        trajectory = rollout(trained.world, trained.backbone, trained.defender, scenes, textures, start, dynamics,
                             dynamics.horizon, "mean" if actions is None else actions, follow_camera=follow)
        return trajectory, textures

    plain, plain_patches = final(False)
    followed, followed_patches = final(True)
    for name in ("outputs", "states", "previous_actions", "actions"):
        assert torch.equal(getattr(plain, name), getattr(followed, name)), name
    (plain_gradient,) = torch.autograd.grad(plain.outputs[-1].logsumexp(1).sum(), plain_patches)
    (followed_gradient,) = torch.autograd.grad(followed.outputs[-1].logsumexp(1).sum(), followed_patches)
    assert not torch.allclose(plain_gradient, followed_gradient)
    bound = torch.tensor(dynamics.max_step, dtype=torch.float32)
    inside = (0.5 * bound * torch.ones(dynamics.horizon, 6, 2)).requires_grad_(True)
    beyond = (3 * bound * torch.ones(dynamics.horizon, 6, 2)).requires_grad_(True)
    for actions, moves in ((inside, True), (beyond, False)):
        trajectory, _ = final(True, actions)
        (gradient,) = torch.autograd.grad(trajectory.outputs[-1].logsumexp(1).sum(), actions, allow_unused=True)
        assert (gradient is not None and gradient.abs().sum() > 0) == moves
    trajectory, _ = final(False, inside)
    assert torch.autograd.grad(trajectory.outputs[-1].logsumexp(1).sum(), inside, allow_unused=True)[0] is None
