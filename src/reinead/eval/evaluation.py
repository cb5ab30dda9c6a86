"""`reinead evaluate`: every defender against every attack, with the paper's tables and figures.

The benchmark trains what it needs (the Rein-EAD stages, reusing a demo run's checkpoints when
they were made with the same settings; the segmenters of SAC and PatchZero; DOA's backbone),
runs the defenders x attacks grid on the held-out scenes with fixed seeds (resumable, cell by
cell), sweeps patch size, patch shape and attack iterations for the figures, measures every
defender's computational overhead, and writes the report folder.
"""

from __future__ import annotations

import json
import statistics
import time
from collections.abc import Callable
from pathlib import Path

import torch
from torch import nn

from reinead.config import to_dict
from reinead.defenses.base import Defense
from reinead.defenses.registry import DEFENSES, build_defenses
from reinead.distributed import barrier, on_main, ranks
from reinead.errors import ConfigError
from reinead.eval.ablation import run_ablation
from reinead.eval.evaluate_config import EvaluateConfig
from reinead.eval.figures import loss_landscape, plot_asr_against, plot_landscape
from reinead.eval.grid import evaluate
from reinead.eval.scenes import HeldOutScenes, evaluation_scenes
from reinead.eval.tasks import task_evaluation
from reinead.io import load_checkpoint, write_json
from reinead.train.baselines import Baselines, train_baselines
from reinead.train.stages import Trained, defense_parts, reusable, train_stages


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
    lines += [f"| {name} | {row['parameters']:,} | {row['training_seconds']:.0f} | {row['training_peak_mib']:.0f} | "
              f"{row['inference_ms']:.2f} |" for name, row in rows.items()]
    return "\n".join(lines) + "\n"


def sweep(settings: tuple, scenes: Callable[[object], HeldOutScenes], attack: Callable[[object], dict],
          defenses: list[Defense], config: EvaluateConfig, folder: Path, log: Callable[[str], None]
          ) -> dict[str, list[float]]:
    """Each defender's ASR under the figure attack at every setting (its cells kept in `folder`)."""
    asr: dict[str, list[float]] = {defense.name: [] for defense in defenses}
    for setting in settings:
        results = evaluate(defenses[0].world, defenses, {config.figure_attack: attack(setting)}, scenes(setting),
                           config.run.seed, log, config.seeds, folder / str(setting))
        for name, result in results.items():
            asr[name].append(result.asr[config.figure_attack])
    return asr


def sweeps(defenses: list[Defense], data: HeldOutScenes, config: EvaluateConfig, folder: Path,
           log: Callable[[str], None]) -> dict[str, dict]:
    """ASR against patch size, patch shape and attack iterations."""
    world, params = defenses[0].world, config.attacks[config.figure_attack]
    return {
        "patch_fraction": {"settings": list(config.patch_fractions), "asr": sweep(
            config.patch_fractions, lambda f: evaluation_scenes(world, config.run, config.test_limit, fraction=f),
            lambda _: params, defenses, config, folder / "size", log)},
        "patch_shape": {"settings": list(config.patch_shapes), "asr": sweep(
            config.patch_shapes, lambda s: evaluation_scenes(world, config.run, config.test_limit, shape=s),
            lambda _: params, defenses, config, folder / "shape", log)},
        "iterations": {"settings": list(config.iterations), "asr": sweep(
            config.iterations, lambda _: data, lambda n: {**params, "steps": n}, defenses, config,
            folder / "iterations", log)},
    }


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


def check_output(folder: Path, config: EvaluateConfig, resume: bool) -> None:
    """Refuse to mix runs: an existing evaluation needs --resume and the same config."""
    saved = folder / "config.json"
    if not saved.is_file():
        return
    if not resume:
        raise ConfigError(f"{folder} already holds an evaluation: pass --resume to finish it, or choose another --out")
    if json.loads(saved.read_text()) != to_dict(config):
        raise ConfigError(f"{folder} holds an evaluation made with another config: use another --out")


def run_evaluation(config: EvaluateConfig, folder: Path, resume: bool = False, device: str = "cpu",
                   log: Callable[[str], None] = print, demo_folder: Path = Path("reports/demo")) -> dict:
    """Train what is missing, run the grid and the sweeps, write the report into `folder`."""
    check_output(folder, config, resume)
    barrier()  # every rank has checked before rank 0 writes the config
    start = time.perf_counter()
    on_main(lambda: write_json(folder / "config.json", to_dict(config)))
    if config.kind == "ablation":
        table = run_ablation(config.run, folder, config.attacks, config.test_limit, config.seeds, device, log)
        return {"table": table, "seconds": {"total": time.perf_counter() - start}}
    train_folder = demo_folder if reusable(demo_folder, config.run) else folder / "rein_ead"
    log(f"Rein-EAD stages from {train_folder}")
    trained = train_stages(config.run, train_folder, log, device)
    baselines = train_baselines(trained, config.run, config.baselines, config.defenders, folder / "checkpoints",
                                device)
    defenses = all_defenses(trained, baselines, config)
    data = evaluation_scenes(trained.world, config.run, config.test_limit, task=trained.task)
    evaluation = task_evaluation(config.run.task)
    results, extra, sections = evaluation.grid(trained.world, list(defenses.values()), config.attacks, data,
                                               config.run.seed, log, config.seeds, folder / "grid")
    if evaluation.sweeps:
        extra["sweeps"] = sweeps(list(defenses.values()), data, config, folder / "sweeps", log)
    if not ranks().main:  # rank 0 writes the report
        return {"table": "", "results": results, "seconds": {"total": time.perf_counter() - start}}
    overhead = {name: {"parameters": parameter_count(d), **training_cost(name, trained, baselines),
                       "inference_ms": inference_ms(d, data)} for name, d in defenses.items()}
    seconds = {"total": time.perf_counter() - start, "training": {**trained.seconds, **baselines.seconds}}
    meta = {"task": config.run.task, **extra, "overhead": overhead, "baselines": baselines.metrics,
            "seconds": seconds, "test_scenes": len(data.labels), "patch_fraction": config.run.world.patch_fraction,
            "horizon": config.run.dynamics.horizon, "config": to_dict(config)}
    sections["Computational overhead"] = overhead_table(overhead)
    per_step = [name for name in ("undefended", "random_movement", "rein_ead") if name in results]
    table = evaluation.write(folder, results, meta, sections, per_step, config.figure_attack, config.run.dynamics)
    if evaluation.benchmark_episode:
        evaluation.episode(defenses["rein_ead"], data, config.run.seed, folder / "episode.png")
    if not evaluation.sweeps:
        return {"table": table, "results": results, "seconds": seconds}
    swept = extra["sweeps"]
    figures = folder / "figures"
    shared = load_checkpoint(folder / "grid" / "patches" / f"{config.figure_attack}.pt", "patch file", ("patches",))
    landscape_figure(defenses, data, shared["patches"], config, figures / "loss_landscape.png")
    labels = {"patch_fraction": "patch size (share of the front-view box)", "patch_shape": "patch shape",
              "iterations": "attack iterations"}
    for key, result in swept.items():
        plot_asr_against(result["settings"], result["asr"], labels[key],
                         f"ASR under {config.figure_attack.upper()} against {labels[key]}", figures / f"asr_{key}.png",
                         {name: r.clean_accuracy * r.scenes for name, r in results.items()})
    return {"table": table, "results": results, "seconds": seconds}
