"""The evaluation protocol's climb of an adaptive attack on a defender that may draw at random.

A randomised defender is only as robust as the strongest attack that takes the expectation over
its randomness (Athalye, Carlini and Wagner 2018, "obfuscated gradients"; AutoAttack's rules), so
an adaptive attack here:

- averages its objective at every iteration over K draws of the defender's own randomness (its
  coin, its policy's noise, its random moves: `samples`; one where the defender draws nothing);
- climbs for at least `steps` iterations (the paper's N = 100) and on until the climb levels off
  (`ascent.tail_gain` below 1 %) or reaches `max_steps`;
- restarts `restarts` times: the first climb from the start it is given (the grid's warm start),
  the others from uniform noise of the "restarts" stream;
- chooses each scene's patch among every climb's best and last iterates on `selection_draws`
  fixed draws of the "selection" stream, the same for every candidate, so that a patch that works
  across draws wins over one that met a lucky draw during its climb.

Its draws come from the target's streams (`reinead.streams`), never from the judge's.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, replace

import torch

from reinead.attacks.ascent import SignGradientAttack, keep_best, sign_gradient_ascent
from reinead.attacks.base import AttackTarget, Optimised
from reinead.errors import ConfigError


@dataclass
class AdaptiveClimb(SignGradientAttack):
    """`SignGradientAttack` under the evaluation protocol (the module's docstring).

    Attributes:
        steps: the least number of iterations of a climb (the paper: 100).
        samples: the draws each evaluation of the objective averages (K for the defender's own
            randomness, M trajectories for the uniform superset policy).
        max_steps: a climb's cap; at or below `steps`, every climb runs exactly `steps`.
        restarts: climbs per attack, the first from the given start.
        selection_draws: the fixed draws each scene's patch is chosen on (0: each climb's best by
            its own objective, as a fixed-length attack keeps it).
        temperature: the softmax temperature of a defender that averages probabilities over its
            views, during the climbs (`Defense.softened`; the selection and the judge take 1): the
            views the backbone is sure of saturate the softmax, whose gradient p (1 - p) vanishes
            there (Carlini and Wagner 2017), so a softened one lets the climb see the views it has
            not turned yet. 1: as the defender is.
        batch_draws: render the defender's K draws as one batch of K x B episodes instead of K
            batches in turn (the same distribution, other draws). Off by default: on 2 CPU cores
            it is no faster (the renders' cost is their work, not their number; docs/results.md,
            cost); a device whose width K batches fill is where it pays.
    """

    steps: int = 100
    alpha: float = 8 / 255
    momentum: float = 1.0
    samples: int = 16
    max_steps: int = 1000
    restarts: int = 3
    selection_draws: int = 32
    temperature: float = 1.0
    batch_draws: bool = False

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.restarts < 1:
            raise ConfigError(f"restarts must be at least 1, got {self.restarts}")
        if self.temperature <= 0:
            raise ConfigError(f"temperature must be positive, got {self.temperature}")
        if self.selection_draws < 0 or self.max_steps < 0:
            raise ConfigError(f"selection_draws and max_steps must not be negative, got {self.selection_draws}, "
                              f"{self.max_steps}")

    def draws(self, target: AttackTarget) -> int:
        """How many random draws one evaluation of the objective averages (0: it draws nothing, its
        value is a function of the patches). The defender's own: K where it is stochastic."""
        return self.samples if target.defense.stochastic else 0

    def over_draws(self, target: AttackTarget, patches: torch.Tensor,
                   episode: Callable[[AttackTarget, torch.Tensor], torch.Tensor]) -> torch.Tensor:
        """The mean of `episode(target, patches)` (B values, one episode of the defender) over
        `draws(target)` episodes, one where the defender draws nothing: the expectation over its own
        randomness; with `batch_draws`, one episode of the stacked target (`AttackTarget.stacked`)."""
        draws = max(1, self.draws(target))
        if self.batch_draws and draws > 1:
            return episode(target.stacked(draws), patches.repeat(draws, 1, 1, 1)).view(draws, -1).mean(0)
        return torch.stack([episode(target, patches) for _ in range(draws)]).mean(0)

    def optimise(self, target, patches):
        noise = target.stream("restarts")
        climbs = []
        with target.defense.softened(self.temperature):
            for restart in range(self.restarts):
                start = patches if restart == 0 else torch.rand(patches.shape, generator=noise).to(patches.device)
                climbs.append(sign_gradient_ascent(lambda p: self.objective(target, p), start, target.mask,
                                                   self.steps, self.alpha, self.momentum, f"{self.name} steps",
                                                   self.max_steps))
        candidates = [patch for climb in climbs for patch in (climb.best, climb.last)]
        chosen, value = self.select(target, candidates) if self.selection_draws else self._best_of(climbs)
        iterations = sum(climb.iterations for climb in climbs)
        draws = max(1, self.draws(target))
        queries = (iterations + len(climbs)) * draws + len(candidates) * self._selection_calls(target) * draws
        return Optimised(chosen, value, climbs[0].history, iterations, queries, len(climbs),
                         any(climb.capped for climb in climbs), max(climb.final_gain for climb in climbs))

    @staticmethod
    def _best_of(climbs) -> tuple[torch.Tensor, torch.Tensor]:
        best, value = None, None
        for climb in climbs:
            best, value = (climb.best, climb.best_value) if best is None else \
                keep_best(best, value, climb.best, climb.best_value)
        return best, value

    def _selection_calls(self, target: AttackTarget) -> int:
        """Evaluations of the objective that cover `selection_draws` draws (one if it draws nothing)."""
        draws = self.draws(target)
        return 0 if not self.selection_draws else 1 if draws == 0 else math.ceil(self.selection_draws / draws)

    def selection_value(self, target: AttackTarget, patches: torch.Tensor) -> torch.Tensor:
        """B values of the objective on the selection stream's fixed draws (the same for every call)."""
        fixed = replace(target, generator=target.stream("selection"))
        with torch.no_grad():
            return torch.stack([self.objective(fixed, patches) for _ in range(self._selection_calls(target))]).mean(0)

    def select(self, target: AttackTarget, candidates: list[torch.Tensor]) -> tuple[torch.Tensor, torch.Tensor]:
        """Each scene's candidate whose objective is highest on the fixed selection draws, and that value."""
        values = torch.stack([self.selection_value(target, candidate).cpu() for candidate in candidates])
        best = values.argmax(0)
        scenes = torch.arange(values.shape[1])
        stacked = torch.stack(candidates)
        return stacked[best.to(stacked.device), scenes.to(stacked.device)], values[best, scenes]
