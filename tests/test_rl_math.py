"""The reinforcement-learning arithmetic against hand computations: GAE, the rewards, PPO-clip."""

from __future__ import annotations

import math

import pytest
import torch

from reinead.errors import ConfigError
from reinead.tasks import Classification
from reinead.train.gae import generalized_advantage_estimate
from reinead.train.perception import perception_objective
from reinead.train.ppo import normalize_advantages, policy_loss, value_loss
from reinead.train.rewards import (
    REWARDS,
    binary_outcome_reward,
    compute_rewards,
    dense_reward,
    discounted_return,
    entropy_deduction_reward,
)

D = torch.float64
REWARDS_3 = torch.tensor([[1.0], [0.0], [2.0]], dtype=D)
VALUES_3 = torch.tensor([[0.5], [0.2], [0.1]], dtype=D)
LAST_0 = torch.zeros(1, dtype=D)


# ---------------------------------------------------------------- GAE


def test_gae_three_steps_by_hand():
    # gamma = 0.9, lam = 0.8, so gamma * lam = 0.72; V_3 = 0 (terminal).
    # delta_2 = 2 + 0.9 * 0   - 0.1 =  1.9
    # delta_1 = 0 + 0.9 * 0.1 - 0.2 = -0.11
    # delta_0 = 1 + 0.9 * 0.2 - 0.5 =  0.68
    # A_2 = 1.9
    # A_1 = -0.11 + 0.72 * 1.9   = 1.258
    # A_0 =  0.68 + 0.72 * 1.258 = 1.58576
    # returns = A + V = [2.08576, 1.458, 2.0]
    advantages, returns = generalized_advantage_estimate(REWARDS_3, VALUES_3, LAST_0, gamma=0.9, lam=0.8)
    assert advantages.shape == returns.shape == (3, 1)
    torch.testing.assert_close(advantages[:, 0], torch.tensor([1.58576, 1.258, 1.9], dtype=D))
    torch.testing.assert_close(returns[:, 0], torch.tensor([2.08576, 1.458, 2.0], dtype=D))


def test_gae_lambda_zero_is_the_one_step_td_error():
    advantages, returns = generalized_advantage_estimate(REWARDS_3, VALUES_3, LAST_0, gamma=0.9, lam=0.0)
    torch.testing.assert_close(advantages[:, 0], torch.tensor([0.68, -0.11, 1.9], dtype=D))
    torch.testing.assert_close(returns, advantages + VALUES_3)


def test_gae_lambda_one_is_the_monte_carlo_return_minus_the_value():
    # G_2 = 2, G_1 = 0 + 0.9 * 2 = 1.8, G_0 = 1 + 0.9 * 1.8 = 2.62
    advantages, returns = generalized_advantage_estimate(REWARDS_3, VALUES_3, LAST_0, gamma=0.9, lam=1.0)
    monte_carlo = torch.tensor([[2.62], [1.8], [2.0]], dtype=D)
    torch.testing.assert_close(returns, monte_carlo)
    torch.testing.assert_close(advantages, monte_carlo - VALUES_3)


def test_gae_bootstraps_from_last_values():
    # lam = 0, last step only: delta_2 = 2 + 0.9 * 1.0 - 0.1 = 2.8
    advantages, _ = generalized_advantage_estimate(REWARDS_3, VALUES_3, torch.ones(1, dtype=D), gamma=0.9, lam=0.0)
    assert advantages[2, 0].item() == pytest.approx(2.8)


def test_gae_columns_are_independent():
    other_rewards = torch.tensor([[-1.0], [3.0], [0.5]], dtype=D)
    other_values = torch.tensor([[0.0], [1.0], [-0.4]], dtype=D)
    other_last = torch.tensor([0.7], dtype=D)
    rewards = torch.cat([REWARDS_3, other_rewards], dim=1)
    values = torch.cat([VALUES_3, other_values], dim=1)
    last = torch.cat([LAST_0, other_last])
    both_a, both_r = generalized_advantage_estimate(rewards, values, last, gamma=0.9, lam=0.8)
    first_a, first_r = generalized_advantage_estimate(REWARDS_3, VALUES_3, LAST_0, gamma=0.9, lam=0.8)
    second_a, second_r = generalized_advantage_estimate(other_rewards, other_values, other_last, gamma=0.9, lam=0.8)
    torch.testing.assert_close(both_a, torch.cat([first_a, second_a], dim=1))
    torch.testing.assert_close(both_r, torch.cat([first_r, second_r], dim=1))
    assert not torch.allclose(first_a, second_a)


def test_gae_refuses_mismatched_shapes():
    with pytest.raises(ConfigError):
        generalized_advantage_estimate(REWARDS_3, VALUES_3[:2], LAST_0, gamma=0.9, lam=0.8)
    with pytest.raises(ConfigError):
        generalized_advantage_estimate(REWARDS_3, VALUES_3, torch.zeros(2, dtype=D), gamma=0.9, lam=0.8)


# ---------------------------------------------------------------- rewards

H, B = 8, 5


@pytest.mark.parametrize("gamma", [0.95, 1.0])
def test_dense_reward_telescopes(gamma):
    losses = torch.rand(H + 1, B, generator=torch.Generator().manual_seed(0), dtype=D) * 3
    rewards = dense_reward(losses, gamma)
    assert rewards.shape == (H, B)
    torch.testing.assert_close(discounted_return(rewards, gamma), losses[0] - gamma**H * losses[H])


def test_dense_reward_rows_by_hand():
    losses = torch.tensor([[2.0], [1.0], [1.5]], dtype=D)
    # r_1 = 2 - 0.5 * 1 = 1.5; r_2 = 1 - 0.5 * 1.5 = 0.25
    torch.testing.assert_close(dense_reward(losses, 0.5), torch.tensor([[1.5], [0.25]], dtype=D))


@pytest.mark.parametrize("gamma", [0.95, 1.0])
def test_entropy_deduction_telescopes(gamma):
    entropies = torch.rand(H + 1, B, generator=torch.Generator().manual_seed(1), dtype=D) * math.log(10)
    rewards = entropy_deduction_reward(entropies, gamma)
    assert rewards.shape == (H, B)
    torch.testing.assert_close(discounted_return(rewards, gamma), entropies[0] - gamma**H * entropies[H])


def test_discounted_return_by_hand():
    rewards = torch.tensor([[1.0], [2.0], [4.0]], dtype=D)
    # 1 + 0.5 * 2 + 0.25 * 4 = 3
    assert discounted_return(rewards, 0.5).item() == pytest.approx(3.0)


def test_binary_outcome_by_hand():
    probabilities = torch.tensor([[0.99, 0.10, 0.50],   # y_0: earns nothing whatever it is
                                  [0.95, 0.96, 0.20],
                                  [0.97, 0.95, 0.951]], dtype=D)
    expected = torch.tensor([[0.0, 1.0, 0.0],            # 0.95 is not > 0.95
                             [1.0, 0.0, 1.0]], dtype=D)
    rewards = binary_outcome_reward(probabilities, kappa=0.95)
    assert rewards.dtype == D
    torch.testing.assert_close(rewards, expected)
    torch.testing.assert_close(binary_outcome_reward(probabilities.float(), kappa=0.95), expected.float())


def test_compute_rewards_dispatches():
    losses = torch.tensor([[2.0], [1.0]], dtype=D)
    entropies = torch.tensor([[0.5], [0.1]], dtype=D)
    probabilities = torch.tensor([[0.1], [0.99]], dtype=D)
    got = {kind: compute_rewards(kind, losses, entropies, probabilities, gamma=1.0, kappa=0.9) for kind in REWARDS}
    torch.testing.assert_close(got["dense"], torch.tensor([[1.0]], dtype=D))
    torch.testing.assert_close(got["entropy"], torch.tensor([[0.4]], dtype=D))
    torch.testing.assert_close(got["binary"], torch.tensor([[1.0]], dtype=D))


def test_rewards_refuse_bad_settings():
    track = torch.rand(3, 2, dtype=D)
    with pytest.raises(ConfigError, match="dense"):
        compute_rewards("sparse", track, track, track, gamma=0.9, kappa=0.9)
    for gamma in (0.0, -0.1, 1.5):
        with pytest.raises(ConfigError):
            compute_rewards("dense", track, track, track, gamma=gamma, kappa=0.9)
        with pytest.raises(ConfigError):
            dense_reward(track, gamma)
        with pytest.raises(ConfigError):
            discounted_return(track, gamma)
    for kappa in (0.0, 1.0):
        with pytest.raises(ConfigError):
            binary_outcome_reward(track, kappa)


def test_rewards_carry_no_gradient():
    losses = torch.rand(3, 2, requires_grad=True)
    assert not dense_reward(losses, 0.9).requires_grad


# ---------------------------------------------------------------- PPO


def _clip_case(ratio: float, advantages: list[float]):
    log_prob = torch.tensor([-0.3, -1.2, -2.0], dtype=D, requires_grad=True)
    old_log_prob = log_prob.detach() - math.log(ratio)
    adv = torch.tensor(advantages, dtype=D)
    loss, stats = policy_loss(log_prob, old_log_prob, adv, clip=0.2)
    loss.backward()
    return loss, stats, log_prob.grad, adv


def test_ppo_clips_a_ratio_above_the_range_with_positive_advantage():
    loss, stats, grad, adv = _clip_case(1.5, [1.0, 2.0, 0.5])
    assert loss.item() == pytest.approx(-(1.2 * adv).mean().item())
    torch.testing.assert_close(grad, torch.zeros_like(grad))
    assert stats.clip_fraction == 1.0


def test_ppo_clips_a_ratio_below_the_range_with_negative_advantage():
    loss, _, grad, adv = _clip_case(0.5, [-1.0, -2.0, -0.5])
    assert loss.item() == pytest.approx(-(0.8 * adv).mean().item())
    torch.testing.assert_close(grad, torch.zeros_like(grad))


def test_ppo_inside_the_range_is_the_plain_surrogate():
    loss, stats, grad, adv = _clip_case(1.1, [1.0, -2.0, 0.5])
    assert loss.item() == pytest.approx(-(1.1 * adv).mean().item())
    # d/d log_prob of -mean(ratio * A) is -ratio * A / n
    torch.testing.assert_close(grad, -1.1 * adv / 3)
    assert grad.abs().min() > 0
    assert stats.clip_fraction == 0.0


def test_ppo_stats_by_hand():
    ratios = torch.tensor([1.5, 1.1, 0.5, 1.0], dtype=D)
    log_prob = torch.zeros(4, dtype=D)
    _, stats = policy_loss(log_prob, log_prob - ratios.log(), torch.ones(4, dtype=D), clip=0.2)
    # |r - 1| = 0.5, 0.1, 0.5, 0 -> two of four exceed 0.2
    assert stats.clip_fraction == pytest.approx(0.5)
    # sum (r - 1) = 0.1; sum log r = log(1.5 * 1.1 * 0.5 * 1) = log 0.825
    assert stats.approx_kl == pytest.approx((0.1 - math.log(0.825)) / 4)
    assert isinstance(stats.clip_fraction, float)
    assert isinstance(stats.approx_kl, float)


def test_value_loss_by_hand():
    values = torch.tensor([1.0, 2.0, 3.0], dtype=D)
    returns = torch.tensor([1.0, 0.0, 5.0], dtype=D)
    # 0.5 * mean(0, 4, 4) = 4 / 3
    assert value_loss(values, returns).item() == pytest.approx(4 / 3)


def test_normalize_advantages_by_hand():
    # mean 2, unbiased std 1
    normalized = normalize_advantages(torch.tensor([1.0, 2.0, 3.0], dtype=D))
    torch.testing.assert_close(normalized, torch.tensor([-1.0, 0.0, 1.0], dtype=D))
    assert torch.isfinite(normalize_advantages(torch.ones(4))).all()


def test_perception_objective_by_hand_at_every_step_and_at_the_last():
    """Two steps, one episode, two classes: cross-entropy plus lambda times entropy, averaged over
    the steps (algorithm 1) or taken at the last step (eq. 7)."""
    outputs = torch.tensor([[[0.0, 0.0]], [[2.0, 0.0]]])  # T = 2 x B = 1 x K = 2
    labels = torch.tensor([0])
    p = 1 / (1 + math.exp(-2.0))  # softmax of (2, 0) at the label
    last = -math.log(p) + 0.1 * -(p * math.log(p) + (1 - p) * math.log(1 - p))
    first = math.log(2) + 0.1 * math.log(2)
    task = Classification(2)
    assert perception_objective(task, outputs, labels, 0.1).item() == pytest.approx((first + last) / 2, rel=1e-6)
    assert perception_objective(task, outputs, labels, 0.1, "last").item() == pytest.approx(last, rel=1e-6)
    with pytest.raises(ValueError, match="unknown perception steps"):
        perception_objective(task, outputs, labels, 0.1, "first")
