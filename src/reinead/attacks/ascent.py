"""The loop most attacks share: sign-gradient ascent on the patch textures, with momentum.

Each step moves the patches by alpha along the sign of the (momentum-averaged, L1-normalised)
gradient of the objective, clips them to [0, 1] and leaves the texels outside the shape's
mask untouched (Goodfellow et al. 2015; Madry et al. 2018; Dong et al. 2018). The attacks
that use it differ only in their objective, that is in what they query. Each scene keeps the
best patch of its climb (`keep_best`), as AutoAttack's APGD does: the objectives that sample
views or trajectories are noisy, and their last iterate is often not their strongest.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import NamedTuple, TypeVar

import numpy as np
import torch
from torch.utils.checkpoint import checkpoint

from reinead.attacks.base import Attack, AttackTarget, Optimised
from reinead.errors import ConfigError
from reinead.models.backbone import Backbone
from reinead.progress import progress
from reinead.rollout import uniform_actions

Objective = Callable[[torch.Tensor], torch.Tensor]
T = TypeVar("T")


LEVELLED = 0.01
"""A climb has levelled off when the moving mean of its objective gained less than this share of
its whole rise over the last tenth of its iterations (`tail_gain`)."""


class Climb(NamedTuple):
    """What `sign_gradient_ascent` returns: each scene's best patch of the climb and its objective,
    the mean objective before every step and after the last, the last iterate, and whether the
    climb stopped at its cap before levelling off (`tail_gain` at the end: `final_gain`)."""

    best: torch.Tensor
    best_value: torch.Tensor
    history: list[float]
    last: torch.Tensor
    capped: bool
    final_gain: float

    @property
    def iterations(self) -> int:
        return len(self.history) - 1


def tail_gain(history: Sequence[float]) -> float:
    """How much a climb still gains: the rise of the objective's moving mean (a window of a tenth of
    the iterations) over the last tenth, as a share of the rise from the start to that last mean;
    0 when there was no rise at all (nothing left to follow). Means, not single values, because
    objectives that sample views or trajectories are noisy."""
    values = np.asarray(history, dtype=float)
    window = max(1, (len(values) - 1) // 10)
    if len(values) < 2 * window + 1:
        return 1.0  # too short to judge: still climbing
    last, before = values[-window:].mean(), values[-2 * window:-window].mean()
    rise = last - values[0]
    return float((last - before) / rise) if rise > 0 else 0.0


def sign_gradient_ascent(objective: Objective, patches: torch.Tensor, mask: torch.Tensor, steps: int, alpha: float,
                         momentum: float, description: str, max_steps: int = 0) -> Climb:
    """Maximise objective(patches) -> B values for `steps` steps, or, with a `max_steps` above
    `steps`, for at least `steps` and then until the climb levels off (`tail_gain` below
    `LEVELLED`) or reaches `max_steps`. Returns for each scene the best patch of the climb (the
    iterate whose objective was highest, the start included, not merely the last: with sampled
    views or trajectories the last step can undo a better one), and the last iterate (`Climb`).
    The steps show their `progress` under `description` (an attack at the paper's budget runs
    for minutes to hours)."""
    cap = max(steps, max_steps)
    patches = patches.clone()
    velocity = torch.zeros_like(patches)
    best, best_value = patches.clone(), None
    history: list[float] = []
    for step in progress(range(cap), description):
        if step >= steps and tail_gain(history) < LEVELLED:
            break
        patches.requires_grad_(True)
        value = objective(patches)
        history.append(value.mean().item())
        best, best_value = keep_best(best, best_value, patches.detach(), value.detach())
        (gradient,) = torch.autograd.grad(value.sum(), patches)
        scale = gradient.abs().mean(dim=(1, 2, 3), keepdim=True).clamp_min(1e-12)
        velocity = momentum * velocity + gradient / scale
        with torch.no_grad():
            stepped = (patches + alpha * velocity.sign()).clamp(0.0, 1.0)
            patches = torch.where(mask.bool(), stepped, patches)
    with torch.no_grad():
        final = objective(patches)
    best, best_value = keep_best(best, best_value, patches, final)
    history.append(final.mean().item())
    gain = tail_gain(history)
    return Climb(best, best_value, history, patches, cap > steps and len(history) - 1 == cap and gain >= LEVELLED, gain)


def keep_best(best: torch.Tensor, best_value: torch.Tensor | None, patches: torch.Tensor, value: torch.Tensor
              ) -> tuple[torch.Tensor, torch.Tensor]:
    """The B patches and values with each scene's better of the kept one and the new one."""
    if best_value is None:
        return patches.clone(), value.clone()
    better = value > best_value
    return torch.where(better.view(-1, 1, 1, 1), patches, best), torch.where(better, value, best_value)


def adam_ascent(objective: Callable[[], torch.Tensor], groups: list[dict], steps: int, description: str
                ) -> list[float]:
    """Maximise objective() -> B values over the parameters of Adam's `groups` (each with its
    learning rate) for `steps` steps, shown as `progress` under `description`; returns the mean
    objective before every step. The attacks that search a parametrised space of patches (a
    generator's latent, a camouflage) share it."""
    optimizer = torch.optim.Adam(groups)
    history = []
    for _ in progress(range(steps), description):
        value = objective()
        history.append(value.mean().item())
        optimizer.zero_grad()
        (-value.sum()).backward()
        optimizer.step()
    return history


class SignGradientAttack(Attack):
    """Parameters and `optimise` of the attacks that climb their objective by `sign_gradient_ascent`.

    Attributes (dataclass fields of the subclasses): steps N, step size alpha, momentum mu,
    and samples M, the views or trajectories each evaluation of the objective averages.
    """

    steps: int
    alpha: float
    momentum: float
    samples: int

    def __post_init__(self) -> None:
        if self.steps < 1:
            raise ConfigError(f"steps must be at least 1, got {self.steps}")
        if not 0.0 < self.alpha <= 1.0:
            raise ConfigError(f"alpha must lie in (0, 1], got {self.alpha}")
        if self.samples < 1:
            raise ConfigError(f"samples must be at least 1, got {self.samples}")
        if self.momentum < 0.0:
            raise ConfigError(f"momentum must not be negative, got {self.momentum}")

    def optimise(self, target, patches):
        climb = sign_gradient_ascent(lambda p: self.objective(target, p), patches, target.mask, self.steps,
                                     self.alpha, self.momentum, f"{self.name} steps")
        return Optimised(climb.best, climb.best_value, climb.history, self.steps, (self.steps + 1) * self.samples)


def backbone_loss(target: AttackTarget, patches: torch.Tensor, states: np.ndarray,
                  backbone: Backbone | None = None) -> torch.Tensor:
    """B task losses of a backbone (the defender's own unless another is given) on one view per scene."""
    backbone = target.defense.backbone if backbone is None else backbone
    outputs = backbone(target.defense.world.render(target.scenes, states, patches).image)
    return target.defense.task.attack_loss(outputs, target.labels)


VIEWS_IN_MEMORY = 4096
"""The most views whose graphs an expectation keeps for its backward pass, about 1 MiB each at
64 x 64, mostly the backbone's activations. The paper's EoT (M = 128 views) on 72 scenes kept
9.0 GiB and took 42 s a step; recomputed, 0.36 GiB and 37 s (on 180 scenes it would have outgrown
this machine's 24 GiB). At the demo's 4 views of 72 scenes recomputing took 1.9 times as long, so
below the budget it is not done: the demo's, quick's and standard's budgets stay under it
(docs/results.md, cost)."""


def expectation(draws: Sequence[T], value: Callable[[T], torch.Tensor], views_per_draw: int) -> torch.Tensor:
    """The mean of value(draw) -> B over the draws (views, image transformations, trajectories),
    each draw rendering `views_per_draw` views.

    Where a gradient is wanted through more than `VIEWS_IN_MEMORY` views, each draw's renders and
    networks keep no activations and run again in the backward pass (Chen et al. 2016), so memory
    holds one draw's graph instead of M. The draws are made before, so the recomputation sees the
    same ones."""
    if len(draws) * views_per_draw <= VIEWS_IN_MEMORY or not torch.is_grad_enabled():
        return torch.stack([value(draw) for draw in draws]).mean(0)
    return torch.stack([checkpoint(value, draw, use_reentrant=False) for draw in draws]).mean(0)


def over_views(target: AttackTarget, samples: int, value: Callable[[np.ndarray], torch.Tensor]) -> torch.Tensor:
    """The mean of value(states) -> B over `samples` draws of views (`AttackTarget.views`)."""
    return expectation(target.views(samples), value, len(target.scenes))


def over_trajectories(target: AttackTarget, samples: int, value: Callable[[torch.Tensor], torch.Tensor]
                      ) -> torch.Tensor:
    """The mean of value(actions) -> B over `samples` draws of H x B x 2 actions uniform over the
    action bounds: the uniform superset policy of appendix C.3."""
    defense, scenes = target.defense, len(target.scenes)
    draws = [uniform_actions(target.generator, defense.horizon, scenes, defense.dynamics) for _ in range(samples)]
    return expectation(draws, value, scenes * (defense.horizon + 1))
