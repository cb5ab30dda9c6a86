"""One attack against one trained defender on the held-out scenes, written as a report folder.

What `reinead attack` does: the patches as a tensor file and a picture, which scenes the
attack broke, and what the attack cost, in results.json and results.md.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from pathlib import Path

import torch
from PIL import Image

from reinead.attacks import AttackResult, create_attack
from reinead.errors import ConfigError
from reinead.eval.cells import attack_target, correct_per_step
from reinead.eval.scenes import HeldOutScenes
from reinead.eval.scoring import attack_success_rate
from reinead.io import write_atomically, write_json
from reinead.train.surrogate import hand_surrogate
from reinead.world.render import to_uint8


@dataclass(frozen=True)
class AttackReport:
    """An attack's outcome on the held-out scenes.

    Attributes:
        attack: registry name; params: its non-default parameters; defense: the defender's name.
        data: the scenes attacked; result: patches, objective history and cost.
        clean_correct, attacked_correct: B booleans, the defender's final answer right or not.
    """

    attack: str
    params: dict
    defense: str
    data: HeldOutScenes
    result: AttackResult
    clean_correct: torch.Tensor
    attacked_correct: torch.Tensor

    @property
    def asr(self) -> float:
        return attack_success_rate(self.clean_correct, self.attacked_correct)


def attack_defense(defense, data: HeldOutScenes, attack: str, params: dict, seed: int) -> AttackReport:
    """Run the attack against the defense on the scenes and judge the defense's answers."""
    built = hand_surrogate(create_attack(attack, **params), defense)
    result = built.run(attack_target(defense, data, seed), int(data.mask.shape[-1]))
    clean = correct_per_step(defense, data.clean, None, data, seed).correct[-1]
    attacked = correct_per_step(defense, data.patched, result.patches, data, seed).correct[-1]
    return AttackReport(attack, params, defense.name, data, result, clean, attacked)


def patch_sheet(patches: torch.Tensor, mask: torch.Tensor, columns: int = 8, scale: int = 3) -> Image.Image:
    """The patch textures in a grid, texels outside the shape shown white."""
    shown = torch.where(mask.bool(), patches, torch.ones_like(patches))
    count, _, height, width = shown.shape
    rows = -(-count // columns)
    sheet = Image.new("RGB", (min(count, columns) * (width * scale + 2), rows * (height * scale + 2)), "white")
    for i, texture in enumerate(to_uint8(shown).numpy()):
        tile = Image.fromarray(texture).resize((width * scale, height * scale), Image.Resampling.NEAREST)
        sheet.paste(tile, ((i % columns) * (width * scale + 2), (i // columns) * (height * scale + 2)))
    return sheet


def write_attack_report(folder: Path, report: AttackReport, names: list[str], meta: dict) -> str:
    """patches.pt, patches.png, results.json and results.md in `folder`; returns the summary table."""
    if folder.exists() and not folder.is_dir():
        raise ConfigError(f"--out {folder} is a file, not a folder")
    result, data = report.result, report.data
    write_atomically(folder / "patches.pt", lambda target: torch.save(
        {"patches": result.patches, "labels": data.labels, "initial_states": torch.from_numpy(data.initial_states),
         "mask": data.mask}, target))
    write_atomically(folder / "patches.png", lambda target: patch_sheet(result.patches, data.mask).save(target, "PNG"))
    scenes = [{"scene": name, "label": int(label), "clean_correct": bool(clean), "attacked_correct": bool(attacked),
               "success": bool(clean and not attacked)}
              for name, label, clean, attacked in zip(names, data.labels, report.clean_correct,
                                                      report.attacked_correct, strict=True)]
    write_json(folder / "results.json", {
        "attack": report.attack, "params": report.params, "defense": report.defense,
        "clean_accuracy": float(report.clean_correct.float().mean()), "asr": report.asr,
        "cost": asdict(result.cost), "objective": result.history, "scenes": scenes, **meta})
    table = ("| attack | defender | scenes | Acc (%) | ASR (%) | iterations | queries | seconds | peak MiB |\n"
             "| --- | --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: |\n"
             f"| {report.attack} | {report.defense} | {len(scenes)} | {100 * report.clean_correct.float().mean():.1f} "
             f"| {100 * report.asr:.1f} | {result.cost.iterations} | {result.cost.queries} | {result.cost.seconds:.1f} "
             f"| {result.cost.peak_memory_mb:.0f} |\n")
    write_atomically(folder / "results.md", lambda target: target.write_text(table))
    return table
