"""The adaptive attack on the policy sub-module (paper appendix C.3).

Threat model: white box on the whole defender. The patch tries to make the policy stand
still (a_t = pi(b_t) = 0, so the camera stays at s_0 where the patch works best) while the
prediction goes wrong. The constraint is relaxed into the objective with a Lagrangian
constant c:

    max_p  L(y_H, y) - c * mean_t ||a_t / a_max||^2

along the defender's own trajectory (the paper writes the penalty with a plus sign; it has
to be subtracted to drive the actions to zero). c is found by bisection as in Carlini and
Wagner 2017: the smallest c whose patches stop the policy (mean |a_t| / a_max below
`tolerance`) is kept, searched between `c_low` and `c_high` in `search_steps` rounds; with
no rounds, c is used as given (the paper finds c = 100).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import torch

from reinead.attacks.adaptive import AdaptiveClimb
from reinead.attacks.base import AttackTarget, Optimised, register
from reinead.defenses.base import Response
from reinead.errors import ConfigError


@register
@dataclass
class Policy(AdaptiveClimb):
    """The final loss minus c times the squared actions along the defender's own trajectory,
    averaged over K episodes of its own draws, under the evaluation protocol (`AdaptiveClimb`)."""

    name = "policy"
    threat = "adaptive"
    c: float = 100.0
    search_steps: int = 0
    c_low: float = 1.0
    c_high: float = 10_000.0
    tolerance: float = 0.1
    follow_camera: bool = False
    """Backpropagate through the camera's movement too (`Defense.respond`)."""

    def __post_init__(self) -> None:
        super().__post_init__()
        if not 0 < self.c_low < self.c_high or self.c <= 0:
            raise ConfigError(f"need 0 < c_low < c_high and c > 0, got {self.c_low}, {self.c_high}, {self.c}")
        if self.search_steps < 0 or not 0 < self.tolerance <= 1:
            raise ConfigError(f"need search_steps >= 0 and tolerance in (0, 1], got {self.search_steps}, "
                              f"{self.tolerance}")

    def _respond(self, target: AttackTarget, patches: torch.Tensor) -> Response:
        return target.defense.respond(target.scenes, patches, target.initial_states, target.generator,
                                      follow_camera=self.follow_camera)

    def _movement(self, target: AttackTarget, response: Response) -> torch.Tensor:
        """B mean squared actions over the steps, as fractions of the bound (0 without a policy)."""
        if len(response.actions) == 0:
            return torch.zeros(len(target.scenes))
        bound = torch.as_tensor(target.defense.dynamics.max_step, dtype=torch.float32)
        return (response.actions / bound.to(response.actions.device)).pow(2).sum(-1).mean(0)

    def objective(self, target, patches):
        return self.over_draws(target, patches, self.episode)

    def episode(self, target: AttackTarget, patches: torch.Tensor) -> torch.Tensor:
        """B final losses less c times the squared actions, along one episode of the defender."""
        response = self._respond(target, patches)
        loss = target.defense.task.attack_loss(response.outputs[-1], target.labels)
        return loss - self.c * self._movement(target, response).to(loss.device)

    def optimise(self, target, patches):
        if self.search_steps == 0:
            return super().optimise(target, patches)
        low, high, best, rounds = self.c_low, self.c_high, None, []
        for _ in range(self.search_steps):
            c = math.sqrt(low * high)  # bisection on a log scale: c spans decades
            found = replace(self, c=c, search_steps=0).optimise(target, patches)
            with torch.no_grad():
                response = self._respond(target, found.patches)
                loss = target.defense.task.attack_loss(response.outputs[-1], target.labels).mean().item()
                still = self._movement(target, response).sqrt().mean().item() <= self.tolerance
            rounds.append(found)
            if still:
                high = c
                if best is None or loss > best[0]:
                    best = (loss, found)
            else:
                low = c
        chosen = rounds[-1] if best is None else best[1]
        return Optimised(chosen.patches, chosen.objective, chosen.history, sum(r.iterations for r in rounds),
                         sum(r.queries for r in rounds), chosen.restarts, any(r.capped for r in rounds),
                         chosen.final_gain)
