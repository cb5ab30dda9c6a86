"""The PPO-clip losses (Schulman et al. 2017), used by the paper's algorithm 1 to train the policy."""

from __future__ import annotations

from typing import NamedTuple

import torch
from torch import Tensor


class PPOStats(NamedTuple):
    """Diagnostics of one policy update: the share of clipped ratios and the k3 estimate of KL(old || new)."""

    clip_fraction: float
    approx_kl: float


def policy_loss(log_prob: Tensor, old_log_prob: Tensor, advantages: Tensor, clip: float) -> tuple[Tensor, PPOStats]:
    """The clipped surrogate loss -mean(min(r A, clamp(r, 1-clip, 1+clip) A)), r = exp(log_prob - old_log_prob).

    The min makes the objective pessimistic: once the ratio has moved past 1 +- clip in the direction the
    advantage favours, the clamped term wins and its gradient is zero, so one batch cannot push the policy
    far from the one that collected it. The stats are plain floats computed without grad; approx_kl is the
    k3 estimator mean((r - 1) - log r), which is non-negative and unbiased.
    """
    log_ratio = log_prob - old_log_prob
    ratio = torch.exp(log_ratio)
    unclipped = ratio * advantages
    clipped = torch.clamp(ratio, 1.0 - clip, 1.0 + clip) * advantages
    loss = -torch.min(unclipped, clipped).mean()
    with torch.no_grad():
        clip_fraction = ((ratio - 1.0).abs() > clip).float().mean().item()
        approx_kl = ((ratio - 1.0) - log_ratio).mean().item()
    return loss, PPOStats(clip_fraction=clip_fraction, approx_kl=approx_kl)


def value_loss(values: Tensor, returns: Tensor) -> Tensor:
    """The critic's regression loss 0.5 * mean((V - returns)^2), returns being the GAE targets."""
    return 0.5 * (values - returns).pow(2).mean()


def normalize_advantages(advantages: Tensor, eps: float = 1e-8) -> Tensor:
    """(A - mean) / (std + eps): one scale of advantages whatever the reward's, as SB3 does per minibatch.

    Uses the unbiased std of torch's default; eps keeps a batch of equal advantages finite (all zeros);
    a batch needs two or more elements, as the std of one is undefined (nan).
    """
    return (advantages - advantages.mean()) / (advantages.std() + eps)
