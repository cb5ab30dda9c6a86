"""Clean accuracy and attack success rate of every defender under every attack.

Definitions (paper section 4): clean accuracy is the share of test scenes a defender gets
right without a patch; the attack success rate (ASR) is the share of the scenes it gets
right clean that it gets wrong with the attack's patch. Attacks on the backbone (MIM, EoT:
adversary-agnostic, as in the paper) make one patch per scene that every defender then
faces; adaptive attacks (USP) are run against each defender in its own right.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np
import torch

from reinead.attacks import AttackTarget, create_attack
from reinead.defenses.base import Defense
from reinead.world.world import World

ADAPTIVE = ("usp",)


@dataclass
class DefenderResult:
    """One defender's figures: clean accuracy, accuracy per step, ASR per attack."""

    clean_accuracy: float
    clean_accuracy_per_step: list[float]
    asr: dict[str, float] = field(default_factory=dict)
    attacked_accuracy_per_step: dict[str, list[float]] = field(default_factory=dict)
    attack_objective: dict[str, list[float]] = field(default_factory=dict)


@dataclass(frozen=True)
class HeldOutScenes:
    """The held-out scenes of an evaluation, their labels and fixed first views."""

    clean: list
    patched: list
    labels: torch.Tensor
    initial_states: np.ndarray


def held_out_scenes(world: World, dynamics, seed: int, limit: int | None = None) -> HeldOutScenes:
    count = world.num_scenes("test") if limit is None else min(limit, world.num_scenes("test"))
    indices = range(count)
    return HeldOutScenes([world.scene("test", i, patched=False) for i in indices],
                         [world.scene("test", i) for i in indices],
                   torch.from_numpy(world.library.labels("test")[:count]),
                   dynamics.initial_states(np.random.default_rng(seed), count))


def correct_per_step(defense: Defense, scenes: Sequence, patches: torch.Tensor | None, data: HeldOutScenes,
                     seed: int) -> torch.Tensor:
    """(horizon + 1) x B booleans: right after each step."""
    with torch.no_grad():
        outputs = defense.predict(scenes, patches, data.initial_states, torch.Generator().manual_seed(seed))
    return torch.stack([defense.task.correct(step, data.labels) for step in outputs])


def attack_success_rate(clean_correct: torch.Tensor, attacked_correct: torch.Tensor) -> float:
    """Share of clean-correct scenes the attack turns wrong (0 when none is clean-correct)."""
    base = int(clean_correct.sum())
    return float((clean_correct & ~attacked_correct).sum()) / base if base else 0.0


def evaluate(world: World, defenses: Sequence[Defense], attacks: dict[str, dict], data: HeldOutScenes,
             seed: int = 0, log: Callable[[str], None] = print) -> dict[str, DefenderResult]:
    """Every defender clean and under every attack; `attacks` maps registry names to parameters."""
    results, clean = {}, {}
    for defense in defenses:
        steps = correct_per_step(defense, data.clean, None, data, seed)
        clean[defense.name] = steps[-1]
        results[defense.name] = DefenderResult(float(steps[-1].float().mean()), steps.float().mean(1).tolist())
    mask = world.patch_mask()
    for name, params in attacks.items():
        attack = create_attack(name, **params)
        shared = None
        for defense in defenses:
            if shared is None or name in ADAPTIVE:
                target = AttackTarget(defense, data.patched, data.labels, data.initial_states, mask,
                                      torch.Generator().manual_seed(seed + 1))
                result = attack.run(target, world.config.patch_texture_size)
                curve = result.history
                tail = curve[-1] - curve[-1 - max(1, len(curve) // 10)]
                log(f"  {name} against {'the backbone' if name not in ADAPTIVE else defense.name}: "
                    f"{result.cost.iterations} iterations, {result.cost.seconds:.0f} s, mean objective "
                    f"{curve[0]:.2f} -> {curve[-1]:.2f} (last 10 % of iterations: {tail:+.3f})")
                shared = result.patches
            steps = correct_per_step(defense, data.patched, shared, data, seed)
            entry = results[defense.name]
            entry.asr[name] = attack_success_rate(clean[defense.name], steps[-1])
            entry.attacked_accuracy_per_step[name] = steps.float().mean(1).tolist()
            entry.attack_objective[name] = curve
    return results
