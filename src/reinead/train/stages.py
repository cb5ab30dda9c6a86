"""The training stages of a run: backbone, OAPA, offline phase, online phase (algorithm 1).

`train_stages` is what `reinead train` does and what every evaluation starts from; each stage
writes its artefact atomically into the run's checkpoint folder with the config it depends on
(`train.stage_checkpoints`), and a later run reuses what is there, so a stopped run continues at
the first stage it had not finished. `train.trained.load_trained` reads a finished run back
without training.
"""

from __future__ import annotations

import copy
import json
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
import torch

from reinead.distributed import gather, on_main, ranks
from reinead.errors import warn
from reinead.events import write_scalars
from reinead.io import write_atomically
from reinead.memory import PeakMemory
from reinead.tasks import create_task
from reinead.train.backbone import train_backbone
from reinead.train.checkpoint import Resumable, partial_every, saved_iterations
from reinead.train.oapa import PatchBank, build_patch_bank
from reinead.train.offline import train_offline
from reinead.train.online import train_online
from reinead.train.run_config import RunConfig
from reinead.train.stage_checkpoints import Checkpoints, saved_peak, saved_seconds
from reinead.train.trained import Trained, build_defender, restore_backbone
from reinead.world.world import World

RANK_SEED_STRIDE = 1000
"""Rank r of a distributed run draws its episodes from seed + r * RANK_SEED_STRIDE (rank 0: the seed)."""


def _own(saved: object) -> object:
    """This rank's entry of a per-rank list of random-generator states (older checkpoints hold one).
    A finished stage may be read by another number of processes (a single-process evaluation of
    a distributed run): ranks beyond the writers' wrap around."""
    return saved[ranks().rank % len(saved)] if isinstance(saved, list) else saved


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
    offline_state = offline_streams = None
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
            offline_streams = (copy.deepcopy(rng.bit_generator.state), generator.get_state())
    defender.eval()
    return Trained(world, task, backbone, bank, defender, backbone_metrics, seconds, offline_state, peaks,
                   offline_streams)
