"""J_percep, the perception objective of the paper (eq. 9, algorithm 1): the loss at every step of
the episode plus lambda times the predictive entropy, averaged over steps and episodes."""

from __future__ import annotations

import torch

from reinead.tasks.base import Task


def perception_objective(task: Task, outputs: torch.Tensor, labels: torch.Tensor,
                         entropy_weight: float) -> torch.Tensor:
    """Mean over T steps and B episodes of L(y_t, y) + lambda H(y_t); outputs T x B x K, labels B."""
    steps, batch = outputs.shape[:2]
    flat = outputs.reshape(steps * batch, -1)
    targets = torch.cat([labels] * steps)
    return (task.loss(flat, targets) + entropy_weight * task.entropy(flat)).mean()
