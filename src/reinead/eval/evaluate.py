"""Clean accuracy and attack success rate of every defender under every attack.

Definitions (paper section 4): clean accuracy is the share of test scenes a defender gets
right without a patch; the attack success rate (ASR) is the share of the scenes it gets
right clean that it gets wrong with the attack's patch. Attacks on the backbone or a
surrogate (white-box and transfer: adversary-agnostic, as in the paper) make one patch per
scene that every defender then faces; query-based and adaptive attacks are run against each
defender in its own right. When more than one adaptive attack runs, `adaptive_worst` counts
a scene as broken when any of them broke it: the worst case the paper asks to report.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field

import numpy as np
import torch

from reinead.attacks import AttackResult, AttackTarget, create_attack
from reinead.defenses.base import Defense
from reinead.world.world import World

ADAPTIVE_WORST = "adaptive_worst"


@dataclass
class DefenderResult:
    """One defender's figures: clean accuracy, accuracy per step, ASR per attack, and for every
    attack its objective along the iterations and its cost."""

    clean_accuracy: float
    clean_accuracy_per_step: list[float]
    asr: dict[str, float] = field(default_factory=dict)
    attacked_accuracy_per_step: dict[str, list[float]] = field(default_factory=dict)
    attack_objective: dict[str, list[float]] = field(default_factory=dict)
    attack_cost: dict[str, dict[str, float]] = field(default_factory=dict)


@dataclass(frozen=True)
class HeldOutScenes:
    """The held-out scenes of an evaluation, their labels and fixed first views, and the texel
    mask of their patches' shape."""

    clean: list
    patched: list
    labels: torch.Tensor
    initial_states: np.ndarray
    mask: torch.Tensor


def held_out_scenes(world: World, dynamics, seed: int, limit: int | None = None, shape: str | None = None,
                    fraction: float | None = None) -> HeldOutScenes:
    """The first `limit` test scenes (all by default), patched with the given shape and size
    (the world's by default), and their first views drawn with `seed`."""
    count = world.num_scenes("test") if limit is None else min(limit, world.num_scenes("test"))
    indices = range(count)
    return HeldOutScenes([world.scene("test", i, patched=False) for i in indices],
                         [world.scene("test", i, shape=shape, fraction=fraction) for i in indices],
                         torch.from_numpy(world.library.labels("test")[:count]),
                         dynamics.initial_states(np.random.default_rng(seed), count), world.patch_mask(shape))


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


def attack_target(defense: Defense, data: HeldOutScenes, seed: int) -> AttackTarget:
    """The held-out patched scenes as an attack's target, with the attack's own random source."""
    return AttackTarget(defense, data.patched, data.labels, data.initial_states, data.mask,
                        torch.Generator().manual_seed(seed))


def convergence(name: str, against: str, result: AttackResult) -> str:
    """One line on how far an attack climbed and whether it was still climbing at the end."""
    curve = result.history
    tail = curve[-1] - curve[-1 - max(1, len(curve) // 10)]
    return (f"  {name} against {against}: {result.cost.iterations} iterations, {result.cost.queries} queries, "
            f"{result.cost.seconds:.0f} s, mean objective {curve[0]:.2f} -> {curve[-1]:.2f} "
            f"(last 10 % of iterations: {tail:+.3f})")


def evaluate(world: World, defenses: Sequence[Defense], attacks: dict[str, dict], data: HeldOutScenes,
             seed: int = 0, log: Callable[[str], None] = print) -> dict[str, DefenderResult]:
    """Every defender clean and under every attack; `attacks` maps registry names to parameters."""
    results, clean = {}, {}
    for defense in defenses:
        steps = correct_per_step(defense, data.clean, None, data, seed)
        clean[defense.name] = steps[-1]
        results[defense.name] = DefenderResult(float(steps[-1].float().mean()), steps.float().mean(1).tolist())
    broken = {defense.name: torch.zeros(len(data.labels), dtype=torch.bool) for defense in defenses}
    built = {name: create_attack(name, **params) for name, params in attacks.items()}
    for name, attack in built.items():
        result = None
        for defense in defenses:
            if result is None or attack.per_defense:
                result = attack.run(attack_target(defense, data, seed + 1), world.config.patch_texture_size)
                log(convergence(name, defense.name if attack.per_defense else f"the {attack.threat} threat", result))
            steps = correct_per_step(defense, data.patched, result.patches, data, seed)
            entry = results[defense.name]
            entry.asr[name] = attack_success_rate(clean[defense.name], steps[-1])
            entry.attacked_accuracy_per_step[name] = steps.float().mean(1).tolist()
            entry.attack_objective[name] = result.history
            entry.attack_cost[name] = asdict(result.cost)
            if attack.threat == "adaptive":
                broken[defense.name] |= clean[defense.name] & ~steps[-1]
    if sum(attack.threat == "adaptive" for attack in built.values()) > 1:
        for defense in defenses:
            results[defense.name].asr[ADAPTIVE_WORST] = attack_success_rate(clean[defense.name], ~broken[defense.name])
    return results
