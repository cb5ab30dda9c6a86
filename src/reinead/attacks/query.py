"""What the query-based (black-box) attacks share: the score they may read and their budget.

Threat model: the attacker sees only the defended system's final output for a patch it
submits (its scores, as a face-recognition API returns similarities), never a gradient or a
weight. Every submitted patch costs one query per scene; the budget is a hard limit on them.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from reinead.attacks.base import Attack, AttackTarget, Optimised
from reinead.errors import ConfigError, check_positive


@dataclass
class QueryAttack(Attack):
    """Budget and batching of a query attack.

    Attributes:
        queries: the most patches it may submit per scene (paper: 10,000).
        samples: patches submitted per estimate (paper: 100).
        alpha: the step size (paper: 0.05 for RGF, 0.1 for NAttack).
        sigma: the size of the random probes.
        query_batch: probes rendered together, to bound memory.
    """

    queries: int = 10_000
    samples: int = 100
    alpha: float = 0.05
    sigma: float = 0.05
    query_batch: int = 20

    def __post_init__(self) -> None:
        check_positive(queries=self.queries, samples=self.samples, alpha=self.alpha, sigma=self.sigma,
                       query_batch=self.query_batch)
        if self.iterations < 1:
            raise ConfigError(f"{self.name}: a budget of {self.queries} queries does not pay for one estimate "
                              f"of {self.samples} samples")

    @property
    def per_iteration(self) -> int:
        """Queries per scene one iteration submits."""
        return self.samples

    @property
    def iterations(self) -> int:
        """Iterations the budget pays for, keeping one query for the final score."""
        return (self.queries - 1) // self.per_iteration

    def objective(self, target, patches):
        """The defender's final loss on the patches: the score a query returns."""
        return target.final_loss(patches)

    def finish(self, target: AttackTarget, patches: torch.Tensor, history: list[float]) -> Optimised:
        """The final score (one more query) and the record of a search that used its whole budget."""
        final = self.objective(target, patches)
        return Optimised(patches, final, [*history, final.mean().item()], self.iterations,
                         self.iterations * self.per_iteration + 1)

    def probe(self, target: AttackTarget, probes: torch.Tensor) -> torch.Tensor:
        """S x B scores of S probe patches per scene (S x B x 3 x h x w), S queries per scene."""
        scores = []
        for chunk in probes.split(self.query_batch):
            scenes = [scene for _ in range(len(chunk)) for scene in target.scenes]
            repeated = AttackTarget(target.defense, scenes, torch.cat([target.labels] * len(chunk)),
                                    np.tile(target.initial_states, (len(chunk), 1)), target.mask,
                                    target.generator)
            scores.append(self.objective(repeated, chunk.flatten(0, 1)).view(len(chunk), -1))
        return torch.cat(scores)
