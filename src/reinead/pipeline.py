"""The whole chain on one world: backbone, OAPA, offline phase, online phase, then the evaluation.

`run_pipeline` is what `reinead demo` and `reinead train` do; every stage writes its
artefact atomically into the run's checkpoint folder and a later run reuses what is there,
so a stopped run continues at the first stage it had not finished.
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np
import torch

from reinead.attacks import check_attacks
from reinead.config import apply_overrides, from_dict, load_yaml, to_dict
from reinead.defenses.base import Defense, Undefended
from reinead.defenses.random_movement import RandomMovement
from reinead.defenses.rein_ead import ReinEAD
from reinead.distributed import gather, on_main, ranks
from reinead.errors import ConfigError, check_at_least, warn
from reinead.eval.evaluate import HeldOutScenes, held_out_scenes
from reinead.eval.report import results_json
from reinead.eval.tasks import episode_figure, evaluate_task, task_table, write_task_report
from reinead.io import load_checkpoint, load_state, write_atomically
from reinead.models.backbone import Backbone, create_backbone, freeze
from reinead.models.defender import ActiveDefender, DefenderConfig
from reinead.tasks import TASKS, Task, create_task
from reinead.train.backbone import BackboneConfig, train_backbone
from reinead.train.checkpoint import Resumable, partial_every, saved_iterations
from reinead.train.oapa import OAPAConfig, PatchBank, build_patch_bank
from reinead.train.offline import OfflineConfig, train_offline
from reinead.train.online import OnlineConfig, train_online
from reinead.world.dynamics import OrbitDynamics, with_geometry
from reinead.world.patch import check_fraction
from reinead.world.world import World, WorldConfig


@dataclass(frozen=True)
class RunConfig:
    """Everything a run needs; the presets below are instances of it.

    Attributes:
        world: the objects, the image size and the patch.
        dynamics: feasible region, action bound, horizon H.
        backbone, oapa, defender, offline, online: the stages.
        attacks: registry name -> parameters, for the evaluation.
        test_limit: evaluate on N test scenes spread over the classes (None: all).
        block_fractions: patch sizes of the report's further blocks, each the same defenders
            and attacks on held-out scenes wearing a patch of that share of the front-view box
            (the first block wears `world.patch_fraction`).
        block_limit: held-out scenes of each further block, spread over the classes (None:
            test_limit's). Blocks are the demo's report; `reinead evaluate` has its patch-size
            sweep instead.
        further_geometries: names of `world.dynamics.GEOMETRIES` that the demo also trains and evaluates in
            (each a whole run of its own, in the sub-folder of its name, with its own table).
        seed: seeds everything not seeded by a stage's own config.
        task: classification, verification or detection (`reinead.tasks.TASKS`).
    """

    world: WorldConfig = field(default_factory=lambda: WorldConfig(patch_fraction=0.4))
    dynamics: OrbitDynamics = field(default_factory=lambda: with_geometry(OrbitDynamics(horizon=4), "classification"))
    backbone: BackboneConfig = field(default_factory=BackboneConfig)
    oapa: OAPAConfig = field(default_factory=OAPAConfig)
    defender: DefenderConfig = field(default_factory=DefenderConfig)
    offline: OfflineConfig = field(default_factory=OfflineConfig)
    online: OnlineConfig = field(default_factory=OnlineConfig)
    attacks: dict = field(default_factory=lambda: {"mim": {"steps": 50}, "eot": {"steps": 50, "samples": 4},
                                                   "usp": {"steps": 50, "samples": 2}})
    test_limit: int | None = None
    block_fractions: tuple[float, ...] = ()
    block_limit: int | None = None
    further_geometries: tuple[str, ...] = ()
    seed: int = 0
    task: str = "classification"

    def __post_init__(self) -> None:
        if self.task not in TASKS:
            raise ConfigError(f"unknown task {self.task!r}; choose from {', '.join(TASKS)}")
        for fraction in self.block_fractions:
            check_fraction(fraction)
        for name in self.further_geometries:
            with_geometry(self.dynamics, name)
        check_attacks(self.attacks)
        check_at_least(1, **{k: v for k, v in (("test_limit", self.test_limit), ("block_limit", self.block_limit))
                             if v is not None})


PRESETS: dict[str, RunConfig] = {
    "demo": RunConfig(world=WorldConfig(shades=3, train_instances=20, test_instances=5, patch_fraction=0.2),
                      backbone=BackboneConfig(epochs=6), online=OnlineConfig(refresh_every=20), test_limit=72,
                      further_geometries=("visible",)),
    "full": RunConfig(
        dynamics=with_geometry(OrbitDynamics(horizon=8), "classification"),
        backbone=BackboneConfig(epochs=15, views_per_instance=8),
        oapa=OAPAConfig(patches_per_instance=2),
        offline=OfflineConfig(iterations=600),
        online=OnlineConfig(iterations=500),
        attacks={"mim": {"steps": 100}, "eot": {"steps": 100, "samples": 8}, "usp": {"steps": 100, "samples": 4}},
    ),
    "paper": RunConfig(
        world=WorldConfig(shades=3, train_instances=20, test_instances=5, patch_fraction=0.2),
        backbone=BackboneConfig(epochs=6),
        offline=OfflineConfig(iterations=563, batch=128, lr=2e-4),
        online=OnlineConfig(iterations=1172, batch=128, lr=1e-4, policy_lr=1e-4, minibatches=1),
        attacks={"mim": {"steps": 200}, "eot": {"steps": 200, "samples": 8}, "usp": {"steps": 200, "samples": 4}},
        test_limit=144,
    ),
    "tiny": RunConfig(
        world=WorldConfig(classes=("mug", "car", "tree", "house"), train_instances=4, test_instances=3,
                          patch_fraction=0.4),
        dynamics=with_geometry(OrbitDynamics(horizon=2), "classification"),
        backbone=BackboneConfig(epochs=6, views_per_instance=12),
        oapa=OAPAConfig(steps=3),
        offline=OfflineConfig(iterations=20, batch=16),
        online=OnlineConfig(iterations=4, batch=16),
        attacks={"mim": {"steps": 3}, "eot": {"steps": 3, "samples": 2}, "usp": {"steps": 3, "samples": 1}},
    ),
}


@dataclass(frozen=True)
class TaskSettings:
    """What a task changes in a preset, applied before the user's settings.

    Attributes:
        geometry: the task's feasible region and per-step bound (`world.dynamics.GEOMETRIES`).
        overrides: `section.field=value` settings of the run.
        attacks: the attacks of the task's tables (None: the preset's); one the preset does not
            budget gets the preset's EoT budget.
    """

    geometry: str = "classification"
    overrides: tuple[str, ...] = ()
    attacks: tuple[str, ...] | None = None

    def budgets(self, attacks: dict[str, dict]) -> dict[str, dict]:
        """The task's attacks with the budgets of `attacks` (all of them when the task names none)."""
        if self.attacks is None:
            return attacks
        return {name: dict(attacks.get(name, attacks["eot"])) for name in self.attacks}

    def apply(self, config: RunConfig) -> RunConfig:
        config = replace(config, dynamics=with_geometry(config.dynamics, self.geometry))
        config = apply_overrides(RunConfig, config, list(self.overrides))
        return replace(config, attacks=self.budgets(config.attacks))


TASK_SETTINGS: dict[str, TaskSettings] = {
    "classification": TaskSettings(),
    "verification": TaskSettings("face", ("further_geometries=[]", "offline.r_patch=0.4", "online.r_patch=0.4",
                                          "test_limit=120")),
    "detection": TaskSettings("detection", ("further_geometries=[]", "offline.r_patch=0.4", "online.r_patch=0.4",
                                            "world.ground=true", "world.distractors=3",
                                            "world.patch_fraction=0.25", "dynamics.initial_spread=[0, 0]",
                                            "test_limit=60"),
                              ("eot", "uap", "sib", "advcat", "usp")),
}
"""Each task in the paper's region of its hyper-parameter table (`world.dynamics.GEOMETRIES`). Verification
and detection have one setting, and verification judges 120 held-out identities, so their demos
keep to their time; verification keeps the demo's horizon of 4 where the paper's Rein-EAD takes 16
steps (a budget cut: `--set dynamics.horizon=16` is the paper's). Both train on the paper's r_patch
of 0.4 (classification's is 0.8, the default). Detection scenes stand in a room among three distractors,
with the paper's 25 % patch on the side the first view sees, every episode starting at the front
view (the view whose box is the answer), and the hiding attacks of tables 5 and 6.
The room makes every render about 4.5 times dearer, so the demo judges 60 held-out scenes: all 120
of the twelve-class world took 24 minutes on 2 cores."""


"""`demo` keeps to about 20 minutes on 2 cores, two settings of 72 held-out scenes each (2 of the 5
test instances of each of the 36 classes). Beyond the paper, its online phase re-makes 128 bank
patches by USP against the current defender every 20 rounds (`online.refresh_every`): with the
OAPA bank alone the perception model soon solves every training episode at its first view and the
policy learns little (USP ASR 37.3 % against 26.5 % with the refresh, uniform random actions of the
same perception model 29.7 %); `--set online.refresh_every=0` is the paper's recipe. `paper` has
the training budgets of the paper's object classification table on the demo's world: offline 100
epochs of the 720 training scenes at batch 128 (563 steps) and lr 2e-4, online 150,000 episodes
(1,172 rounds of 128) at lr 1e-4 for every part and n = 2 updates of one step, gamma 0.95, r_patch
0.8, no refresh; its attacks run 200 iterations (the paper's 100, doubled so that the reported
figures come from attacks that stopped rising). The paper's M = 128 views per EoT step is cut to 8
and USP's trajectories to 4 (CPU time). `full` is the longer horizon (H = 8)."""


def preset(name: str) -> RunConfig:
    if name not in PRESETS:
        raise ConfigError(f"unknown preset {name!r}; choose from {', '.join(PRESETS)}")
    return PRESETS[name]


@dataclass
class Trained:
    """The artefacts of the training stages and the seconds each stage took to train (also when
    it was loaded from its checkpoint); the bank is None when a run is loaded for evaluation only."""

    world: World
    task: Task
    backbone: Backbone
    bank: PatchBank | None
    defender: ActiveDefender
    backbone_metrics: dict
    seconds: dict[str, float]


def build_defender(world: World, backbone, config: RunConfig, num_outputs: int) -> ActiveDefender:
    dynamics = config.dynamics
    return ActiveDefender(backbone.num_features, num_outputs, dynamics.max_step, tuple(dynamics.low),
                          tuple(dynamics.high), config.defender)


STAGE_SECTIONS = {
    "backbone": ("task", "seed", "world", "dynamics", "backbone"),
    "patch_bank": ("task", "seed", "world", "dynamics", "backbone", "oapa"),
    "offline": ("task", "seed", "world", "dynamics", "backbone", "oapa", "defender", "offline"),
    "online": ("task", "seed", "world", "dynamics", "backbone", "oapa", "defender", "offline", "online"),
}


class Checkpoints:
    """The run's checkpoint folder: each stage's artefact, saved atomically with the config it
    depends on inside, so a run with other settings for later stages reuses the earlier ones."""

    def __init__(self, folder: Path, config: RunConfig) -> None:
        self.folder, self.config = folder, to_dict(config)

    def path(self, name: str) -> Path:
        return self.folder / f"{name}.pt"

    def stage_config(self, stage: str) -> dict:
        """The parts of the config that the stage's result depends on."""
        return {section: self.config[section] for section in STAGE_SECTIONS[stage]}

    def load(self, name: str, stage: str) -> dict | None:
        """The stage's saved state, or None; refuses one made with other settings."""
        path = self.path(name)
        if not path.is_file():
            return None
        state = load_checkpoint(path, f"{name} checkpoint", ("config",))
        if state["config"] != self.stage_config(stage):
            raise ConfigError(f"{path} was made with another config: use another output folder or delete it")
        return state

    def save(self, name: str, stage: str, state: dict, seconds: float) -> None:
        """Save a stage's state with its config and the seconds it took to make."""
        data = {**state, "config": self.stage_config(stage), "seconds": seconds}
        write_atomically(self.path(name), lambda target: torch.save(data, target))


RANK_SEED_STRIDE = 1000
"""Rank r of a distributed run draws its episodes from seed + r * RANK_SEED_STRIDE (rank 0: the seed)."""


def _own(saved: object) -> object:
    """This rank's entry of a per-rank list of random-generator states (older checkpoints hold one).
    A finished stage may be read by another number of processes (a single-process evaluation of
    a distributed run): ranks beyond the writers' wrap around."""
    return saved[ranks().rank % len(saved)] if isinstance(saved, list) else saved


def saved_seconds(saved: dict) -> float:
    """How long a checkpointed stage took to train (NaN for checkpoints older than that record)."""
    return float(saved.get("seconds", float("nan")))


def restore_backbone(saved: dict, config: RunConfig, world: World, device: str) -> tuple[Task, Backbone, dict]:
    """The task, the frozen backbone as the defenders use it (`Task.bind`) and the backbone's
    metrics, from the backbone checkpoint's state."""
    pretraining = create_task(config.task, world)
    backbone = create_backbone(config.backbone.name, pretraining.num_outputs).to(device)
    backbone.load_state_dict(saved["state"])
    task, backbone = pretraining.bind(freeze(backbone), world)
    return task, backbone, saved["metrics"]


def perception_backbone(config: RunConfig, world: World) -> Backbone:
    """An untrained backbone of the run's architecture in the form the defenders use (`Task.bind`),
    to load a fine-tuned copy's weights into (DOA)."""
    pretraining = create_task(config.task, world)
    return pretraining.bind(create_backbone(config.backbone.name, pretraining.num_outputs), world)[1]


def trim_metrics(path: Path, checkpoints: Checkpoints) -> None:
    """Cut `metrics.jsonl` back to what the checkpoints hold, so that a resumed run, which repeats
    the iterations after its last partial checkpoint, logs none of them twice, and a run in a
    folder with a stale log starts a clean one: a finished stage keeps its lines, a phase with a
    partial checkpoint after k iterations its first k, anything else none. A torn last line (a
    kill mid-write) is dropped with a warning."""
    if not path.is_file():
        return
    done = {stage: checkpoints.path(name).is_file() for stage, name in
            (("backbone", "backbone"), ("offline", "defender_offline"), ("online", "defender_online"))}
    partial = {phase: saved_iterations(checkpoints.path(f"{phase}_partial")) for phase in ("offline", "online")}
    lines, kept = path.read_text().splitlines(), []
    for number, line in enumerate(lines, 1):
        try:
            entry = json.loads(line)
        except json.JSONDecodeError:
            warn(f"{path} line {number} is torn (a kill mid-write?): dropped")
            continue
        stage = entry.get("phase") if isinstance(entry, dict) else None
        if stage not in done or done[stage] or (stage in partial and entry.get("iteration", partial[stage])
                                                  < partial[stage]):
            kept.append(line)
    if len(kept) != len(lines):
        write_atomically(path, lambda target: target.write_text("".join(f"{line}\n" for line in kept)))


def train_stages(config: RunConfig, folder: Path, log: Callable[[str], None] = print,
                 device: str = "cpu") -> Trained:
    """Backbone, OAPA, offline and online phases; each stage reuses its checkpoint when there is one,
    and a killed phase resumes from its last partial checkpoint. The networks run on `device`;
    the renderer always runs on the CPU."""
    folder.mkdir(parents=True, exist_ok=True)
    checkpoints = Checkpoints(folder / "checkpoints", config)
    if ranks().main:
        trim_metrics(folder / "metrics.jsonl", checkpoints)

    def record(entry: dict) -> None:
        if ranks().main:
            with (folder / "metrics.jsonl").open("a") as handle:
                handle.write(json.dumps(entry) + "\n")

    torch.manual_seed(config.seed)
    world = World(config.world)
    pretraining = create_task(config.task, world)
    seconds: dict[str, float] = {}

    def made_once(name: str, stage: str, make: Callable[[], dict]) -> dict:
        """The stage's saved state; rank 0 makes and saves it first when it is missing."""
        if checkpoints.load(name, stage) is None:
            start = time.perf_counter()
            on_main(lambda: checkpoints.save(name, stage, make(), time.perf_counter() - start))
        return checkpoints.load(name, stage)

    def make_backbone() -> dict:
        made, metrics = train_backbone(world, pretraining, config.dynamics, config.backbone, record, device)
        return {"state": made.state_dict(), "metrics": metrics}

    saved = made_once("backbone", "backbone", make_backbone)
    seconds["backbone"] = saved_seconds(saved)
    task, backbone, backbone_metrics = restore_backbone(saved, config, world, device)
    log(f"backbone: clean single-view {pretraining.held_out_split} accuracy "
        f"{100 * backbone_metrics['clean_test_accuracy']:.1f} % "
        f"({seconds['backbone']:.0f} s)")
    saved = made_once("patch_bank", "patch_bank", lambda: {"bank": build_patch_bank(
        world, backbone, task, config.dynamics, config.oapa).state()})
    bank = PatchBank(**saved["bank"])
    seconds["oapa"] = saved_seconds(saved)
    log(f"OAPA: {len(bank.patches)} {bank.attack} patches, mean backbone loss {bank.losses.mean():.2f} "
        f"({seconds['oapa']:.0f} s)")

    rank = ranks().rank
    rng = np.random.default_rng(config.seed + RANK_SEED_STRIDE * rank)  # each rank its own episodes
    generator = torch.Generator().manual_seed(config.seed + RANK_SEED_STRIDE * rank)
    torch.manual_seed(config.seed)  # the same initial defender on every rank, trained or resumed
    defender = build_defender(world, backbone, config, task.num_outputs).to(device)
    for phase, train, phase_config in (("offline", train_offline, config.offline),
                                       ("online", train_online, config.online)):
        stage = time.perf_counter()
        saved = checkpoints.load(f"defender_{phase}", phase)
        if saved is None:
            partial = Resumable(checkpoints.path(f"{phase}_partial"), partial_every(phase_config.iterations),
                                checkpoints.stage_config(phase))
            train(world, backbone, defender, task, bank, config.dynamics, config.dynamics.horizon, phase_config,
                  rng, generator, record, partial)
            seconds[phase] = time.perf_counter() - stage
            state = {"state": defender.state_dict(), "rng": gather([rng.bit_generator.state]),
                     "generator": gather([generator.get_state()])}
            on_main(lambda state=state, phase=phase, partial=partial: (
                checkpoints.save(f"defender_{phase}", phase, state, seconds[phase]),
                partial.path.unlink(missing_ok=True)))
        else:
            defender.load_state_dict(saved["state"])
            rng.bit_generator.state = _own(saved["rng"])
            generator.set_state(_own(saved["generator"]))
            seconds[phase] = saved_seconds(saved)
        log(f"{phase} phase done ({seconds[phase]:.0f} s)")
    defender.eval()
    return Trained(world, task, backbone, bank, defender, backbone_metrics, seconds)


def build_defenses(trained: Trained, config: RunConfig) -> dict[str, Defense]:
    """The demo's defenders by name, all on the same frozen backbone: undefended, random movement,
    and Rein-EAD with the controls of its policy: the same perception model standing still
    (single view), moving at random (uniform actions) and sweeping to the region's edge."""
    world, task, backbone, dynamics = trained.world, trained.task, trained.backbone, config.dynamics
    defenses = [Undefended(world, backbone, task, dynamics),
                RandomMovement(world, backbone, task, dynamics, dynamics.horizon),
                ReinEAD(world, backbone, task, dynamics, trained.defender, 0, "rein_ead_single_view"),
                ReinEAD(world, backbone, task, dynamics, trained.defender, dynamics.horizon, "rein_ead_random",
                        "uniform"),
                ReinEAD(world, backbone, task, dynamics, trained.defender, dynamics.horizon, "rein_ead_sweep",
                        "sweep"),
                ReinEAD(world, backbone, task, dynamics, trained.defender, dynamics.horizon)]
    return {defense.name: defense for defense in defenses}


def evaluation_scenes(world: World, config: RunConfig, limit: int | None = None, shape: str | None = None,
                      fraction: float | None = None, task: Task | None = None) -> HeldOutScenes:
    """The run's held-out test scenes and their first views, the same for every evaluation of it,
    with the task's targets when it is given."""
    return held_out_scenes(world, config.dynamics, config.seed + 7, limit, shape, fraction, task)


def share_stages(source: Path, target: Path, config: RunConfig) -> None:
    """Copy the backbone, patch-bank and offline-phase checkpoints of the run in `source` into the
    run in `target` when they were made with the settings `config` gives those stages, so runs
    that differ only in later stages (the ablation's variants) train them once. A copied offline
    stage carries its random generators, so the online phase continues exactly as after training."""
    mine = Checkpoints(target / "checkpoints", config)
    for name, stage in (("backbone", "backbone"), ("patch_bank", "patch_bank"), ("defender_offline", "offline")):
        path = Checkpoints(source / "checkpoints", config).path(name)
        if path.is_file() and not mine.path(name).is_file() and \
                load_checkpoint(path, f"{name} checkpoint", ("config",))["config"] == mine.stage_config(stage):
            write_atomically(mine.path(name), lambda copy, path=path: copy.write_bytes(path.read_bytes()))


def reusable(folder: Path, config: RunConfig) -> bool:
    """Whether `folder` holds every training stage's checkpoint, made with this config's settings."""
    checkpoints = Checkpoints(folder / "checkpoints", config)
    stages = (("backbone", "backbone"), ("patch_bank", "patch_bank"), ("defender_offline", "offline"),
              ("defender_online", "online"))
    try:
        return all(checkpoints.load(name, stage) is not None for name, stage in stages)
    except ConfigError:
        return False


def load_trained(path: Path, device: str = "cpu") -> tuple[Trained, RunConfig]:
    """A trained run from its folder, its checkpoints folder or its defender checkpoint file,
    with the config it was trained with; nothing is trained, a missing stage is an error."""
    folder = path / "checkpoints" if (path / "checkpoints").is_dir() else path
    file = folder / "defender_online.pt" if folder.is_dir() else folder
    if not file.is_file():
        raise ConfigError(f"no defender checkpoint at {path}: give a run folder (reinead train --out, "
                          "reinead demo --out) or its checkpoints/defender_online.pt")
    saved = load_checkpoint(file, "defender checkpoint", ("config", "state"))
    config = from_dict(RunConfig, saved["config"], str(file))
    backbone_file = file.parent / "backbone.pt"
    if not backbone_file.is_file():
        raise ConfigError(f"{file} needs the backbone checkpoint beside it, {backbone_file}, which is missing")
    world = World(config.world)
    task, backbone, metrics = restore_backbone(load_checkpoint(backbone_file, "backbone checkpoint", ("state",)),
                                               config, world, device)
    defender = build_defender(world, backbone, config, task.num_outputs).to(device)
    load_state(defender, saved["state"], file, "defender checkpoint")
    return Trained(world, task, backbone, None, defender.eval(), metrics, {}), config


def evaluate_blocks(config: RunConfig, world: World, defenses: list[Defense], task: Task,
                    log: Callable[[str], None]) -> tuple[dict[str, str], dict[str, dict]]:
    """The further blocks of the report (`RunConfig.block_fractions`): each block's table as a
    report section, and its results (in results.json's shape) by patch fraction."""
    sections, blocks = {}, {}
    for fraction in config.block_fractions:
        log(f"further block: a patch of {fraction:.0%} of the box")
        data = evaluation_scenes(world, config, config.block_limit or config.test_limit, fraction=fraction,
                                 task=task)
        results, _, block_sections = evaluate_task(config.task, world, defenses, config.attacks, data,
                                                   config.seed, log)
        title = f"Patch {fraction:.0%} of the box ({len(data.labels)} held-out scenes)"
        sections[title] = task_table(config.task, results, block_sections)
        blocks[str(fraction)] = results_json(results, {"test_scenes": len(data.labels)})
    return sections, blocks


def run_pipeline(config: RunConfig, folder: Path, log: Callable[[str], None] = print, device: str = "cpu") -> dict:
    """Train what is missing in `folder/checkpoints`, evaluate, write the report into `folder`;
    each of `config.further_geometries` is a run of its own in `folder/NAME`, its table a section
    of this report."""
    start = time.perf_counter()
    trained = train_stages(config, folder, log, device)
    world = trained.world
    stage = time.perf_counter()
    named = build_defenses(trained, config)
    data = evaluation_scenes(world, config, config.test_limit, task=trained.task)
    defenses = list(named.values())
    results, extra, sections = evaluate_task(config.task, world, defenses, config.attacks, data, config.seed, log)
    block_sections, blocks = evaluate_blocks(config, world, defenses, trained.task, log)
    sections = {**sections, **block_sections}
    seconds = {**trained.seconds, "evaluation": time.perf_counter() - stage}
    for name in config.further_geometries:
        log(f"further geometry: {name} ({folder / name})")
        further = replace(config, dynamics=with_geometry(config.dynamics, name), further_geometries=())
        outcome = run_pipeline(further, folder / name, log, device)
        dynamics = further.dynamics
        sections[f"Geometry {name}: yaw {list(dynamics.yaw_range)}, pitch {list(dynamics.pitch_range)}, "
                 f"step {list(dynamics.max_step)} (own training, {folder / name})"] = outcome["table"]
        seconds[f"geometry_{name}"] = outcome["seconds"]["total"]
    seconds["total"] = time.perf_counter() - start
    meta = {"task": config.task, "backbone": trained.backbone_metrics, "patch_fraction": config.world.patch_fraction,
            "horizon": config.dynamics.horizon, "test_scenes": len(data.labels), **extra,
            **({"blocks": blocks} if blocks else {}), "seconds": seconds, "config": to_dict(config)}
    table = write_task_report(config.task, folder, results, meta, sections, dynamics=config.dynamics)
    episode_figure(named["rein_ead"], data, config.seed, folder / "episode.png")
    return {"table": table, "sections": sections, "results": results, "seconds": seconds}


def load_run_config(preset_name: str, path: Path | None, assignments: list[str], task: str | None = None
                    ) -> RunConfig:
    """A preset, then the task's settings (`TASK_SETTINGS`, with `task`), then a YAML file's
    sections on top, then `section.field=value` overrides."""
    config = preset(preset_name)
    if task is not None:
        config = TASK_SETTINGS[task].apply(replace(config, task=task))
    if path is not None:
        config = from_dict(RunConfig, load_yaml(path), str(path), config)
    return apply_overrides(RunConfig, config, assignments)
