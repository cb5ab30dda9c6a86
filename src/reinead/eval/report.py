"""The report of an evaluation: results.json, a Markdown table, and figures (PNG, matplotlib)."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import asdict
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
import torch
from PIL import Image, ImageDraw

from reinead.attacks import ATTACKS, THREATS
from reinead.attacks.ascent import LEVELLED
from reinead.defenses.base import Defense, Response
from reinead.defenses.registry import DEFENSES
from reinead.eval.cells import CLEAN
from reinead.eval.intervals import wilson_interval
from reinead.eval.scenes import HeldOutScenes
from reinead.eval.scoring import ADAPTIVE_WORST, ANY_DRAW, WORST_CASE, DefenderResult
from reinead.io import write_atomically, write_json
from reinead.world.render import to_uint8

NON_ATTACK_GROUPS = {ADAPTIVE_WORST: "adaptive", WORST_CASE: "all"}
"""The threat group a column that is no single attack is headed with."""
WORST_COLUMNS = (f"{ADAPTIVE_WORST.upper()}: broken by any adaptive attack (the paper's worst case); "
                 f"{WORST_CASE.upper()}: broken by any attack of the run; robust accuracy: right clean and "
                 "under every attack, over all scenes.")


PER_SCENE = ("visited_states",)
"""The per-scene fields of a defender's result that results.json leaves to the cells (grid/cells.jsonl
keeps the first judge draw's states), so a report's summary stays small."""


def results_json(results: dict, meta: dict) -> dict:
    """The shape the demo promises: {"defenders": {NAME: {"clean_accuracy", "asr": {ATTACK: ...}}}}
    (for detection {"clean_ap", "ap": {ATTACK: ...}}), then the meta; no per-scene field (`PER_SCENE`)."""
    return {"defenders": {name: {key: value for key, value in asdict(result).items() if key not in PER_SCENE}
                          for name, result in results.items()}, **meta}


def write_results(folder: Path, results: dict, meta: dict, table: str, sections: dict[str, str] | None = None) -> None:
    """results.json (`results_json`) and results.md: the table, then any further `sections`."""
    text = table + "".join(f"\n## {title}\n\n{body}" for title, body in (sections or {}).items())
    write_json(folder / "results.json", results_json(results, meta))
    write_atomically(folder / "results.md", lambda target: target.write_text(text))


def column_attack(column: str) -> str | None:
    """The registered attack a column reports ("eot", or "dodging_eot" for a verification mode)."""
    return next((a for a in ATTACKS if column == a or column.endswith("_" + a)), None)


def ordered_attacks(names: list[str]) -> list[str]:
    """Attack columns in the paper's order: white-box, transfer, query-based, adaptive, worst case
    (within each mode of a verification table, modes in the order they come)."""
    rank = {threat: k for k, threat in enumerate(THREATS)}
    known = [n for n in names if column_attack(n) is not None]
    modes = list(dict.fromkeys(n.removesuffix(column_attack(n)) for n in known))
    known.sort(key=lambda n: (modes.index(n.removesuffix(column_attack(n))), rank[ATTACKS[column_attack(n)].threat],
                              names.index(n)))
    return known + [n for n in names if column_attack(n) is None]


def departure(name: str) -> str:
    """How a defender departs from the paper (`defenses.registry.Registered.departs`): "" where it
    does not, or where it is not registered (an ablation's variant)."""
    registered = DEFENSES.get(name)
    return "" if registered is None else registered.departs


def table_name(name: str) -> str:
    """A defender's name as the tables print it: with a dagger where it departs from the paper."""
    return f"{name}†" if departure(name) else name


def footnotes(names: Sequence[str]) -> str:
    """The notes of the daggered defenders among `names`, one paragraph each ("" where none departs)."""
    return "".join(f"\n† {name}: {departure(name)}\n" for name in names if departure(name))


def percent(mean: float, std: float, interval: list[float] | None = None) -> str:
    """A proportion in percent, with the std over seeds when there is one and its 95 % interval
    in brackets when it is known."""
    text = f"{100 * mean:.1f} ± {100 * std:.1f}" if std > 0 else f"{100 * mean:.1f}"
    return text if interval is None else f"{text} [{100 * interval[0]:.0f}, {100 * interval[1]:.0f}]"


def markdown_table(results: dict[str, DefenderResult]) -> str:
    """Defenders x (clean accuracy, ASR per attack, robust accuracy when known), in percent, in the
    paper's layout; mean ± std over seeds for a stochastic defender, and each figure's 95 % Wilson
    interval in brackets when its scenes are counted. A cell judged from another attack's run (the
    same attack on that defender) reads "= ATTACK". Where a defender was judged on several draws
    of its randomness, a second table gives its worst-draw ASR (broken on any draw); the caption
    counts the attack runs that stopped at their cap before levelling off."""
    attacks = ordered_attacks(list(next(iter(results.values())).asr))
    group = {name: ATTACKS[column_attack(name)].threat.replace("_", "-") if column_attack(name)
             else next((kind for key, kind in NON_ATTACK_GROUPS.items() if name == key or name.endswith("_" + key)),
                       "adaptive") for name in attacks}
    robust = any(result.robust_accuracy is not None for result in results.values())
    header = ["| defender | Acc (%) | " + " | ".join(f"{a.upper()} ({group[a]})" for a in attacks)
              + (" | Robust acc (%)" if robust else "") + " |",
              "| --- | ---: | " + " | ".join("---:" for _ in attacks) + (" | ---:" if robust else "") + " |"]
    lines = list(header)
    for name, result in results.items():
        cells = row_cells(result, attacks, result.asr, result.asr_std)
        if robust:
            cells.append("" if result.robust_accuracy is None else
                         percent(result.robust_accuracy, 0.0, result.intervals.get("robust_accuracy")))
        lines.append(f"| {table_name(name)} | " + " | ".join(cells) + " |")
    scenes = max(result.scenes for result in results.values())
    counted = (f" on {scenes} held-out scenes; in brackets the 95 % Wilson interval (about ±"
               f"{100 * 1.96 * (0.25 / scenes) ** 0.5:.0f} points at 50 %)") if scenes else ""
    worst = f" {WORST_COLUMNS}" if robust or set(NON_ATTACK_GROUPS) & set(attacks) else ""
    same = (" A cell \"= A\" was judged from attack A's run, provably the same attack on that defender, and the "
            "worst cases count it once.") if any(result.same_as for result in results.values()) else ""
    text = ("\n".join(lines) + f"\n\nCells are ASR in %: the share of clean-correct scenes the attack turns wrong"
            f"{counted}; a stochastic defender's are the expected ASR over its judge draws (mean ± std).{worst}{same}"
            f"{capped_caption(results)}\n")
    return text + footnotes(list(results)) + worst_draw_table(results, attacks, header)


def row_cells(result: DefenderResult, attacks: list[str], asr: dict[str, float], std: dict[str, float],
              suffix: str = "") -> list[str]:
    """A defender's clean accuracy, then each column's ASR from `asr` (± `std`, with the interval
    filed under the column's name + `suffix`), or "= ATTACK" where the column was judged from
    another attack's run."""
    cells = [percent(result.clean_accuracy, result.clean_accuracy_std, result.intervals.get("clean_accuracy"))]
    return cells + [f"= {result.same_as[a]}" if a in result.same_as else
                    percent(asr[a], std.get(a, 0.0), result.intervals.get(a + suffix)) for a in attacks]


def worst_draw_table(results: dict[str, DefenderResult], attacks: list[str], header: list[str]) -> str:
    """The stochastic defenders' worst-draw ASR per column (`DefenderResult.asr_any_draw`), or ""
    when no defender was judged on several draws."""
    drawn = {name: result for name, result in results.items() if result.asr_any_draw}
    if not drawn:
        return ""
    lines = [header[0].removesuffix(" | Robust acc (%) |").removesuffix(" |") + " |",
             "| --- | ---: | " + " | ".join("---:" for _ in attacks) + " |"]
    for name, result in drawn.items():
        lines.append(f"| {table_name(name)} | " + " | ".join(row_cells(result, attacks, result.asr_any_draw, {},
                                                                      ANY_DRAW)) + " |")
    return ("\nWorst draw: the share of the scenes a stochastic defender gets right clean on some judge draw that "
            "some draw breaks (what one unlucky draw costs), with its 95 % Wilson interval.\n\n"
            + "\n".join(lines) + "\n")


def fusion_table(results: dict[str, DefenderResult]) -> str | None:
    """Clean, each moving classifier's fused answer at t = H against the backbone's softmax
    averaged over the same views (`DefenderResult.view_average_accuracy`), beside the undefended
    first view: a fusion that keeps what its views offer is at least both. None without them."""
    rows = [f"| {table_name(name)} | {100 * r.clean_accuracy:.1f} | {100 * r.view_average_accuracy:.1f} | "
            f"{round(100 * (r.clean_accuracy - r.view_average_accuracy), 1) + 0.0:+.1f} |"  # no "-0.0"
            for name, r in results.items() if r.view_average_accuracy is not None]
    if not rows:
        return None
    first = (f" The undefended first view: {100 * results['undefended'].clean_accuracy:.1f} %."
             if "undefended" in results else "")
    return "\n".join(["Clean accuracy (%, mean over the judge draws) of the fused answer at the last step and of the "
                      f"backbone's softmax averaged over the same views.{first}", "",
                      "| defender | fused | softmax average of its views | fused minus average |",
                      "| --- | ---: | ---: | ---: |", *rows]) + "\n"


def capped_caption(results: dict[str, DefenderResult]) -> str:
    """" k of n cells ..." over the cells of the attacks that climb under the evaluation protocol
    (whose cost records a `final_gain`): how many of their runs stopped at their cap while still
    gaining, or "" when there are none."""
    runs = [result.attack_cost[a] for result in results.values() for a in result.attack_cost
            if a not in result.same_as and result.attack_cost[a].get("final_gain") is not None]
    capped = sum(cost["final_gain"] >= LEVELLED for cost in runs)
    return (f" {capped} of {len(runs)} adaptive cells came from runs that stopped at their cap while still "
            f"gaining (a climb's moving mean rose by at least {100 * LEVELLED:.0f} % of its rise over its last "
            "tenth).") if runs else ""


def accuracy_per_step_figure(results: dict[str, DefenderResult], attack: str) -> plt.Figure:
    """Accuracy after each decision step, clean (dashed) and under `attack` (solid, with the 95 %
    Wilson interval of each step's accuracy as error bars when the scenes are counted); the title
    on two lines and the legend below the axes, so every text lies inside the figure."""
    columns = min(3, max(1, len(results)))
    rows = -(-len(results) // columns)
    figure, axis = plt.subplots(figsize=(6, 4 + 0.2 * rows), layout="constrained")
    for name, result in results.items():
        steps = np.arange(len(result.clean_accuracy_per_step))
        accuracy = np.array(result.attacked_accuracy_per_step[attack])
        bounds = np.array([wilson_interval(a * result.scenes, result.scenes) for a in accuracy]).T \
            if result.scenes else np.stack([accuracy, accuracy])
        errors = 100 * np.abs(bounds - accuracy)
        (line, *_) = axis.errorbar(steps, 100 * accuracy, yerr=errors, marker="o", capsize=3, label=name)
        axis.plot(steps, 100 * np.array(result.clean_accuracy_per_step), linestyle="--", color=line.get_color())
    axis.set(xlabel="decision step t", ylabel="accuracy (%)")
    axis.set_title(f"accuracy along the steps\n(solid: {attack}, bars: 95 % interval; dashed: clean)", fontsize=10)
    axis.set_xticks(range(max(len(r.clean_accuracy_per_step) for r in results.values())))
    axis.grid(alpha=0.3)
    figure.legend(loc="outside lower center", ncol=columns, fontsize=7)
    return figure


def plot_accuracy_per_step(results: dict[str, DefenderResult], attack: str, path: Path) -> Path:
    """`accuracy_per_step_figure` as a PNG."""
    figure = accuracy_per_step_figure(results, attack)
    write_atomically(path, lambda target: figure.savefig(target, format="png", dpi=120))
    plt.close(figure)
    return path


MOVERS = ("rein_ead", "rein_ead_sided", "rein_ead_random", "random_movement")
"""The defenders whose visited states `plot_visited_states` draws: the learned policies (the
paper's and the sided variant's) beside uniform random actions of the paper's perception model
and of the backbone."""


def plot_visited_states(results: dict[str, DefenderResult], attack: str, region: tuple[tuple[float, float], ...],
                        path: Path) -> Path | None:
    """Where each of `MOVERS` (those in `results`) went: its camera states after the first step
    over the feasible region `region` ((yaw min, max), (pitch min, max)), clean and under
    `attack`; None when none of them is in the results."""
    shown = [name for name in MOVERS if name in results and results[name].visited_states.get(CLEAN)]
    if not shown:
        return None
    figure, axes = plt.subplots(1, len(shown), figsize=(4 * len(shown), 3.6), squeeze=False)
    for axis, name in zip(axes[0], shown, strict=True):
        for key, color, label in ((CLEAN, "tab:blue", "clean"), (attack, "tab:red", attack)):
            rows = results[name].visited_states.get(key) or []
            if rows:
                states = np.asarray(rows[0])[1:].reshape(-1, 2)
                axis.scatter(states[:, 0], states[:, 1], s=6, alpha=0.35, color=color, label=label)
        axis.set(xlim=region[0], ylim=region[1], xlabel="yaw (deg)", ylabel="pitch (deg)", title=name)
        axis.grid(alpha=0.3)
        axis.legend(loc="upper right", fontsize=7)
    figure.suptitle("camera states visited after the first step")
    figure.tight_layout()
    write_atomically(path, lambda target: figure.savefig(target, format="png", dpi=110))
    plt.close(figure)
    return path


def noise_episode(defense: Defense, data: HeldOutScenes, seed: int) -> tuple[Response, torch.Tensor]:
    """The defender's episode on the first held-out scene wearing a random-noise patch: its
    response and what it saw at each step (T x 3 x H x W)."""
    world, scene = defense.world, data.patched[0]
    size = world.config.patch_texture_size
    patch = torch.rand(1, 3, size, size, generator=torch.Generator().manual_seed(seed))
    with torch.no_grad():
        response = defense.respond([scene], patch, data.initial_states[:1], torch.Generator().manual_seed(seed))
        states = response.states[:, 0].numpy()
        views = world.render([scene] * len(states), states, patch.expand(len(states), -1, -1, -1)).image
    return response, views


def episode_picture(images: torch.Tensor, states: np.ndarray, predictions: list[str], truth: str, path: Path) -> Path:
    """What the agent saw at each step (T x 3 x H x W), with its state and prediction."""
    steps, _, height, width = images.shape
    scale = 2
    sheet = Image.new("RGB", (steps * width * scale, height * scale + 30), "white")
    draw = ImageDraw.Draw(sheet)
    for t in range(steps):
        tile = Image.fromarray(to_uint8(images[t]).numpy())
        tile = tile.resize((width * scale, height * scale), Image.Resampling.NEAREST)
        sheet.paste(tile, (t * width * scale, 0))
        color = "green" if predictions[t] == truth else "red"
        draw.text((t * width * scale + 2, height * scale + 2), f"t={t} {predictions[t]}", fill=color)
        state = f"({states[t][0]:.0f}, {states[t][1]:.0f})"
        draw.text((t * width * scale + 2, height * scale + 15), state, fill="black")
    return write_atomically(path, lambda target: sheet.save(target, format="PNG"))


def write_report(folder: Path, results: dict[str, DefenderResult], meta: dict, sections: dict[str, str] | None = None,
                 per_step: list[str] | None = None, per_step_attack: str = "eot",
                 region: tuple[tuple[float, float], ...] | None = None) -> str:
    """results.json, results.md (the table, then any further `sections`), accuracy_per_step.png
    (the `per_step` defenders, all by default, under `per_step_attack` or the first attack) and,
    given the feasible `region` ((yaw min, max), (pitch min, max)), visited_states.png (under USP
    where it ran) in `folder`; returns the table."""
    table = markdown_table(results)
    write_results(folder, results, meta, table, sections)
    attacks = list(next(iter(results.values())).attacked_accuracy_per_step)
    if attacks:
        shown = {name: results[name] for name in (per_step or results)}
        attack = per_step_attack if per_step_attack in attacks else attacks[0]
        plot_accuracy_per_step(shown, attack, folder / "accuracy_per_step.png")
        if region is not None:
            adaptive = "usp" if "usp" in attacks else attack
            plot_visited_states(results, adaptive, region, folder / "visited_states.png")
    return table
