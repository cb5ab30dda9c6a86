"""The judging half of `reinead evaluate` and `reinead demo`: trained defenders against every
attack, with the paper's tables and figures. It trains nothing: `pipeline.evaluate` trains what
the config's defenders need and hands them here.

`judge` builds every defender of the config from the trained run and baselines and runs the
defenders x attacks grid on the held-out scenes with fixed seeds (resumable, cell by cell), and
whatever else its config asks for: the further blocks of other patch sizes, the sweeps of patch
size, shape and attack iterations, the view map; `write_evaluation` measures every defender's
computational overhead and writes the report folder.
"""

from __future__ import annotations

import json
import shutil
import statistics
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path

import torch
from torch import nn

from reinead.attacks import ATTACKS
from reinead.attacks.adaptive import AdaptiveClimb
from reinead.config import to_dict
from reinead.defenses.base import Defense
from reinead.defenses.registry import DEFENSES, build_defenses
from reinead.distributed import on_main
from reinead.errors import ConfigError
from reinead.eval.evaluate_config import EvaluateConfig
from reinead.eval.figures import loss_landscape, plot_asr_against, plot_landscape
from reinead.eval.grid import evaluate
from reinead.eval.report import fusion_table, results_json, table_name
from reinead.eval.scenes import HeldOutScenes, evaluation_scenes
from reinead.eval.scoring import DefenderResult
from reinead.eval.tasks import TaskEvaluation, task_evaluation
from reinead.eval.view_map import ViewMap, plot_view_map, turning_table, view_map, view_map_table
from reinead.io import load_checkpoint
from reinead.tasks import Task
from reinead.train.trained import Baselines, Trained, defense_parts


def all_defenses(trained: Trained, baselines: Baselines, config: EvaluateConfig) -> dict[str, Defense]:
    """Every defender of the benchmark by name, in `config.defenders`' order."""
    parts = defense_parts(trained, config.run, **baselines.models)
    return build_defenses(config.defenders, parts)


def parameter_count(defense: Defense) -> int:
    """Parameters of every network the defender runs (backbone, transformer, segmenter)."""
    modules = [value for value in (defense.backbone, *vars(defense).values()) if isinstance(value, nn.Module)]
    return sum(p.numel() for p in {id(p): p for m in modules for p in m.parameters()}.values())


def inference_ms(defense: Defense, data: HeldOutScenes, runs: int = 3) -> float:
    """Median milliseconds per instance of a whole clean episode, batched over the scenes, after a
    warm-up episode (which builds the scenes' ray casters)."""
    times = []
    for _ in range(runs + 1):
        start = time.perf_counter()
        with torch.no_grad():
            defense.predict(data.clean, None, data.initial_states, torch.Generator().manual_seed(0))
        times.append(time.perf_counter() - start)
    return 1000 * statistics.median(times[1:]) / len(data.labels)


def training_cost(name: str, trained: Trained, baselines: Baselines) -> dict[str, float]:
    """What the defender took to train: the seconds of the shared backbone and its own stages, and
    the largest peak memory among them (MiB above each stage's start, `reinead.memory`)."""
    seconds, peaks = {**trained.seconds, **baselines.seconds}, {**trained.peak_mib, **baselines.peak_mib}
    stages = ("backbone", *DEFENSES[name].stages)
    return {"training_seconds": sum(seconds[stage] for stage in stages),
            "training_peak_mib": max(peaks.get(stage, float("nan")) for stage in stages)}


def overhead_table(rows: dict[str, dict[str, float]]) -> str:
    """The computational overhead table of appendix C.6, measured here."""
    lines = ["| defender | parameters | training (s) | training peak (MiB) | inference (ms / instance) |",
             "| --- | ---: | ---: | ---: | ---: |"]
    lines += [f"| {table_name(name)} | {row['parameters']:,} | {row['training_seconds']:.0f} | "
              f"{row['training_peak_mib']:.0f} | {row['inference_ms']:.2f} |" for name, row in rows.items()]
    return "\n".join(lines) + "\n"


def sweep(settings: tuple, scenes: Callable[[object], HeldOutScenes], attack: Callable[[object], dict],
          defenses: list[Defense], config: EvaluateConfig, folder: Path, log: Callable[[str], None],
          own: object, grid: dict[str, DefenderResult]) -> dict[str, list[float]]:
    """Each defender's ASR under the figure attack at every setting (its cells kept in `folder`);
    at the run's `own` setting, the same scenes and attack as the `grid`'s, the grid's figures (in
    the quick benchmark they were the same to the bit, recomputed in 3 of its 13 settings)."""
    asr: dict[str, list[float]] = {defense.name: [] for defense in defenses}
    for setting in settings:
        results = grid if setting == own else evaluate(
            defenses[0].world, defenses, {config.figure_attack: attack(setting)}, scenes(setting), config.run.seed,
            log, config.seeds, folder / str(setting))
        for name in asr:
            asr[name].append(results[name].asr[config.figure_attack])
    return asr


def exactly(steps: int, attack: str, params: dict) -> dict:
    """`params` at exactly `steps` iterations: an adaptive climb's convergence rule off."""
    climbs = issubclass(ATTACKS[attack], AdaptiveClimb)
    return {**params, "steps": steps, **({"max_steps": 0} if climbs else {})}


def sweeps(defenses: list[Defense], data: HeldOutScenes, grid: dict[str, DefenderResult], config: EvaluateConfig,
           folder: Path, log: Callable[[str], None]) -> dict[str, dict]:
    """ASR against patch size, patch shape and attack iterations (those with settings), the
    `grid`'s figures at the run's own size, shape and iterations."""
    world, params = defenses[0].world, config.attacks[config.figure_attack]
    plans = {  # sweep: (its cells' sub-folder, settings, the scenes of a setting, the attack's parameters at one,
        #                 the run's own setting)
        "patch_fraction": ("size", config.patch_fractions,
                           lambda f: evaluation_scenes(world, config.run, config.test_limit, fraction=f),
                           lambda _: params, config.run.world.patch_fraction),
        "patch_shape": ("shape", config.patch_shapes,
                        lambda s: evaluation_scenes(world, config.run, config.test_limit, shape=s), lambda _: params,
                        config.run.world.patch_shape),
        "iterations": ("iterations", config.iterations, lambda _: data, lambda n: exactly(n, config.figure_attack,
                                                                                            params),
                       params.get("steps")),
    }
    return {key: {"settings": list(settings), "asr": sweep(settings, scenes, attack, defenses, config, folder / name,
                                                            log, own, grid)}
            for key, (name, settings, scenes, attack, own) in plans.items() if settings}


def landscape_figure(defenses: dict[str, Defense], data: HeldOutScenes, patches: torch.Tensor,
                     config: EvaluateConfig, path: Path) -> Path:
    """The backbone's loss over the views of the first held-out scene with the figure attack's
    patch, and the trajectories Rein-EAD and random movement take from its first view."""
    first = next(iter(defenses.values()))
    scene, patch, label = data.patched[0], patches[:1], int(data.labels[0])
    yaws, pitches, losses = loss_landscape(first.world, first.backbone, first.task, scene, patch, label,
                                           config.run.dynamics)
    trajectories = {}
    for name in ("rein_ead", "random_movement"):
        if name in defenses:
            with torch.no_grad():
                response = defenses[name].respond([scene], patch, data.initial_states[:1],
                                                  torch.Generator().manual_seed(config.run.seed))
            trajectories[name] = response.states[:, 0].numpy()
    title = f"{scene.asset.name}: backbone loss under {config.figure_attack.upper()}"
    return plot_landscape(yaws, pitches, losses, trajectories, title, path)


VIEW_MAP_DEFENSES = ("undefended", "rein_ead_single_view")
"""The defenders that answer from one view, whose clean accuracy the view map draws (where both
are evaluated)."""
VIEW_MAP_TITLE = "Views of the region: the patch in sight and single-view clean accuracy"
TURNING_TITLE = "Where the moving defenders end: away from their patch or towards it"
FUSION_TITLE = "The fused answer against the views it saw"
FRESH_CELLS = "cells"
"""The sub-folder where a run judged afresh (the demo's) keeps its finished cells (`eval.grid`),
apart from an evaluation's (`grid/`, `blocks/`, `sweeps/` of its folder), which it never deletes."""


def cell_folder(folder: Path, fresh: bool) -> Path:
    """Where a report folder's runs keep their cells: the folder itself, or its `FRESH_CELLS`."""
    return folder / FRESH_CELLS if fresh else folder


def prepare_output(folder: Path, config: EvaluateConfig, resume: bool, fresh: bool) -> None:
    """Refuse to mix runs: an existing evaluation needs `resume` and the same config; with `fresh`
    (the demo's way) it is judged afresh instead: the cells an earlier fresh run kept are deleted,
    unless `resume` finishes that run (the same config) with them."""
    saved = folder / "config.json"
    if fresh and not resume:
        on_main(lambda: shutil.rmtree(cell_folder(folder, fresh), ignore_errors=True))
        return
    if not saved.is_file():
        return
    if not resume:
        raise ConfigError(f"{folder} already holds an evaluation: pass --resume to finish it, or choose another --out")
    if json.loads(saved.read_text()) != to_dict(config):
        raise ConfigError(f"{folder} holds an evaluation made with another config: use another --out")


def evaluate_blocks(config: EvaluateConfig, defenses: list[Defense], task: Task, folder: Path,
                    log: Callable[[str], None]) -> tuple[dict[str, str], dict[str, dict]]:
    """The further blocks of the report (`EvaluateConfig.block_fractions`, cells kept in
    `folder/FRACTION`): each block's table as a report section, and its results (in results.json's
    shape) by patch fraction."""
    sections, blocks, evaluation = {}, {}, task_evaluation(config.run.task)
    world = defenses[0].world
    for fraction in config.block_fractions:
        log(f"further block: a patch of {fraction:.0%} of the box")
        data = evaluation_scenes(world, config.run, config.block_limit or config.test_limit, fraction=fraction,
                                 task=task)
        results, _, block_sections = evaluation.grid(world, defenses, config.attacks, data, config.run.seed, log,
                                                     config.seeds, folder / str(fraction))
        title = f"Patch {fraction:.0%} of the box ({len(data.labels)} held-out scenes)"
        sections[title] = evaluation.table(results, block_sections)
        blocks[str(fraction)] = results_json(results, {"test_scenes": len(data.labels)})
    return sections, blocks


@dataclass
class Judged:
    """What judging the defenders made before the report is written: the defenders and the held-out
    scenes they were judged on, the task's evaluation, the grid's results and the report's further
    sections (the blocks', the view map's), results.json's further entries (`extra`, `blocks`,
    the view map) and the seconds it took."""

    defenses: dict[str, Defense]
    data: HeldOutScenes
    evaluation: TaskEvaluation
    results: dict[str, DefenderResult]
    extra: dict
    sections: dict[str, str]
    blocks: dict[str, dict]
    views: ViewMap | None
    seconds: float


def judge(config: EvaluateConfig, trained: Trained, baselines: Baselines, cells: Path,
          log: Callable[[str], None]) -> Judged:
    """Every defender of `config` built from the trained run and baselines, judged on the held-out
    scenes: the grid, the further blocks and the sweeps the config asks for (their cells kept in
    `cells`), the view map where its defenders are evaluated."""
    judging = time.perf_counter()
    defenses = all_defenses(trained, baselines, config)
    data = evaluation_scenes(trained.world, config.run, config.test_limit, task=trained.task)
    evaluation = task_evaluation(config.run.task)
    results, extra, sections = evaluation.grid(trained.world, list(defenses.values()), config.attacks, data,
                                               config.run.seed, log, config.seeds, cells / "grid")
    block_sections, blocks = evaluate_blocks(config, list(defenses.values()), trained.task, cells / "blocks", log)
    sections |= block_sections
    if evaluation.sweeps and config.sweeping:
        extra["sweeps"] = sweeps(list(defenses.values()), data, results, config, cells / "sweeps", log)
    views = view_map([defenses[name] for name in VIEW_MAP_DEFENSES], data, config.run.dynamics) \
        if set(VIEW_MAP_DEFENSES) <= set(defenses) else None
    if views is not None:
        sections[VIEW_MAP_TITLE] = view_map_table(views)
    fusion = fusion_table(results) if config.run.task == "classification" else None  # others average no softmax
    for title, table in ((TURNING_TITLE, turning_table(results, data)), (FUSION_TITLE, fusion)):
        if table is not None:
            sections[title] = table
    return Judged(defenses, data, evaluation, results, extra, sections, blocks, views,
                  time.perf_counter() - judging)


def write_evaluation(config: EvaluateConfig, folder: Path, cells: Path, judged: Judged, trained: Trained,
                     baselines: Baselines, further: dict[str, str], seconds: dict, start: float) -> dict:
    """The report of a judged evaluation in `folder` (rank 0's job): every defender's overhead
    measured, the `further` sections (other geometries') after the judged ones, results.json
    with `seconds` and the total since `start`, the tables and figures. The outcome: the main
    table, the sections, the results and the seconds."""
    defenses, data, results, extra, views = judged.defenses, judged.data, judged.results, judged.extra, judged.views
    overhead = {name: {"parameters": parameter_count(d), **training_cost(name, trained, baselines),
                       "inference_ms": inference_ms(d, data)} for name, d in defenses.items()}
    sections = {**judged.sections, **further, "Computational overhead": overhead_table(overhead)}
    seconds = {**seconds, "total": time.perf_counter() - start}
    meta = {"task": config.run.task, "backbone": trained.backbone_metrics, **extra,
            **({"blocks": judged.blocks} if judged.blocks else {}),
            **({"view_map": asdict(views)} if views is not None else {}),
            "overhead": overhead, "baselines": baselines.metrics, "seconds": seconds, "test_scenes": len(data.labels),
            "patch_fraction": config.run.world.patch_fraction, "horizon": config.run.dynamics.horizon,
            "config": to_dict(config)}
    per_step = [name for name in config.per_step_defenders if name in results]
    table = judged.evaluation.write(folder, results, meta, sections, per_step, config.figure_attack,
                                    config.run.dynamics)
    if "rein_ead" in defenses:
        judged.evaluation.episode(defenses["rein_ead"], data, config.run.seed, folder / "episode.png")
    if views is not None:
        plot_view_map(views, folder / "view_map.png")
    if "sweeps" in extra:
        figures(defenses, data, results, extra["sweeps"], config, folder, cells)
    return {"table": table, "sections": sections, "results": results, "seconds": seconds}


def figures(defenses: dict[str, Defense], data: HeldOutScenes, results: dict, swept: dict[str, dict],
            config: EvaluateConfig, folder: Path, cells: Path) -> None:
    """The loss landscape (under the figure attack's patches kept in `cells`) and the ASR of every
    sweep, in `folder/figures`."""
    shared = load_checkpoint(cells / "grid" / "patches" / f"{config.figure_attack}.pt", "patch file", ("patches",))
    landscape_figure(defenses, data, shared["patches"], config, folder / "figures" / "loss_landscape.png")
    labels = {"patch_fraction": "patch size (share of the front-view box)", "patch_shape": "patch shape",
              "iterations": "attack iterations"}
    for key, result in swept.items():
        plot_asr_against(result["settings"], result["asr"], labels[key],
                         f"ASR under {config.figure_attack.upper()} against {labels[key]}",
                         folder / "figures" / f"asr_{key}.png",
                         {name: r.clean_accuracy * r.scenes for name, r in results.items()})
