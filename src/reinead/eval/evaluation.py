"""`reinead evaluate`: every defender against every attack, with the paper's tables and figures.

The benchmark trains what it needs (the Rein-EAD stages, reusing a demo run's checkpoints when
they were made with the same settings; the segmenters of SAC and PatchZero; DOA's backbone),
runs the defenders x attacks grid on the held-out scenes with fixed seeds (resumable, cell by
cell), sweeps patch size, patch shape and attack iterations for the figures, measures every
defender's computational overhead, and writes the report folder.
"""

from __future__ import annotations

import functools
import json
import statistics
import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np
import torch
from torch import nn

from reinead.attacks import check_attacks
from reinead.attacks.presets import QUICK
from reinead.config import apply_overrides, from_dict, load_preset, load_yaml, to_dict
from reinead.defenses.base import Defense
from reinead.defenses.registry import DEFENSES, build_defenses, check_defenses
from reinead.distributed import barrier, on_main, ranks
from reinead.errors import ConfigError, check_at_least
from reinead.eval.ablation import run_ablation
from reinead.eval.demo import evaluation_scenes
from reinead.eval.figures import loss_landscape, plot_asr_against, plot_landscape
from reinead.eval.grid import evaluate
from reinead.eval.scenes import HeldOutScenes
from reinead.eval.tasks import task_evaluation
from reinead.io import load_checkpoint, load_state, write_json
from reinead.models.backbone import freeze
from reinead.models.defender import ActiveDefender
from reinead.models.segmenter import PatchSegmenter, freeze_segmenter
from reinead.train.artefacts import Artefacts
from reinead.train.doa import DOAConfig, train_doa
from reinead.train.ead import EADConfig, train_ead
from reinead.train.run_config import RunConfig
from reinead.train.run_config import for_task as for_run_task
from reinead.train.run_config import preset as run_preset
from reinead.train.segmenter import SegmenterConfig, train_segmenter
from reinead.train.stages import (
    RUN_DEFAULTS,
    STAGE_SECTIONS,
    Trained,
    build_defender,
    defense_parts,
    perception_backbone,
    reusable,
    saved_peak,
    train_stages,
)
from reinead.world.patch import SHAPES


@dataclass(frozen=True)
class BaselinesConfig:
    """Training of the baselines: the segmenter of SAC and PZ on Gaussian-noise patches, the
    segmenter of SAC-dagger and PZ-dagger on EoT patches, DOA's fine-tuning, and EAD's phase
    (from the run's offline-phase perception model)."""

    segmenter: SegmenterConfig = field(default_factory=SegmenterConfig)
    segmenter_dagger: SegmenterConfig = field(default_factory=lambda: SegmenterConfig(patches="eot"))
    doa: DOAConfig = field(default_factory=DOAConfig)
    ead: EADConfig = field(default_factory=EADConfig)


@dataclass(frozen=True)
class EvaluateConfig:
    """Everything `reinead evaluate` runs.

    Attributes:
        run: the Rein-EAD run (world, training stages); the quick preset is the demo's.
        baselines: the passive baselines' training.
        defenders: which of `defenses.registry.DEFENSES` to evaluate, in the table's order.
        attacks: registry name -> parameters (the class defaults are the paper's settings).
        test_limit: held-out scenes evaluated, spread over the classes (None: all).
        seeds: seeds of the randomness of stochastic defenders (random movement).
        kind: "benchmark" (every defender, the tables and figures) or "ablation" (the variants
            of `reinead.eval.ablation`, which ignore `baselines`, `defenders` and the sweeps).
        figure_attack: the attack of the size, shape and iteration sweeps and the figures.
        patch_fractions: patch sizes of the size sweep (shares of the front-view box).
        patch_shapes: patch shapes of the shape sweep.
        iterations: attack iterations of the iteration sweep.
    """

    run: RunConfig = field(default_factory=lambda: run_preset("demo"))
    baselines: BaselinesConfig = field(default_factory=BaselinesConfig)
    defenders: tuple[str, ...] = tuple(DEFENSES)
    attacks: dict = field(default_factory=lambda: {name: dict(params) for name, params in QUICK.items()})
    test_limit: int | None = 36
    seeds: int = 3
    kind: str = "benchmark"
    figure_attack: str = "eot"
    patch_fractions: tuple[float, ...] = (0.1, 0.2, 0.3)
    patch_shapes: tuple[str, ...] = SHAPES
    iterations: tuple[int, ...] = (5, 10, 20, 40)

    def __post_init__(self) -> None:
        check_attacks(self.attacks)
        if self.test_limit is not None:
            check_at_least(1, test_limit=self.test_limit)
        check_defenses(self.defenders)
        if self.figure_attack not in self.attacks:
            raise ConfigError(f"figure_attack {self.figure_attack!r} must be one of the attacks run")
        if self.kind not in ("benchmark", "ablation"):
            raise ConfigError(f"unknown evaluation kind {self.kind!r}; choose from benchmark, ablation")
        if self.seeds < 1:
            raise ConfigError(f"seeds must be at least 1, got {self.seeds}")
        if self.kind == "ablation" and self.run.task != "classification":
            raise ConfigError(f"the ablation preset is classification's; it does not run {self.run.task}")


@dataclass
class Baselines:
    """The trained baselines' models, by the `DefenseParts` field each fills (those the evaluated
    defenders need), and each one's metrics, training seconds and peak MiB, by its training stage."""

    models: dict[str, nn.Module]
    metrics: dict[str, dict]
    seconds: dict[str, float]
    peak_mib: dict[str, float]


def trained_once(store: Artefacts, name: str, config: dict, train: Callable[[], tuple[nn.Module, dict]],
                 build: Callable[[], nn.Module]) -> tuple[nn.Module, dict, float, float]:
    """A baseline's model, its metrics, its training seconds and peak MiB, from the store when it
    was made with `config`, else trained (by rank 0 of a distributed run) and saved there first."""
    def make() -> dict:
        model, metrics = train()
        return {"state": model.state_dict(), "metrics": metrics}

    saved = store.made_once(name, config, make, ("state", "metrics", "seconds"))
    model = build()
    load_state(model, saved["state"], store.path(name), f"{name} checkpoint")
    return model, saved["metrics"], saved["seconds"], saved_peak(saved)


def ead_defender(trained: Trained, run: RunConfig, settings: EADConfig, device: str) -> tuple[ActiveDefender, dict]:
    """EAD's defender: the run's offline-phase defender trained further by `train.ead`, with the
    run's bank, horizon and seed."""
    if trained.offline_state is None or trained.bank is None:
        raise ConfigError("EAD trains from the run's offline phase and OAPA bank, which a loaded run lacks")
    defender = build_defender(trained.world, trained.backbone, run, trained.task.num_outputs).to(device)
    defender.load_state_dict(trained.offline_state)
    rng, generator = np.random.default_rng(run.seed), torch.Generator().manual_seed(run.seed)
    metrics = train_ead(trained.world, trained.backbone, defender, trained.task, trained.bank, run.dynamics,
                        run.dynamics.horizon, settings, rng, generator)
    return defender, metrics


def train_baselines(trained: Trained, config: EvaluateConfig, folder: Path, device: str) -> Baselines:
    """The models of the baselines among `config.defenders` (the segmenters, DOA's backbone, EAD's
    defender), trained on the run's world against its frozen backbone; each is saved with the run
    sections it builds on (the backbone's, or the offline phase's for EAD) and its own settings."""
    run, world, task, backbone = config.run, trained.world, trained.task, trained.backbone
    sections = to_dict(run)
    after = {stage: {section: sections[section] for section in STAGE_SECTIONS[stage]}
             for stage in ("backbone", "offline")}
    settings = config.baselines

    def segmenter(key: str) -> tuple:
        chosen: SegmenterConfig = getattr(settings, key)
        return (key, "backbone", lambda: train_segmenter(world, backbone, task, run.dynamics, chosen, device=device),
                lambda: PatchSegmenter(chosen.width, chosen.levels), freeze_segmenter)

    recipes = {  # stage: (the DefenseParts field, the run stage it builds on, train, build an empty one, finish)
        "segmenter": segmenter("segmenter"),
        "segmenter_dagger": segmenter("segmenter_dagger"),
        "doa": ("doa_backbone", "backbone",
                lambda: train_doa(world, backbone, task, run.dynamics, settings.doa, device=device),
                lambda: perception_backbone(run, world), freeze),
        "ead": ("ead_defender", "offline", lambda: ead_defender(trained, run, settings.ead, device),
                lambda: build_defender(world, backbone, run, task.num_outputs), lambda model: model.eval()),
    }
    needed = {stage for name in config.defenders for stage in DEFENSES[name].stages}
    models, metrics, seconds, peaks = {}, {}, {}, {}
    store = Artefacts(folder, {**RUN_DEFAULTS, **to_dict(BaselinesConfig())})
    for stage, (part, builds_on, train, build, finish) in recipes.items():
        if stage in needed:
            model, metrics[stage], seconds[stage], peaks[stage] = trained_once(
                store, stage, {**after[builds_on], stage: to_dict(getattr(settings, stage))}, train, build)
            models[part] = finish(model.to(device))
    return Baselines(models, metrics, seconds, peaks)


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
    baselines = train_baselines(trained, config, folder / "checkpoints", device)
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


PRESET_FOLDER = Path(__file__).parent / "presets" / "evaluate"
"""The evaluate presets, one YAML file each (`quick`, `standard`, `full`, `ablation`, `tiny`), every
setting that differs from `EvaluateConfig`'s defaults written beside the reason for it."""


def evaluate_config(data: dict, where: str, base: EvaluateConfig) -> EvaluateConfig:
    """`EvaluateConfig` sections of a YAML file (a preset's or the user's) on top of `base`; a `run`
    given as a name starts the run from that run preset (`train.run_config.preset`), with the
    settings of `base`'s task."""
    if isinstance(data.get("run"), str):
        run = for_run_task(run_preset(data["run"]), base.run.task)
        base, data = replace(base, run=run), {key: value for key, value in data.items() if key != "run"}
    return from_dict(EvaluateConfig, data, where, base)


@functools.cache
def evaluate_preset(name: str) -> EvaluateConfig:
    """The evaluate preset `name`: its file in `PRESET_FOLDER` on top of `EvaluateConfig`'s defaults."""
    return evaluate_config(load_preset(PRESET_FOLDER, name, "evaluate preset"), "", EvaluateConfig())


def for_task(config: EvaluateConfig, task: str) -> EvaluateConfig:
    """The evaluation of a task: its run's settings (`train.run_config.for_task`) and its attacks
    (`TaskEvaluation.budgets`)."""
    return replace(config, run=for_run_task(config.run, task), attacks=task_evaluation(task).budgets(config.attacks))


def load_evaluate_config(preset_name: str, path: Path | None, assignments: list[str],
                         task: str = "classification") -> EvaluateConfig:
    """An evaluate preset, then the task's settings (`for_task`), then a YAML file's sections on
    top, then `section.field=value` overrides (all together)."""
    config = for_task(evaluate_preset(preset_name), task)
    if path is not None:
        config = evaluate_config(load_yaml(path), str(path), config)
    return apply_overrides(EvaluateConfig, config, assignments)
