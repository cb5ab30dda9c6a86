"""Gradients that differ from the forward pass: the one trick the renderer and the purifying
defenders share."""

from __future__ import annotations

import torch


def straight_through(value: torch.Tensor, gradient_of: torch.Tensor) -> torch.Tensor:
    """`value` in the forward pass, the gradient of `gradient_of` in the backward pass (same shapes):
    BPDA's identity for a purifier (Athalye et al. 2018) and the straight-through estimator of a
    threshold (Bengio et al. 2013). The forward value is exactly `value`, since
    gradient_of - gradient_of.detach() is exactly zero."""
    return value.to(gradient_of).detach() + (gradient_of - gradient_of.detach())
