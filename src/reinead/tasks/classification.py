"""Classification: y_t are class logits, L is cross-entropy, correct means the arg-max is right."""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F

from reinead.tasks.base import Task


class Classification(Task):
    """K-way classification of the object (paper section 4.2)."""

    name = "classification"

    def __init__(self, num_classes: int) -> None:
        self.num_outputs = num_classes

    def loss(self, outputs: torch.Tensor, targets: torch.Tensor) -> torch.Tensor:
        return F.cross_entropy(outputs, targets.to(outputs.device), reduction="none")

    def entropy(self, outputs: torch.Tensor) -> torch.Tensor:
        log_p = F.log_softmax(outputs, dim=-1)
        return -(log_p.exp() * log_p).sum(dim=-1)

    def target_probability(self, outputs: torch.Tensor, targets: torch.Tensor) -> torch.Tensor:
        return F.softmax(outputs, dim=-1).gather(-1, targets.to(outputs.device)[:, None])[:, 0]

    def correct(self, outputs: torch.Tensor, targets: torch.Tensor) -> torch.Tensor:
        return outputs.argmax(dim=-1).cpu() == targets.cpu()

    def fuse(self, outputs: torch.Tensor) -> torch.Tensor:
        """Log of the mean class probabilities over the views (a multi-view ensemble)."""
        return torch.logsumexp(F.log_softmax(outputs, dim=-1), dim=0) - math.log(outputs.shape[0])
