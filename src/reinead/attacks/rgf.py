"""RGF, random gradient-free optimisation (Ghadimi and Lan 2013; the paper's appendix D.3).

Threat model: black box, scores only (`reinead.attacks.query`). Each iteration estimates the
gradient of the defender's loss from S random Gaussian directions u_i on the patch's texels,
g = mean_i (L(p + sigma u_i) - L(p)) / sigma * u_i (S + 1 queries), and takes a sign step of
size alpha inside [0, 1] and the mask (paper: 10,000 queries, S = 100, alpha = 0.05). Each
scene keeps the patch with the best score it queried, which need not be the last.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

from reinead.attacks.ascent import keep_best
from reinead.attacks.base import register
from reinead.attacks.query import QueryAttack
from reinead.progress import progress


@register
@dataclass
class RGF(QueryAttack):
    """Finite differences along random directions, then a sign step."""

    name = "rgf"
    threat = "query"
    alpha: float = 0.05

    @property
    def per_iteration(self) -> int:
        return self.samples + 1

    def optimise(self, target, patches):
        mask = target.mask.bool()
        history = []
        best, best_value = patches, None
        for _ in progress(range(self.iterations), f"{self.name} iterations"):
            score = self.objective(target, patches)
            history.append(score.mean().item())
            best, best_value = keep_best(best, best_value, patches, score)
            directions = torch.randn(self.samples, *patches.shape, generator=target.generator) * mask
            probes = (patches + self.sigma * directions).clamp(0.0, 1.0)
            change = (self.probe(target, probes) - score) / self.sigma
            gradient = (change[..., None, None, None] * directions).mean(0)
            patches = torch.where(mask, (patches + self.alpha * gradient.sign()).clamp(0.0, 1.0), patches)
        done = self.finish(target, patches, history)
        patches, value = keep_best(best, best_value, done.patches, done.objective)  # each scene's best query
        return done._replace(patches=patches, objective=value)
