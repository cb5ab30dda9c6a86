"""The training stages of a run: backbone, OAPA, offline phase, online phase (algorithm 1).

`train_stages` is what `reinead train` does and what every evaluation starts from; each stage
writes its artefact atomically into the run's checkpoint folder with the config it depends on, and
a later run reuses what is there, so a stopped run continues at the first stage it had not
finished. `load_trained` reads a finished run back without training.
"""

from __future__ import annotations

import copy
import json
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch

from reinead.config import from_dict, to_dict
from reinead.defenses.base import Embodiment
from reinead.defenses.registry import DefenseParts
from reinead.distributed import gather, on_main, ranks
from reinead.errors import ConfigError, warn
from reinead.events import write_scalars
from reinead.io import load_checkpoint, load_state, write_atomically
from reinead.memory import PeakMemory
from reinead.models.backbone import Backbone, freeze
from reinead.models.defender import ActiveDefender
from reinead.tasks import Task, create_task
from reinead.train.artefacts import Artefacts
from reinead.train.backbone import build_backbone, train_backbone
from reinead.train.checkpoint import Resumable, partial_every, saved_iterations
from reinead.train.oapa import PatchBank, build_patch_bank
from reinead.train.offline import train_offline
from reinead.train.online import train_online
from reinead.train.run_config import RunConfig
from reinead.world.world import World


@dataclass
class Trained:
    """The artefacts of the training stages and the seconds and peak MiB each stage took to train
    (also when it was loaded from its checkpoint; NaN for checkpoints older than that record); the
    bank and the offline phase's defender weights (what EAD starts from, `train.ead`) are None when
    a run is loaded for evaluation only."""

    world: World
    task: Task
    backbone: Backbone
    bank: PatchBank | None
    defender: ActiveDefender
    backbone_metrics: dict
    seconds: dict[str, float]
    offline_state: dict | None = None
    peak_mib: dict[str, float] = field(default_factory=dict)


def defense_parts(trained: Trained, config: RunConfig, **baselines: object) -> DefenseParts:
    """What the defenders of a trained run are made of (`defenses.registry`), with the passive
    baselines' models when they were trained (segmenter, segmenter_dagger, doa_backbone)."""
    return DefenseParts(Embodiment(trained.world, trained.backbone, trained.task, config.dynamics), trained.defender,
                        **baselines)


def build_defender(world: World, backbone, config: RunConfig, num_outputs: int) -> ActiveDefender:
    dynamics = config.dynamics
    return ActiveDefender(backbone.num_features, num_outputs, dynamics.max_step, tuple(dynamics.low),
                          tuple(dynamics.high), config.defender)


STAGE_SECTIONS = {
    "backbone": ("task", "world", "dynamics", "backbone"),
    "patch_bank": ("task", "world", "dynamics", "backbone", "oapa"),
    "offline": ("task", "seed", "world", "dynamics", "pretraining_dynamics", "backbone", "oapa", "defender",
                "offline"),
    "online": ("task", "seed", "world", "dynamics", "pretraining_dynamics", "backbone", "oapa", "defender",
               "offline", "online"),
}
"""The run sections each stage depends on. The backbone and the bank are made in the pretraining
region (`RunConfig.pretraining`): their "dynamics" is that one, so a run that takes another run's
region for them (a further geometry of an evaluation) reuses that run's checkpoints. They are
seeded by their own sections (`backbone.seed`, `oapa.seed`), not by the run's seed, so runs that
differ in it alone share them."""

PRETRAINING_STAGES = ("backbone", "patch_bank")

RETIRED_SECTIONS = {"backbone": ("seed",), "patch_bank": ("seed",)}
"""The sections a stage's checkpoint was once saved with and no longer depends on (the run's seed,
in checkpoints saved before commit a5423a3): left out when an older checkpoint is compared, so it
is still reused."""


def stage_config(config: RunConfig, stage: str) -> dict:
    """The parts of the run's config that the stage's result depends on (`STAGE_SECTIONS`)."""
    sections = to_dict(config)
    if stage in PRETRAINING_STAGES:
        sections["dynamics"] = to_dict(config.pretraining)
    return {section: sections[section] for section in STAGE_SECTIONS[stage]}


RUN_DEFAULTS = to_dict(RunConfig())
"""Every section of `RunConfig` at its defaults: what a setting a checkpoint predates is taken to
have been (`train.artefacts.same_config`)."""


class Checkpoints:
    """The run's checkpoint folder, an artefact store (`train.artefacts`) whose artefacts are the
    stages, each saved with the parts of the config it depends on (`STAGE_SECTIONS`), so a run
    with other settings for later stages reuses the earlier ones."""

    def __init__(self, folder: Path, config: RunConfig) -> None:
        self.store, self.config = Artefacts(folder, RUN_DEFAULTS, RETIRED_SECTIONS), config

    def path(self, name: str) -> Path:
        return self.store.path(name)

    def stage_config(self, stage: str) -> dict:
        """The parts of the config that the stage's result depends on."""
        return stage_config(self.config, stage)

    def load(self, name: str, stage: str) -> dict | None:
        """The stage's saved state, or None; refuses one made with other settings."""
        return self.store.load(name, self.stage_config(stage))

    def save(self, name: str, stage: str, state: dict, seconds: float, peak_mib: float) -> None:
        """Save a stage's state with its config and the seconds and peak MiB it took to make."""
        self.store.save(name, self.stage_config(stage), state, seconds, peak_mib)

    def made_once(self, name: str, stage: str, make: Callable[[], dict]) -> dict:
        """The stage's saved state, made (by rank 0) and saved first when it is missing."""
        return self.store.made_once(name, self.stage_config(stage), make)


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


def saved_peak(saved: dict) -> float:
    """The peak MiB a checkpointed stage took to train (NaN for checkpoints older than that record)."""
    return float(saved.get("peak_mib", float("nan")))


def restore_backbone(saved: dict, config: RunConfig, world: World, device: str) -> tuple[Task, Backbone, dict]:
    """The task, the frozen backbone as the defenders use it (`Task.bind`) and the backbone's
    metrics, from the backbone checkpoint's state."""
    pretraining = create_task(config.task, world)
    backbone = build_backbone(config.backbone, pretraining.num_outputs).to(device)
    backbone.load_state_dict(saved["state"])
    task, backbone = pretraining.bind(freeze(backbone), world)
    return task, backbone, saved["metrics"]


def perception_backbone(config: RunConfig, world: World) -> Backbone:
    """An untrained backbone of the run's architecture in the form the defenders use (`Task.bind`),
    to load a fine-tuned copy's weights into (DOA)."""
    pretraining = create_task(config.task, world)
    return pretraining.bind(build_backbone(config.backbone, pretraining.num_outputs), world)[1]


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
    partial = {phase: saved_iterations(checkpoints.store, f"{phase}_partial") for phase in ("offline", "online")}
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

    def done(line: str) -> None:
        """Say a stage is done, and show its curves in TensorBoard (`events`)."""
        log(line)
        if ranks().main:
            write_scalars(folder / "metrics.jsonl", folder / "tensorboard" / "training")

    torch.manual_seed(config.seed)
    world = World(config.world, config.cache_capacity)
    pretraining = create_task(config.task, world)
    seconds: dict[str, float] = {}
    peaks: dict[str, float] = {}

    def make_backbone() -> dict:
        made, metrics = train_backbone(world, pretraining, config.pretraining, config.backbone, record, device)
        return {"state": made.state_dict(), "metrics": metrics}

    saved = checkpoints.made_once("backbone", "backbone", make_backbone)
    seconds["backbone"], peaks["backbone"] = saved_seconds(saved), saved_peak(saved)
    task, backbone, backbone_metrics = restore_backbone(saved, config, world, device)
    done(f"backbone: clean single-view {pretraining.held_out_split} accuracy "
        f"{100 * backbone_metrics['clean_test_accuracy']:.1f} % "
        f"({seconds['backbone']:.0f} s)")
    saved = checkpoints.made_once("patch_bank", "patch_bank", lambda: {"bank": build_patch_bank(
        world, backbone, task, config.pretraining, config.oapa).state()})
    bank = PatchBank(**saved["bank"])
    seconds["oapa"], peaks["oapa"] = saved_seconds(saved), saved_peak(saved)
    done(f"OAPA: {len(bank.patches)} {bank.attack} patches, mean backbone loss {bank.losses.mean():.2f} "
        f"({seconds['oapa']:.0f} s)")

    rank = ranks().rank
    rng = np.random.default_rng(config.seed + RANK_SEED_STRIDE * rank)  # each rank its own episodes
    generator = torch.Generator().manual_seed(config.seed + RANK_SEED_STRIDE * rank)
    torch.manual_seed(config.seed)  # the same initial defender on every rank, trained or resumed
    defender = build_defender(world, backbone, config, task.num_outputs).to(device)
    offline_state = None
    for phase, train, phase_config in (("offline", train_offline, config.offline),
                                       ("online", train_online, config.online)):
        stage = time.perf_counter()
        saved = checkpoints.load(f"defender_{phase}", phase)
        if saved is None:
            partial = Resumable(checkpoints.store, f"{phase}_partial", partial_every(phase_config.iterations),
                                checkpoints.stage_config(phase))
            with PeakMemory() as memory:
                train(world, backbone, defender, task, bank, config.dynamics, config.dynamics.horizon, phase_config,
                      rng, generator, record, partial)
            seconds[phase], peaks[phase] = time.perf_counter() - stage, memory.mib
            state = {"state": defender.state_dict(), "rng": gather([rng.bit_generator.state]),
                     "generator": gather([generator.get_state()])}
            on_main(lambda state=state, phase=phase, partial=partial: (
                checkpoints.save(f"defender_{phase}", phase, state, seconds[phase], peaks[phase]),
                partial.path.unlink(missing_ok=True)))
        else:
            defender.load_state_dict(saved["state"])
            rng.bit_generator.state = _own(saved["rng"])
            generator.set_state(_own(saved["generator"]))
            seconds[phase], peaks[phase] = saved_seconds(saved), saved_peak(saved)
        done(f"{phase} phase done ({seconds[phase]:.0f} s)")
        if phase == "offline":
            offline_state = copy.deepcopy(defender.state_dict())
    defender.eval()
    return Trained(world, task, backbone, bank, defender, backbone_metrics, seconds, offline_state, peaks)



def share_stages(source: Path, target: Path, config: RunConfig) -> None:
    """Copy the backbone, patch-bank and offline-phase checkpoints of the run in `source` into the
    run in `target` when they were made with the settings `config` gives those stages, so runs
    that differ only in later stages (the ablation's variants) train them once. A copied offline
    stage carries its random generators, so the online phase continues exactly as after training."""
    mine, theirs = Checkpoints(target / "checkpoints", config), Checkpoints(source / "checkpoints", config).store
    for name, stage in (("backbone", "backbone"), ("patch_bank", "patch_bank"), ("defender_offline", "offline")):
        path = theirs.path(name)
        if not mine.path(name).is_file() and theirs.matches(name, mine.stage_config(stage)):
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
    world = World(config.world, config.cache_capacity)
    task, backbone, metrics = restore_backbone(load_checkpoint(backbone_file, "backbone checkpoint", ("state",)),
                                               config, world, device)
    defender = build_defender(world, backbone, config, task.num_outputs).to(device)
    load_state(defender, saved["state"], file, "defender checkpoint")
    return Trained(world, task, backbone, None, defender.eval(), metrics, {}), config
