"""The figures of an evaluation from its cells: clean accuracy, the ASR of every attack, the
adaptive and overall worst cases and robust accuracy, each with its 95 % Wilson interval.

Definitions (paper section 4): clean accuracy is the share of test scenes a defender gets
right without a patch; the attack success rate (ASR) is the share of the scenes it gets
right clean that it gets wrong with the attack's patch; robust accuracy the share of all test
scenes it gets right clean and under every attack of the run. When more than one adaptive
attack runs, `adaptive_worst` counts a scene as broken when any of them broke it: the worst
case the paper asks to report. When more than one attack runs, `worst_case` counts it broken
when any attack of the run broke it, whatever its threat (AutoAttack's ensemble). A
stochastic defender's figures are the mean and standard deviation over its seeds.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
import torch

from reinead.attacks import ATTACKS
from reinead.eval.cells import CLEAN, Cell
from reinead.eval.intervals import wilson_interval

ADAPTIVE_WORST = "adaptive_worst"
WORST_CASE = "worst_case"
ANY_DRAW = "_any_draw"
Cells = dict[tuple[str, str], Cell]
"""The cells of an evaluation by (defender, attack)."""


@dataclass
class DefenderResult:
    """One defender's figures: clean accuracy, accuracy per step, ASR per attack (mean over the
    seeds of a stochastic defender, with their standard deviation), and for every attack its
    objective along the iterations and its cost."""

    clean_accuracy: float
    clean_accuracy_per_step: list[float]
    clean_accuracy_std: float = 0.0
    asr: dict[str, float] = field(default_factory=dict)
    asr_std: dict[str, float] = field(default_factory=dict)
    attacked_accuracy_per_step: dict[str, list[float]] = field(default_factory=dict)
    attack_objective: dict[str, list[float]] = field(default_factory=dict)
    attack_cost: dict[str, dict[str, float]] = field(default_factory=dict)
    mean_abs_action: dict[str, list[list[float]]] = field(default_factory=dict)
    """Clean and under each attack: the mean |d_yaw|, |d_pitch| in degrees of each step's action
    (empty rows for a single view), over the scenes and seeds."""
    visited_states: dict[str, list] = field(default_factory=dict)
    """Clean and under each attack: the (H + 1) x B x 2 camera states of the first seed's
    episodes, in degrees (where the policy goes)."""
    scenes: int = 0
    """How many held-out scenes the figures count (0: not recorded)."""
    robust_accuracy: float | None = None
    """The share of the scenes right clean and under every attack of the run (None: no attack)."""
    intervals: dict[str, list[float]] = field(default_factory=dict)
    """95 % Wilson intervals [low, high] by figure: "clean_accuracy", "robust_accuracy" and each
    ASR column; for a stochastic defender, of its mean rate over the seeds on the same scenes,
    and of each worst-draw ASR (under the column's name + `ANY_DRAW`)."""
    asr_any_draw: dict[str, float] = field(default_factory=dict)
    """For a defender judged on several draws of its randomness, each column's worst-draw ASR: the
    share of the scenes it gets right clean on some draw that some draw breaks (clean-correct
    there and turned wrong), the figure that says how often one unlucky draw is enough."""
    same_as: dict[str, str] = field(default_factory=dict)
    """The columns judged from another attack's run, which is provably the same attack on this
    defender (`eval.units.merge_followers`), and that attack."""
    view_average_accuracy: float | None = None
    """A moving classifier's: how often the backbone's softmax averaged over the clean views it saw
    is right (mean over the judge draws; `eval.cells.view_average_correct`); None otherwise."""


def attack_success_rate(clean_correct: torch.Tensor, attacked_correct: torch.Tensor) -> float:
    """Share of clean-correct scenes the attack turns wrong (0 when none is clean-correct)."""
    base = int(clean_correct.sum())
    return float((clean_correct & ~attacked_correct).sum()) / base if base else 0.0


def broken(cells: Cells, name: str, attacks: Sequence[str]) -> torch.Tensor:
    """Seeds x B: the scenes the defender gets right clean and any of the attacks turns wrong
    (one attack: its ASR's numerator; all adaptive ones: the adaptive worst case's)."""
    clean = torch.tensor(cells[name, CLEAN].correct)
    fooled = torch.zeros_like(clean)
    for attack in attacks:
        fooled |= ~torch.tensor(cells[name, attack].correct)
    return clean & fooled


def summary(cells: Cells, defenses: Sequence[str], attacks: Sequence[str]) -> dict[str, DefenderResult]:
    """Every defender's figures from its cells (`adaptive_worst` with more than one adaptive attack,
    `worst_case` and robust accuracy with more than one attack, and their intervals)."""
    adaptive = [a for a in attacks if ATTACKS[a].threat == "adaptive"]
    results = {}
    for name in defenses:
        clean = torch.tensor(cells[name, CLEAN].correct)
        accuracy = clean.float().mean(1)
        entry = DefenderResult(float(accuracy.mean()), _mean(cells[name, CLEAN].accuracy_per_step),
                               _std(accuracy))
        entry.mean_abs_action[CLEAN] = _mean(cells[name, CLEAN].mean_abs_action)
        entry.visited_states[CLEAN] = cells[name, CLEAN].states[:1]
        entry.scenes = clean.shape[1]
        if cells[name, CLEAN].view_average:
            entry.view_average_accuracy = float(torch.tensor(cells[name, CLEAN].view_average).float().mean())
        entry.intervals[CLEAN + "_accuracy"] = wilson_interval(float(clean.sum(1).float().mean()), clean.shape[1])
        for attack in attacks:
            cell = cells[name, attack]
            _rate(entry, attack, clean, broken(cells, name, [attack]))
            entry.attacked_accuracy_per_step[attack] = _mean(cell.accuracy_per_step)
            entry.attack_objective[attack], entry.attack_cost[attack] = cell.objective, cell.cost
            entry.mean_abs_action[attack] = _mean(cell.mean_abs_action)
            entry.visited_states[attack] = cell.states[:1]
            if cell.same_as:
                entry.same_as[attack] = cell.same_as
        if len(adaptive) > 1:
            _rate(entry, ADAPTIVE_WORST, clean, broken(cells, name, adaptive))
        if len(attacks) > 1:
            _rate(entry, WORST_CASE, clean, broken(cells, name, attacks))
        if attacks:
            robust = (clean & ~broken(cells, name, attacks)).sum(1).float()
            entry.robust_accuracy = float(robust.mean()) / clean.shape[1]
            entry.intervals["robust_accuracy"] = wilson_interval(float(robust.mean()), clean.shape[1])
        results[name] = entry
    return results



def _rate(entry: DefenderResult, column: str, clean: torch.Tensor, broken: torch.Tensor) -> None:
    """The column's ASR in the entry from the seeds x B clean-correct and broken scenes: the mean
    and std over the seeds, and the Wilson interval of the mean counts."""
    rates = torch.tensor([attack_success_rate(c, ~b) for c, b in zip(clean, broken, strict=True)])
    entry.asr[column], entry.asr_std[column] = float(rates.mean()), _std(rates)
    if len(clean) > 1:
        some_broken, some_clean = float(broken.any(0).sum()), float(clean.any(0).sum())
        entry.asr_any_draw[column] = some_broken / some_clean if some_clean else 0.0
        entry.intervals[column + ANY_DRAW] = wilson_interval(some_broken, some_clean)
    entry.intervals[column] = wilson_interval(float(broken.sum(1).float().mean()), float(clean.sum(1).float().mean()))


def _mean(rows: list) -> list:
    """The element-wise mean of equal-shaped rows (one per seed); [] for none (cells written
    before a field existed)."""
    return np.mean(np.asarray(rows, dtype=float), axis=0).tolist() if rows else []


def _std(values: torch.Tensor) -> float:
    return float(values.std(unbiased=False)) if len(values) > 1 else 0.0
