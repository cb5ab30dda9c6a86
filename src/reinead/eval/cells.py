"""One cell of the evaluation: a defender's episodes on the held-out scenes, clean or under one
attack's patches, judged on every seed of its randomness (`judge`); the target an attack is
given (`attack_target`) and the line that says how far it climbed (`convergence`).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import asdict, dataclass, field
from typing import NamedTuple

import torch

from reinead import streams
from reinead.attacks import AttackResult, AttackTarget
from reinead.defenses.base import Defense
from reinead.eval.scenes import HeldOutScenes

CLEAN = "clean"
JUDGE_DRAWS = 10
"""Judge draws of a stochastic defender's randomness, by default: the protocol's least (docs/protocol.md)."""
BITS = ("correct", "view_average")
"""A cell's fields of per-draw booleans, which cells.jsonl stores as strings of 0 and 1."""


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
                     seed: int, draw: int = 0) -> Judgement:
    """The defender's answers after each step, and where it went, on the scenes, on judge draw
    `draw` of the run's `seed` (the "judge" stream, `reinead.streams`, which no attack sees)."""
    with torch.no_grad():
        response = defense.respond(scenes, patches, data.initial_states, streams.generator(seed, "judge", draw))
    correct = torch.stack([defense.task.correct(step, data.targets_for(defense)) for step in response.outputs])
    return Judgement(correct.cpu(), response.outputs[-1].cpu(), response.states.cpu(), response.actions.cpu())


def view_average_correct(defense: Defense, scenes: Sequence, states: torch.Tensor, targets: torch.Tensor
                         ) -> torch.Tensor:
    """B booleans: the frozen backbone's softmax averaged over the clean views at `states`
    ((H + 1) x B x 2, those a defender saw) is right. What its fused answer is read against: a
    fusion that keeps what its views offer is right at least as often."""
    with torch.no_grad():
        views = torch.stack([defense.backbone(defense.world.render(scenes, step.double().numpy()).image)
                             for step in states])
    return defense.task.correct(defense.task.fuse(views), targets).cpu()


def attack_target(defense: Defense, data: HeldOutScenes, seed: int) -> AttackTarget:
    """The held-out patched scenes as an attack's target, with the attack's own random streams of the
    run's `seed` (`reinead.streams`: "attack", and "restarts" and "selection" through `AttackTarget.stream`)."""
    return AttackTarget(defense, data.patched, data.targets_for(defense), data.initial_states, data.mask,
                        streams.generator(seed, "attack"), seed)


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
        correct: per judge draw ("seed"), B booleans: the final answer is right (in cells.jsonl a
            string of 0 and 1, a scene a character: `cell_record`).
        accuracy_per_step: per seed, the accuracy after each step.
        objective: the attack's mean objective along its iterations (empty when clean).
        cost: the attack's cost record (empty when clean).
        answers: per seed, the B x K final outputs, kept for a task scored on them
            (`Task.scored_on_answers`: a detection AP); empty otherwise.
        mean_abs_action: per seed, the mean |d_yaw|, |d_pitch| of each step's action (H x 2).
        states: the (H + 1) x B x 2 camera states visited on the first judge draw, in whole
            degrees (where the policy goes, what the visited-states figure draws), a list of one.
        same_as: the attack whose run the cell was judged from, where that is another attack that
            is provably the same on this defender (`eval.units.merge_followers`); "" otherwise.
        view_average: per judge draw, B booleans: the backbone's softmax averaged over the views
            of that draw is right (`view_average_correct`), in a clean cell of a moving
            classifier (stored as `correct` is); empty otherwise.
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
    same_as: str = ""
    view_average: list = field(default_factory=list)


def judge(defense: Defense, data: HeldOutScenes, patches: torch.Tensor | None, seed: int, draws: int,
          attack: str, result: AttackResult | None = None, same_as: str = "") -> Cell:
    """The defender's answers on the scenes (patched when `patches` is given) on `draws` judge draws
    of the run's `seed`, once for a defender that draws nothing (`Defense.stochastic`); `same_as` names the
    attack whose patches they are, when it is not `attack` itself."""
    scenes = data.clean if patches is None else data.patched
    runs = [correct_per_step(defense, scenes, patches, data, seed, draw)
            for draw in range(draws if defense.stochastic else 1)]
    averaged = patches is None and defense.horizon > 0 and defense.task.name == "classification"
    return Cell(defense.name, attack, [r.correct[-1].tolist() for r in runs],
                [r.correct.float().mean(1).tolist() for r in runs],
                [] if result is None else result.history, {} if result is None else asdict(result.cost),
                [r.answers.tolist() for r in runs] if defense.task.scored_on_answers else [],
                [r.actions.abs().mean(1).tolist() for r in runs], [runs[0].states.round().int().tolist()],
                "" if same_as == attack else same_as,
                [view_average_correct(defense, scenes, r.states, data.targets_for(defense)).tolist() for r in runs]
                if averaged else [])


def cell_record(cell: Cell) -> dict:
    """The cell as a line of cells.jsonl: each judge draw's right answers (and view averages) as a
    string of 0 and 1 (a scene a character, a sixth of a JSON list of booleans)."""
    return {**asdict(cell), **{key: [_bits(draw) for draw in getattr(cell, key)] for key in BITS}}


def cell_from_record(record: dict) -> Cell:
    """The cell of a line of cells.jsonl (`cell_record`; older lines list booleans and keep every
    draw's states and answers, which read back as they are)."""
    return Cell(**{**record, **{key: [[c == "1" for c in draw] if isinstance(draw, str) else draw
                                      for draw in record.get(key, [])] for key in BITS}})


def _bits(draw: list[bool]) -> str:
    return "".join("1" if right else "0" for right in draw)
