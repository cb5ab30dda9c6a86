"""One attack against one trained defender on the held-out scenes, written as a report folder.

What `reinead attack` does: the patches as a tensor file and a picture, which scenes the
attack broke, and what the attack cost, in results.json and results.md. A stochastic defender is
judged as the evaluation judges it (docs/protocol.md): on `JUDGE_DRAWS` draws of its own
randomness from the judge's stream, which the attack never sees, its expected ASR (the mean over
the draws) beside its worst-draw ASR (the share of the scenes right clean on some draw that some
draw breaks).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from pathlib import Path

import torch
from PIL import Image

from reinead.attacks import AttackResult, create_attack
from reinead.errors import ConfigError
from reinead.eval.cells import CLEAN, JUDGE_DRAWS, attack_target, judge
from reinead.eval.scenes import HeldOutScenes
from reinead.eval.scoring import DefenderResult, summary
from reinead.io import write_atomically, write_json
from reinead.train.surrogate import hand_surrogate
from reinead.world.render import to_uint8


@dataclass(frozen=True)
class AttackReport:
    """An attack's outcome on the held-out scenes.

    Attributes:
        attack: registry name; params: its non-default parameters; defense: the defender's name.
        data: the scenes attacked; result: patches, objective history and cost.
        clean_correct, attacked_correct: draws x B booleans, the defender's final answer right or
            not on each judge draw (one draw for a defender that draws nothing).
        figures: the ASR over the draws (`asr`, `asr_std`, `asr_any_draw` and their intervals
            under the attack's name, as in an evaluation's results).
    """

    attack: str
    params: dict
    defense: str
    data: HeldOutScenes
    result: AttackResult
    clean_correct: torch.Tensor
    attacked_correct: torch.Tensor
    figures: DefenderResult

    @property
    def asr(self) -> float:
        """The expected ASR: the mean over the judge draws of the share of clean-correct scenes broken."""
        return self.figures.asr[self.attack]

    @property
    def asr_any_draw(self) -> float | None:
        """The worst-draw ASR (None for a defender judged once)."""
        return self.figures.asr_any_draw.get(self.attack)

    @property
    def draws(self) -> int:
        return len(self.clean_correct)


def attack_defense(defense, data: HeldOutScenes, attack: str, params: dict, seed: int,
                   draws: int = JUDGE_DRAWS) -> AttackReport:
    """Run the attack against the defense on the scenes and judge the defense's answers, on `draws`
    judge draws of its randomness where it draws any (once where it draws none)."""
    built = hand_surrogate(create_attack(attack, **params), defense)
    result = built.run(attack_target(defense, data, seed), int(data.mask.shape[-1]))
    cells = {(defense.name, CLEAN): judge(defense, data, None, seed, draws, CLEAN),
             (defense.name, attack): judge(defense, data, result.patches, seed, draws, attack, result)}
    clean, attacked = (torch.tensor(cells[defense.name, column].correct) for column in (CLEAN, attack))
    return AttackReport(attack, params, defense.name, data, result, clean, attacked,
                        summary(cells, [defense.name], [attack])[defense.name])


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


def share(draws: torch.Tensor) -> float | bool:
    """A scene's share of judge draws on which something holds; a bool when it was judged once."""
    return bool(draws[0]) if len(draws) == 1 else float(draws.mean())


def write_attack_report(folder: Path, report: AttackReport, names: list[str], meta: dict) -> str:
    """patches.pt, patches.png, results.json and results.md in `folder`; returns the summary table.
    Each scene's clean_correct, attacked_correct and success are the shares of the judge draws on
    which it was right clean, right under attack, and broken (booleans for one draw)."""
    if folder.exists() and not folder.is_dir():
        raise ConfigError(f"--out {folder} is a file, not a folder")
    result, data = report.result, report.data
    write_atomically(folder / "patches.pt", lambda target: torch.save(
        {"patches": result.patches, "labels": data.labels, "initial_states": torch.from_numpy(data.initial_states),
         "mask": data.mask}, target))
    write_atomically(folder / "patches.png", lambda target: patch_sheet(result.patches, data.mask).save(target, "PNG"))
    clean, broken = report.clean_correct.float(), (report.clean_correct & ~report.attacked_correct).float()
    scenes = [{"scene": name, "label": int(label), "clean_correct": share(clean[:, i]),
               "attacked_correct": share(report.attacked_correct[:, i].float()), "success": share(broken[:, i]),
               "broken_on_some_draw": bool(broken[:, i].any())}
              for i, (name, label) in enumerate(zip(names, data.labels, strict=True))]
    figures = report.figures
    write_json(folder / "results.json", {
        "attack": report.attack, "params": report.params, "defense": report.defense, "judge_draws": report.draws,
        "clean_accuracy": figures.clean_accuracy, "asr": report.asr, "asr_std": figures.asr_std[report.attack],
        "asr_any_draw": report.asr_any_draw, "intervals": figures.intervals, "cost": asdict(result.cost),
        "objective": result.history, "scenes": scenes, **meta})
    worst = "" if report.asr_any_draw is None else f"{100 * report.asr_any_draw:.1f}"
    table = ("| attack | defender | scenes | judge draws | Acc (%) | ASR (%) | ASR, worst draw (%) | iterations | "
             "queries | seconds | peak MiB |\n"
             "| --- | --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: |\n"
             f"| {report.attack} | {report.defense} | {len(scenes)} | {report.draws} | "
             f"{100 * figures.clean_accuracy:.1f} | {100 * report.asr:.1f} | {worst} | {result.cost.iterations} | "
             f"{result.cost.queries} | {result.cost.seconds:.1f} | {result.cost.peak_memory_mb:.0f} |\n")
    write_atomically(folder / "results.md", lambda target: target.write_text(table))
    return table
