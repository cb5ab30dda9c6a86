"""J_percep, the perception objective of the paper: the loss plus lambda times the predictive
entropy, averaged over episodes, and over the steps it is taken at.

The paper gives it two ways. Algorithm 1 sums it over every step t of the episode; eq. (7), the
multi-step objective it estimates, takes it at the last step H alone, the answer the defender
gives (and the one an attack on the final prediction targets). `PERCEPTION_STEPS` names both:
"every" (algorithm 1, the default) and "last" (eq. 7).
"""

from __future__ import annotations

import torch

from reinead.tasks.base import Task

PERCEPTION_STEPS = ("every", "last")


def perception_objective(task: Task, outputs: torch.Tensor, labels: torch.Tensor, entropy_weight: float,
                         steps: str = "every") -> torch.Tensor:
    """Mean of L(y_t, y) + lambda H(y_t) over B episodes and the chosen steps ("every" t, or the
    "last" alone); outputs T x B x K, labels B."""
    if steps not in PERCEPTION_STEPS:
        raise ValueError(f"unknown perception steps {steps!r}; choose from {PERCEPTION_STEPS}")
    chosen = outputs[-1:] if steps == "last" else outputs
    flat = chosen.reshape(-1, chosen.shape[-1])
    targets = torch.cat([labels] * len(chosen))
    return (task.loss(flat, targets) + entropy_weight * task.entropy(flat)).mean()
