"""Sign-gradient patch attacks: FGSM, PGD, MIM, EoT and the adaptive USP, one loop for all.

Each attack maximises an objective of the patch textures by steps of size alpha along the
sign of the (momentum-averaged) gradient, clipped to [0, 1] and kept inside the shape's
texel mask. They differ only in the objective, that is in what they query:

- FGSM / PGD / MIM (Goodfellow et al. 2015; Madry et al. 2018; Dong et al. 2018): white box
  on the backbone, in the single first view s_0; MIM adds momentum mu = 1.
- EoT (Athalye et al. 2018; MeshAdv-style, appendix D.3): white box on the backbone, the
  expectation over M views drawn uniformly from the feasible region at every step.
- USP (appendix C.3, the uniform superset policy): adaptive, white box on the whole
  defender: the expectation of the loss of its final prediction over M trajectories whose
  actions are uniform over the action bounds, backpropagated through the perception model
  (renderer, backbone, transformer) from the evaluation's first views.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from reinead.attacks.base import Attack, AttackTarget, Optimised, register
from reinead.errors import ConfigError
from reinead.rollout import uniform_actions


def _check(steps: int, alpha: float, samples: int, momentum: float) -> None:
    if steps < 1:
        raise ConfigError(f"steps must be at least 1, got {steps}")
    if not 0.0 < alpha <= 1.0:
        raise ConfigError(f"alpha must lie in (0, 1], got {alpha}")
    if samples < 1:
        raise ConfigError(f"samples must be at least 1, got {samples}")
    if momentum < 0.0:
        raise ConfigError(f"momentum must not be negative, got {momentum}")


def sign_gradient_ascent(objective, patches: torch.Tensor, mask: torch.Tensor, steps: int, alpha: float,
                         momentum: float) -> tuple[torch.Tensor, torch.Tensor, list[float]]:
    """Maximise objective(patches) -> B values; returns the patches, their last objective and the
    mean objective before every step and after the last."""
    patches = patches.clone()
    velocity = torch.zeros_like(patches)
    history = []
    for _ in range(steps):
        patches.requires_grad_(True)
        value = objective(patches)
        history.append(value.mean().item())
        (gradient,) = torch.autograd.grad(value.sum(), patches)
        scale = gradient.abs().mean(dim=(1, 2, 3), keepdim=True).clamp_min(1e-12)
        velocity = momentum * velocity + gradient / scale
        with torch.no_grad():
            stepped = (patches + alpha * velocity.sign()).clamp(0.0, 1.0)
            patches = torch.where(mask.bool(), stepped, patches)
    with torch.no_grad():
        final = objective(patches)
    return patches, final, [*history, final.mean().item()]


class SignGradientAttack(Attack):
    """Shared parameters and loop; subclasses say what one evaluation of the objective is."""

    steps: int
    alpha: float
    momentum: float
    samples: int

    def __post_init__(self) -> None:
        _check(self.steps, self.alpha, self.samples, self.momentum)

    def objective(self, target: AttackTarget, patches: torch.Tensor) -> torch.Tensor:
        raise NotImplementedError

    def optimise(self, target, patches):
        patches, value, history = sign_gradient_ascent(lambda p: self.objective(target, p), patches, target.mask,
                                                       self.steps, self.alpha, self.momentum)
        return Optimised(patches, value, history, self.steps, (self.steps + 1) * self.samples * len(target.scenes))


def backbone_loss(target: AttackTarget, patches: torch.Tensor, states: np.ndarray) -> torch.Tensor:
    defense = target.defense
    outputs = defense.backbone(defense.world.render(target.scenes, states, patches).image)
    return defense.task.attack_loss(outputs, target.labels)


@register
@dataclass
class PGD(SignGradientAttack):
    """PGD on the backbone in the first view (white box; the patch is unbounded in [0, 1])."""

    name = "pgd"
    steps: int = 30
    alpha: float = 8 / 255
    momentum: float = 0.0
    samples: int = 1

    def objective(self, target, patches):
        return backbone_loss(target, patches, target.initial_states)


@register
@dataclass
class FGSM(PGD):
    """FGSM: one step of size alpha from the random start (OAPA's ablation)."""

    name = "fgsm"
    steps: int = 1
    alpha: float = 1.0


@register
@dataclass
class MIM(PGD):
    """MIM: PGD with momentum mu = 1 (paper: N = 100, alpha = 8 / 255)."""

    name = "mim"
    steps: int = 100
    momentum: float = 1.0


@register
@dataclass
class EoT(SignGradientAttack):
    """EoT over views: M states uniform over the feasible region at every step (white box)."""

    name = "eot"
    steps: int = 100
    alpha: float = 8 / 255
    momentum: float = 1.0
    samples: int = 8

    def objective(self, target, patches):
        rng = np.random.default_rng(int(torch.randint(2**31, (1,), generator=target.generator)))
        dynamics = target.defense.dynamics
        return torch.stack([backbone_loss(target, patches, dynamics.sample_states(rng, len(target.scenes)))
                            for _ in range(self.samples)]).mean(0)


@register
@dataclass
class USP(SignGradientAttack):
    """The uniform superset policy (adaptive): the defender's final loss over random trajectories."""

    name = "usp"
    steps: int = 100
    alpha: float = 8 / 255
    momentum: float = 1.0
    samples: int = 2

    def objective(self, target, patches):
        defense = target.defense
        losses = []
        for _ in range(self.samples):
            actions = uniform_actions(target.generator, defense.horizon, len(target.scenes), defense.dynamics)
            outputs = defense.predict(target.scenes, patches, target.initial_states, target.generator, actions)
            losses.append(defense.task.attack_loss(outputs[-1], target.labels))
        return torch.stack(losses).mean(0)
