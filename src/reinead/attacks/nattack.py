"""NAttack, a natural-evolution-strategies attack (Li et al. 2019; the paper's appendix D.3).

Threat model: black box, scores only (`reinead.attacks.query`). The attack keeps a Gaussian
N(mu, sigma^2) over the patch in tanh space, patch = (tanh(mu + sigma eps) + 1) / 2; each
iteration scores S samples (S queries), standardises the scores and moves mu along
alpha / (S sigma) * sum_i z_i eps_i (paper: 10,000 queries, S = 100, alpha = 0.1).
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

from reinead.attacks.base import register
from reinead.attacks.query import QueryAttack
from reinead.errors import ConfigError
from reinead.progress import progress


def to_patch(mu: torch.Tensor) -> torch.Tensor:
    return (torch.tanh(mu) + 1) / 2


@register
@dataclass
class NAttack(QueryAttack):
    """Search over a distribution of patches, updated from standardised scores."""

    name = "nattack"
    threat = "query"
    alpha: float = 0.1
    sigma: float = 0.1

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.samples < 2:
            raise ConfigError(f"nattack standardises its scores over samples: it needs at least 2, got {self.samples}")

    def optimise(self, target, patches):
        mask = target.mask.bool()
        mu = torch.atanh((2 * patches - 1).clamp(-1 + 1e-6, 1 - 1e-6))
        history = []
        for _ in progress(range(self.iterations), f"{self.name} iterations"):
            noise = torch.randn(self.samples, *patches.shape, generator=target.generator)
            scores = self.probe(target, torch.where(mask, to_patch(mu + self.sigma * noise), patches))
            history.append(scores.mean().item())
            z = (scores - scores.mean(0)) / scores.std(0).clamp_min(1e-8)
            mu = mu + self.alpha / (self.samples * self.sigma) * (z[..., None, None, None] * noise).sum(0)
        patches = torch.where(mask, to_patch(mu), patches)
        return self.finish(target, patches, history)
