"""The detection evaluation: AP@[.50:.95] of every defender clean and under every hiding attack
(the paper's tables 5 and 6), and a picture of the boxes a defender predicts along an episode.

The grid is the classification one (`Grid`: shared white-box patches, per-defender adaptive
attacks, resumable cells); each cell keeps the defender's final outputs, and the figure of a
cell is the COCO AP of those detections against the scenes' true boxes (`average_precision`),
the mean over the seeds of a stochastic defender. The cells' accuracies become detection
rates: the share of scenes found (objectness over the confidence) with IoU >= 0.5.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch
from PIL import Image, ImageDraw

from reinead.defenses.base import Defense
from reinead.eval.cells import CLEAN
from reinead.eval.grid import Grid
from reinead.eval.report import footnotes, noise_episode, ordered_attacks, percent, table_name, write_results
from reinead.eval.scenes import HeldOutScenes
from reinead.io import write_atomically
from reinead.tasks.detection import Detection, average_precision, box_iou, decode
from reinead.world.render import to_uint8
from reinead.world.world import World


@dataclass
class DetectionResult:
    """One defender's figures: AP clean and per attack (mean and std over seeds) and the
    detection rate after each step, clean and per attack."""

    clean_ap: float
    clean_ap_std: float = 0.0
    ap: dict[str, float] = field(default_factory=dict)
    ap_std: dict[str, float] = field(default_factory=dict)
    clean_detection_rate_per_step: list[float] = field(default_factory=list)
    attacked_detection_rate_per_step: dict[str, list[float]] = field(default_factory=dict)
    attack_objective: dict[str, list[float]] = field(default_factory=dict)


def _ap(cell, targets: torch.Tensor, task: Detection) -> tuple[float, float]:
    values = [average_precision(torch.tensor(answers), targets, task.confidence) for answers in cell.answers]
    return float(np.mean(values)), float(np.std(values))


def evaluate_detection(world: World, defenses: Sequence[Defense], attacks: dict[str, dict], data: HeldOutScenes,
                       seed: int = 0, log: Callable[[str], None] = print, seeds: int = 1,
                       folder: Path | None = None) -> dict[str, DetectionResult]:
    """Every defender clean and under every attack; AP from each cell's final detections."""
    grid = Grid(folder, log)
    grid.run(defenses, attacks, data, seed, seeds, world.config.patch_texture_size)
    results = {}
    for defense in defenses:
        targets, task = data.targets_for(defense), defense.task
        clean = grid.cells[defense.name, CLEAN]
        result = DetectionResult(*_ap(clean, targets, task),
                                 clean_detection_rate_per_step=np.mean(clean.accuracy_per_step, axis=0).tolist())
        for attack in attacks:
            cell = grid.cells[defense.name, attack]
            result.ap[attack], result.ap_std[attack] = _ap(cell, targets, task)
            result.attacked_detection_rate_per_step[attack] = np.mean(cell.accuracy_per_step, axis=0).tolist()
            result.attack_objective[attack] = cell.objective
        results[defense.name] = result
    return results


def detection_table(results: dict[str, DetectionResult]) -> str:
    """Defenders x (clean AP, AP under each attack) in percent, the layout of tables 5 and 6."""
    attacks = ordered_attacks(list(next(iter(results.values())).ap))
    lines = ["| defender | Clean | " + " | ".join(a.upper() for a in attacks) + " |",
             "| --- | ---: | " + " | ".join("---:" for _ in attacks) + " |"]
    lines += [f"| {table_name(name)} | {percent(r.clean_ap, r.clean_ap_std)} | "
              + " | ".join(percent(r.ap[a], r.ap_std.get(a, 0.0)) for a in attacks) + " |"
              for name, r in results.items()]
    return "\n".join(lines) + ("\n\nCells are AP@[.50:.95] in % (COCO evaluation, pycocotools); hiding attacks "
                              "lower it.\n") + footnotes(list(results))


def write_detection_report(folder: Path, results: dict[str, DetectionResult], meta: dict,
                           sections: dict[str, str] | None = None) -> str:
    """results.json ({"defenders": {NAME: {"clean_ap", "ap": {ATTACK: ...}, ...}}, ...}) and results.md
    (the table, then any further `sections`); returns the table."""
    table = detection_table(results)
    write_results(folder, results, meta, table, sections)
    return table


def boxes_episode(defense: Defense, data: HeldOutScenes, seed: int, path: Path) -> Path:
    """The picture of the defender's episode on the first held-out scene wearing a random-noise
    patch: its boxes along the episode (`boxes_picture`)."""
    response, views = noise_episode(defense, data, seed)
    return boxes_picture(views, views[0], response.outputs[:, 0].cpu(), data.targets_for(defense)[0], path)


def boxes_picture(views: torch.Tensor, first: torch.Tensor, outputs: torch.Tensor, truth: torch.Tensor,
                  path: Path, scale: int = 3) -> Path:
    """One column per step: above, what the defender saw (T x 3 x H x W views); below, the first
    view (3 x H x W) with the box predicted at that step (green when IoU >= 0.5, red otherwise;
    the objectness beside it) and the true box in white."""
    steps, _, height, width = views.shape
    logits, boxes = decode(outputs)
    ious = box_iou(boxes, truth.expand_as(boxes))
    side = width * scale
    sheet = Image.new("RGB", (steps * side, 2 * height * scale + 16), "white")
    draw = ImageDraw.Draw(sheet)
    base = Image.fromarray(to_uint8(first).numpy()).resize((side, height * scale), Image.Resampling.NEAREST)
    for t in range(steps):
        view = Image.fromarray(to_uint8(views[t]).numpy()).resize((side, height * scale), Image.Resampling.NEAREST)
        sheet.paste(view, (t * side, 0))
        sheet.paste(base, (t * side, height * scale))
        for box, colour in ((truth, "white"), (boxes[t], "lime" if ious[t] >= 0.5 else "red")):
            x0, y0, x1, y1 = (box * side).tolist()
            draw.rectangle([t * side + x0, height * scale + y0, t * side + x1, height * scale + y1], outline=colour)
        draw.text((t * side + 2, 2 * height * scale + 2),
                  f"t={t} obj {torch.sigmoid(logits[t]):.2f} IoU {ious[t]:.2f}", fill="black")
    return write_atomically(path, lambda target: sheet.save(target, format="PNG"))
