"""Generalized advantage estimation (Schulman et al. 2016), as in Stable-Baselines3's rollout buffer."""

from __future__ import annotations

import torch
from torch import Tensor

from reinead.errors import ConfigError


@torch.no_grad()
def generalized_advantage_estimate(rewards: Tensor, values: Tensor, last_values: Tensor, gamma: float,
                                   lam: float) -> tuple[Tensor, Tensor]:
    """Advantages and value targets of T steps of B parallel episodes: (advantages [T, B], returns [T, B]).

    With V_T = `last_values` [B] (zeros when the episodes end at T, as Rein-EAD's fixed-horizon ones do):
        delta_t = r_t + gamma * V_{t+1} - V_t
        A_t     = delta_t + gamma * lam * A_{t+1},  A_T = 0
        returns = A + V  (the targets of the value loss)
    The special cases fall out of the recursion: lam = 0 leaves A_t = delta_t, the one-step TD error;
    lam = 1 makes the V terms telescope, so A_t = sum_k gamma^k r_{t+k} + gamma^(T-t) V_T - V_t, the
    Monte-Carlo return (bootstrapped by V_T, nothing when terminal) minus the value, and returns become
    the Monte-Carlo returns. No episode ends before T, so there is no done mask. Computed without grad.
    """
    if not 0.0 < gamma <= 1.0:
        raise ConfigError(f"discount gamma must lie in (0, 1], got {gamma}")
    if not 0.0 <= lam <= 1.0:
        raise ConfigError(f"GAE lambda must lie in [0, 1], got {lam}")
    if rewards.ndim != 2 or values.shape != rewards.shape or last_values.shape != rewards.shape[1:]:
        raise ConfigError(f"GAE needs rewards and values [T, B] and last_values [B]; got rewards "
                          f"{tuple(rewards.shape)}, values {tuple(values.shape)}, last_values "
                          f"{tuple(last_values.shape)}")
    advantages = torch.zeros_like(rewards)
    next_advantage = torch.zeros_like(last_values)
    next_value = last_values
    for t in reversed(range(rewards.shape[0])):
        delta = rewards[t] + gamma * next_value - values[t]
        next_advantage = delta + gamma * lam * next_advantage
        advantages[t] = next_advantage
        next_value = values[t]
    return advantages, advantages + values
