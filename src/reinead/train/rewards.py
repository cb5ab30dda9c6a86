"""The rewards of Rein-EAD over a horizon of H actions, as pure torch functions.

A trajectory has H+1 predictions y_0..y_H (one per observation) and H actions a_0..a_{H-1}; the reward
r_t (t = 1..H) scores action a_{t-1} by how the prediction changed from y_{t-1} to y_t, and sits in row
t-1 of every [H, B] output. Rewards are targets, not part of the graph: they are computed under
`torch.no_grad()`, so callers may pass tensors that still require grad.
"""

from __future__ import annotations

import torch
from torch import Tensor

from reinead.errors import ConfigError

REWARDS = ("dense", "entropy", "binary")


def _check_gamma(gamma: float) -> None:
    if not 0.0 < gamma <= 1.0:
        raise ConfigError(f"discount gamma must lie in (0, 1], got {gamma}")


def _check_track(name: str, track: Tensor) -> None:
    if track.ndim != 2 or track.shape[0] < 2:
        raise ConfigError(f"{name} must have shape [H+1, B] with H >= 1, got {tuple(track.shape)}")


@torch.no_grad()
def dense_reward(losses: Tensor, gamma: float) -> Tensor:
    """Paper eq. (11): r_t = L(y_{t-1}, y) - gamma * L(y_t, y) for t = 1..H.

    `losses` [H+1, B] holds the task loss of each prediction against the label. The discounted return of
    these rewards telescopes to L(y_0, y) - gamma^H L(y_H, y), so maximising it means ending with a low loss,
    while each step is paid for the improvement it makes (a dense signal, not only a final one).
    """
    _check_gamma(gamma)
    _check_track("losses", losses)
    return losses[:-1] - gamma * losses[1:]


@torch.no_grad()
def entropy_deduction_reward(entropies: Tensor, gamma: float) -> Tensor:
    """Paper appendix C.10, "direct entropy deduction": r_t = H(y_{t-1}) - gamma * H(y_t) for t = 1..H.

    A label-free variant of eq. (11): the agent is paid for making the prediction more certain. It
    telescopes like the dense reward, to H(y_0) - gamma^H H(y_H).
    """
    _check_gamma(gamma)
    _check_track("entropies", entropies)
    return entropies[:-1] - gamma * entropies[1:]


@torch.no_grad()
def binary_outcome_reward(target_probabilities: Tensor, kappa: float) -> Tensor:
    """Paper appendix C.10, binary outcome: r_t = 1[p_t(y) > kappa] for t = 1..H, as floats.

    `target_probabilities` [H+1, B] holds the probability each prediction gives the true class; the first
    row (y_0, before any action) earns nothing. The comparison is strict: p_t(y) == kappa gives 0.
    """
    if not 0.0 < kappa < 1.0:
        raise ConfigError(f"confidence threshold kappa must lie in (0, 1), got {kappa}")
    _check_track("target_probabilities", target_probabilities)
    return (target_probabilities[1:] > kappa).to(target_probabilities.dtype)


@torch.no_grad()
def discounted_return(rewards: Tensor, gamma: float) -> Tensor:
    """The return of each episode from its start: sum_{t=1..H} gamma^(t-1) r_t, for `rewards` [H, B] -> [B]."""
    _check_gamma(gamma)
    if rewards.ndim != 2:
        raise ConfigError(f"rewards must have shape [H, B], got {tuple(rewards.shape)}")
    powers = gamma ** torch.arange(rewards.shape[0], dtype=rewards.dtype, device=rewards.device)
    return (powers[:, None] * rewards).sum(dim=0)


def compute_rewards(kind: str, losses: Tensor, entropies: Tensor, target_probabilities: Tensor,
                    gamma: float, kappa: float) -> Tensor:
    """The [H, B] rewards of one of REWARDS: "dense" (eq. 11), "entropy" or "binary" (appendix C.10).

    All three tracks are passed so the caller need not know which one a kind reads; gamma and kappa
    are checked whichever kind is chosen, so a bad setting fails at once rather than on a switch of kind.
    """
    _check_gamma(gamma)
    if not 0.0 < kappa < 1.0:
        raise ConfigError(f"confidence threshold kappa must lie in (0, 1), got {kappa}")
    if kind == "dense":
        return dense_reward(losses, gamma)
    if kind == "entropy":
        return entropy_deduction_reward(entropies, gamma)
    if kind == "binary":
        return binary_outcome_reward(target_probabilities, kappa)
    raise ConfigError(f"unknown reward kind {kind!r}; choose one of {', '.join(REWARDS)}")
