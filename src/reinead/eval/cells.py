"""One cell of the evaluation: a defender's episodes on the held-out scenes, clean or under one
attack's patches, judged on every seed of its randomness (`judge`); the target an attack is
given (`attack_target`) and the line that says how far it climbed (`convergence`).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import asdict, dataclass, field
from typing import NamedTuple

import torch

from reinead.attacks import AttackResult, AttackTarget
from reinead.defenses.base import Defense
from reinead.eval.scenes import HeldOutScenes

CLEAN = "clean"


class Judgement(NamedTuple):
    """A defender's episodes on the held-out scenes, on the CPU.

    Attributes:
        correct: (horizon + 1) x B booleans, right after each step.
        answers: B x K final outputs.
        states: (horizon + 1) x B x 2 camera states it visited, in degrees.
        actions: horizon x B x 2 actions it took, in degrees.
    """

    correct: torch.Tensor
    answers: torch.Tensor
    states: torch.Tensor
    actions: torch.Tensor


def correct_per_step(defense: Defense, scenes: Sequence, patches: torch.Tensor | None, data: HeldOutScenes,
                     seed: int) -> Judgement:
    """The defender's answers after each step, and where it went, on the scenes."""
    with torch.no_grad():
        response = defense.respond(scenes, patches, data.initial_states, torch.Generator().manual_seed(seed))
    correct = torch.stack([defense.task.correct(step, data.targets_for(defense)) for step in response.outputs])
    return Judgement(correct.cpu(), response.outputs[-1].cpu(), response.states.cpu(), response.actions.cpu())


def attack_target(defense: Defense, data: HeldOutScenes, seed: int) -> AttackTarget:
    """The held-out patched scenes as an attack's target, with the attack's own random source."""
    return AttackTarget(defense, data.patched, data.targets_for(defense), data.initial_states, data.mask,
                        torch.Generator().manual_seed(seed))


def convergence(name: str, against: str, result: AttackResult) -> str:
    """One line on how far an attack climbed and whether it was still climbing at the end."""
    curve = result.history
    tail = curve[-1] - curve[-1 - max(1, len(curve) // 10)]
    return (f"  {name} against {against}: {result.cost.iterations} iterations, {result.cost.queries} queries, "
            f"{result.cost.seconds:.0f} s, mean objective {curve[0]:.2f} -> {curve[-1]:.2f} "
            f"(last 10 % of iterations: {tail:+.3f})")


@dataclass(frozen=True)
class Cell:
    """One defender clean or under one attack.

    Attributes:
        defense, attack: the names (attack "clean" for no patch).
        correct: per seed, B booleans: the final answer is right.
        accuracy_per_step: per seed, the accuracy after each step.
        objective: the attack's mean objective along its iterations (empty when clean).
        cost: the attack's cost record (empty when clean).
        answers: per seed, the B x K final outputs (what a detection AP is computed from).
        mean_abs_action: per seed, the mean |d_yaw|, |d_pitch| of each step's action (H x 2).
        states: per seed, the (H + 1) x B x 2 camera states visited (where the policy goes).
    """

    defense: str
    attack: str
    correct: list[list[bool]]
    accuracy_per_step: list[list[float]]
    objective: list[float]
    cost: dict
    answers: list = field(default_factory=list)
    mean_abs_action: list = field(default_factory=list)
    states: list = field(default_factory=list)


def judge(defense: Defense, data: HeldOutScenes, patches: torch.Tensor | None, seeds: Sequence[int],
          attack: str, result: AttackResult | None = None) -> Cell:
    """The defender's answers on the scenes (patched when `patches` is given) for every seed."""
    scenes = data.clean if patches is None else data.patched
    runs = [correct_per_step(defense, scenes, patches, data, seed) for seed in seeds]
    return Cell(defense.name, attack, [r.correct[-1].tolist() for r in runs],
                [r.correct.float().mean(1).tolist() for r in runs],
                [] if result is None else result.history, {} if result is None else asdict(result.cost),
                [r.answers.tolist() for r in runs], [r.actions.abs().mean(1).tolist() for r in runs],
                [r.states.round(decimals=2).tolist() for r in runs])
