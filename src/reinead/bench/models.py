"""`reinead bench defender | attacks | training | scale`: the defender's step, an attack's gradient,
a training step, and data-parallel scaling, on untrained networks (speed does not depend on the
weights)."""

from __future__ import annotations

import time
from dataclasses import dataclass, replace
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import torch

from reinead.bench.timing import median_seconds
from reinead.progress import progress
from reinead.world.world import World, WorldConfig

if TYPE_CHECKING:
    from reinead.attacks.base import Attack, AttackTarget


@dataclass(frozen=True)
class DefenderBenchmark:
    """Figures of `bench defender`: per-step latency of Rein-EAD against its backbone alone."""

    backbone_ms_batch1: float
    defender_ms_batch1: float
    latency_ratio_batch1: float
    backbone_ms_batch64: float
    defender_ms_batch64: float
    latency_ratio_batch64: float
    step_ms_by_t: list[float]
    prefix_ms_by_t: list[float]
    runs: int

    def report(self) -> list[str]:
        """What `reinead bench defender` prints."""
        lines = [f"defender benchmark: median of {self.runs} runs, untrained weights"]
        for batch in (1, 64):
            backbone, both = getattr(self, f"backbone_ms_batch{batch}"), getattr(self, f"defender_ms_batch{batch}")
            lines.append(f"  batch {batch:2d}: backbone {backbone:7.2f} ms, backbone + defender step {both:7.2f} ms, "
                         f"ratio {both / backbone:.2f}")
        return [*lines, "  step t with the cache (ms):   " + " ".join(f"{v:.2f}" for v in self.step_ms_by_t[::4]),
                "  prefix 0..t without it (ms):  " + " ".join(f"{v:.2f}" for v in self.prefix_ms_by_t[::4])]


def bench_defender(runs: int = 21, steps: int = 32, image_size: int = 64) -> DefenderBenchmark:
    """Latency of one step: backbone features, then the transformer step with its key/value cache
    and the heads, against the backbone alone (untrained weights: speed does not depend on them).
    Also the cost of step t with the cache against re-running the whole prefix without it."""
    from reinead.models.backbone import SmallCNN, freeze
    from reinead.models.defender import ActiveDefender, DefenderConfig
    from reinead.models.transformer import TransformerConfig

    backbone = freeze(SmallCNN(12))
    config = DefenderConfig(transformer=TransformerConfig(max_steps=steps))
    defender = ActiveDefender(backbone.num_features, 12, (10.0, 10.0), (-35.0, 0.0), (35.0, 30.0), config).eval()
    figures = {}
    with torch.no_grad():
        for batch in (1, 64):
            images = torch.rand(batch, 3, image_size, image_size)
            state, action = torch.zeros(batch, 2), torch.zeros(batch, 2)
            alone = median_seconds(lambda images=images: backbone.forward_features(images), runs)
            _, cache = defender.step(backbone.forward_features(images), state, action)

            def both(images=images, state=state, action=action, cache=cache):
                defender.step(backbone.forward_features(images), state, action, cache)

            full = median_seconds(both, runs)
            figures[batch] = (1000 * alone, 1000 * full, full / alone)
        features = torch.rand(64, steps, backbone.num_features)
        states, actions = torch.zeros(64, steps, 2), torch.zeros(64, steps, 2)
        step_ms, prefix_ms, cache = [], [], None
        for t in range(steps):
            timed_cache = cache
            step_ms.append(1000 * median_seconds(
                lambda t=t, c=timed_cache: defender.step(features[:, t], states[:, t], actions[:, t], c), 5))
            prefix_ms.append(1000 * median_seconds(
                lambda t=t: defender(features[:, :t + 1], states[:, :t + 1], actions[:, :t + 1]), 5))
            _, cache = defender.step(features[:, t], states[:, t], actions[:, t], cache)
    return DefenderBenchmark(*figures[1], *figures[64], step_ms, prefix_ms, runs)


def untrained(train_instances: int, test_instances: int, horizon: int) -> tuple:
    """World, dynamics, task, frozen backbone and defender, untrained and seeded (speed and memory
    do not depend on the weights), on a world of all classes: what the benchmarks time."""
    from reinead.models.backbone import SmallCNN, freeze
    from reinead.models.defender import ActiveDefender
    from reinead.tasks import Classification
    from reinead.world.dynamics import OrbitDynamics

    torch.manual_seed(0)
    world = World(WorldConfig(train_instances=train_instances, test_instances=test_instances))
    dynamics = OrbitDynamics(horizon=horizon)
    task = Classification(len(world.class_names))
    backbone = freeze(SmallCNN(task.num_outputs))
    defender = ActiveDefender(backbone.num_features, task.num_outputs, dynamics.max_step, tuple(dynamics.low),
                              tuple(dynamics.high))
    return world, dynamics, task, backbone, defender


@dataclass(frozen=True)
class AttackBenchmark:
    """Figures of `bench attacks`: the full-pipeline attack's memory with and without gradient
    checkpointing, EoT's over `eot_views` views of `eot_scenes` scenes with their graphs kept and
    recomputed (`attacks.ascent.VIEWS_IN_MEMORY`), and the seconds one iteration of every attack
    takes."""

    batch: int
    horizon: int
    peak_mib_plain: float
    peak_mib_checkpointing: float
    seconds_plain: float
    seconds_checkpointing: float
    eot_scenes: int
    eot_views: int
    peak_mib_eot: dict[str, float]
    seconds_eot: dict[str, float]
    seconds_per_iteration: dict[str, float]

    def eot_summary(self) -> str:
        """The EoT gradient's peak memory and seconds, kept and recomputed, in one line."""
        costs = "; ".join(f"{kind} {mib:7.0f} MiB {self.seconds_eot[kind]:6.2f} s"
                          for kind, mib in self.peak_mib_eot.items())
        return f"EoT over {self.eot_views} views of {self.eot_scenes} scenes, one gradient: {costs}"

    def report(self) -> list[str]:
        """What `reinead bench attacks` prints."""
        return [f"attack benchmark: batch {self.batch}, untrained Rein-EAD",
                f"  full pipeline, H = {self.horizon}, one gradient: plain {self.peak_mib_plain:7.0f} MiB "
                f"{self.seconds_plain:6.2f} s; checkpointing {self.peak_mib_checkpointing:7.0f} MiB "
                f"{self.seconds_checkpointing:6.2f} s",
                f"  {self.eot_summary()}", "  seconds per iteration (quick preset, H = 4):",
                *(f"    {name:14s} {seconds:8.3f}" for name, seconds in self.seconds_per_iteration.items())]


def _bench_target(batch: int, horizon: int):
    """An untrained Rein-EAD (speed and memory do not depend on the weights) on `batch` test
    scenes of a small world of all classes, and its attack target."""
    from reinead.attacks import AttackTarget
    from reinead.defenses.base import Embodiment
    from reinead.defenses.rein_ead import ReinEAD

    world, dynamics, task, backbone, defender = untrained(4, max(1, -(-batch // 12)), horizon)
    defender = defender.eval().requires_grad_(False)
    defense = ReinEAD(Embodiment(world, backbone, task, dynamics), defender, horizon)
    scenes = [world.scene("test", i) for i in range(batch)]
    labels = torch.from_numpy(world.library.labels("test")[:batch])
    states = dynamics.initial_states(np.random.default_rng(0), batch)
    return AttackTarget(defense, scenes, labels, states, world.patch_mask(), torch.Generator().manual_seed(0))


def gradient_cost(attack: Attack, target: AttackTarget) -> tuple[float, float]:
    """Peak MiB and seconds of one gradient of the attack's objective on random patches, after a
    pass without gradient that builds the scenes' ray casters; run it in a fresh process so that
    no earlier work has raised the memory the measurement starts from."""
    from reinead.memory import PeakMemory

    patches = torch.rand(len(target.scenes), 3, 32, 32)
    with torch.no_grad():
        attack.objective(target, patches)
    start = time.perf_counter()
    with PeakMemory() as memory:
        leaf = patches.clone().requires_grad_(True)
        torch.autograd.grad(attack.objective(target, leaf).sum(), leaf)
    return memory.mib, time.perf_counter() - start


def pipeline_iteration(batch: int, horizon: int, checkpointing: bool) -> tuple[float, float]:
    """`gradient_cost` of the full pipeline at `horizon` steps, with or without checkpointing."""
    from reinead.attacks import create_attack

    return gradient_cost(create_attack("full_pipeline", checkpointing=checkpointing), _bench_target(batch, horizon))


def eot_iteration(batch: int, views: int, recomputed: bool) -> tuple[float, float]:
    """`gradient_cost` of EoT over `views` views, their graphs kept or recomputed in the backward
    pass (the horizon does not matter: EoT attacks the backbone)."""
    from reinead.attacks import ascent, create_attack

    ascent.VIEWS_IN_MEMORY = 0 if recomputed else batch * views
    return gradient_cost(create_attack("eot", samples=views), _bench_target(batch, 4))


def bench_attacks(batch: int = 16, horizon: int = 8, iterations: int = 2, eot_scenes: int = 16,
                  eot_views: int = 128) -> AttackBenchmark:
    """Memory of the full-pipeline attack at `horizon` steps and of EoT over `eot_views` views
    (the paper's M) of `eot_scenes` scenes (kept, about 2 GiB; each case in its own process), then
    seconds per iteration of every attack with its quick preset, at horizon 4."""
    import multiprocessing

    from reinead.attacks import ATTACKS, create_attack
    from reinead.attacks.presets import preset_parameters
    from reinead.train.surrogate import hand_surrogate

    with multiprocessing.get_context("spawn").Pool(1, maxtasksperchild=1) as pool:
        plain, checkpointed = (pool.apply(pipeline_iteration, (batch, horizon, flag)) for flag in (False, True))
        eot = {kind: pool.apply(eot_iteration, (eot_scenes, eot_views, kind == "recomputed"))
               for kind in ("kept", "recomputed")}
    target = _bench_target(batch, 4)
    seconds = {}
    for name in progress(sorted(ATTACKS), "attacks"):
        params = preset_parameters("quick", name)
        if ATTACKS[name].threat == "query":
            params["queries"] = iterations * (params["samples"] + 1) + 1
        elif name != "fgsm":
            params["steps"] = iterations
        attack = hand_surrogate(create_attack(name, **params), target.defense)  # training outside the timing
        result = attack.run(target)
        seconds[name] = result.cost.seconds / max(1, result.cost.iterations)
    return AttackBenchmark(batch, horizon, plain[0], checkpointed[0], plain[1], checkpointed[1], eot_scenes, eot_views,
                           {kind: mib for kind, (mib, _) in eot.items()},
                           {kind: second for kind, (_, second) in eot.items()}, seconds)


@dataclass(frozen=True)
class TrainingBenchmark:
    """Figures of `bench training`: one training step of Rein-EAD's online phase (a roll-out
    without gradients, then PPO and J_percep on the recorded episodes) against one of EAD's
    (a roll-out that keeps the graph through every render, backpropagated through the camera):
    the paper's comparison of their training cost and memory (appendix C.6)."""

    batch: int
    horizon: int
    runs: int
    seconds_per_step: dict[str, float]
    peak_mib: dict[str, float]
    ead_to_rein_ead_seconds: float

    def report(self) -> list[str]:
        """What `reinead bench training` prints."""
        labels = (("rein_ead", "Rein-EAD online round (PPO)"), ("ead", "EAD step (through the camera)"))
        return [f"training benchmark: batch {self.batch}, H = {self.horizon}, median of {self.runs} steps, "
                "untrained networks, each in its own process",
                *(f"  {label:32s} {self.seconds_per_step[kind]:7.2f} s  peak {self.peak_mib[kind]:7.0f} MiB"
                  for kind, label in labels),
                f"  EAD / Rein-EAD seconds: {self.ead_to_rein_ead_seconds:.2f}"]


def training_step(kind: str, batch: int, horizon: int, runs: int) -> tuple[float, float]:
    """Peak MiB above the start and median seconds of one step of `kind` ("rein_ead": an online
    round, "ead": an EAD step) on untrained networks (speed and memory do not depend on the
    weights) of the default world; run it in a fresh process so that no earlier work has raised
    the memory the measurement starts from."""
    from reinead.memory import PeakMemory
    from reinead.train.ead import EADConfig, train_ead
    from reinead.train.online import OnlineConfig, train_online

    world, dynamics, task, backbone, defender = untrained(max(1, -(-batch // 12)), 1, horizon)
    rng, generator = np.random.default_rng(0), torch.Generator().manual_seed(0)
    train, config = {"rein_ead": (train_online, OnlineConfig(iterations=1, batch=batch)),
                     "ead": (train_ead, EADConfig(iterations=1, batch=batch))}[kind]

    def step() -> None:
        train(world, backbone, defender, task, None, dynamics, horizon, config, rng, generator)

    step()  # builds the scenes' ray casters before measuring
    with PeakMemory() as memory:
        seconds = median_seconds(step, runs)
    return memory.mib, seconds


def bench_training(batch: int = 64, horizon: int = 4, runs: int = 5) -> TrainingBenchmark:
    """Seconds (median of `runs`) and peak memory of a Rein-EAD online round and of an EAD step,
    each in its own process, at the demo's batch and horizon."""
    import multiprocessing

    figures = {}
    with multiprocessing.get_context("spawn").Pool(1, maxtasksperchild=1) as pool:
        for kind in ("rein_ead", "ead"):
            figures[kind] = pool.apply(training_step, (kind, batch, horizon, runs))
    seconds = {kind: value[1] for kind, value in figures.items()}
    return TrainingBenchmark(batch, horizon, runs, seconds, {kind: value[0] for kind, value in figures.items()},
                             seconds["ead"] / seconds["rein_ead"])


@dataclass(frozen=True)
class ScaleBenchmark:
    """Figures of `bench scale`: offline-phase episodes per second with 1 and 2 processes."""

    iterations: int
    batch: int
    horizon: int
    episodes_per_second: dict[int, float]
    speedup: float

    def report(self) -> list[str]:
        """What `reinead bench scale` prints."""
        return [f"scale benchmark: offline phase, {self.iterations} iterations of {self.batch} episodes, "
                f"H = {self.horizon}, gloo on this machine's CPU cores",
                *(f"  {size} process{'es' if size > 1 else ''}: {rate:7.1f} episodes per second"
                  for size, rate in self.episodes_per_second.items()),
                f"  speed-up with 2 processes: {self.speedup:.2f}"]


def _scale_worker(rank: int, size: int, port: int, iterations: int, batch: int, horizon: int, out: str) -> None:
    """One rank of `bench_scale`: untrained networks (speed does not depend on the weights)."""
    import os

    import torch.distributed as dist

    from reinead.train.offline import OfflineConfig, train_offline

    os.environ.update(MASTER_ADDR="127.0.0.1", MASTER_PORT=str(port), LOCAL_WORLD_SIZE=str(size))
    torch.set_num_threads(max(1, (os.cpu_count() or 1) // size))  # as torchrun does: the cores shared out
    if size > 1:
        dist.init_process_group("gloo", rank=rank, world_size=size)
    world, dynamics, task, backbone, defender = untrained(4, 1, horizon)
    config = OfflineConfig(iterations=iterations, batch=batch, r_patch=0.0)

    def run(count: int) -> None:
        train_offline(world, backbone, defender, task, None, dynamics, horizon, replace(config, iterations=count),
                      np.random.default_rng(rank), torch.Generator().manual_seed(rank))

    run(1)  # builds the scenes' ray casters
    start = time.perf_counter()
    run(iterations)
    seconds = time.perf_counter() - start
    if rank == 0:
        with open(out, "w") as handle:
            handle.write(str(iterations * batch / seconds))
    if size > 1:
        dist.destroy_process_group()


def bench_scale(iterations: int = 5, batch: int = 64, horizon: int = 4) -> ScaleBenchmark:
    """Episodes per second of the offline phase (random-policy roll-outs, then the update with
    its gradient all-reduce) with 1 and 2 gloo processes, the global batch dealt out across them."""
    import socket
    import tempfile

    import torch.multiprocessing as mp

    rates = {}
    for size in (1, 2):
        with socket.socket() as probe, tempfile.NamedTemporaryFile() as out:
            probe.bind(("127.0.0.1", 0))
            port = probe.getsockname()[1]
            probe.close()
            mp.spawn(_scale_worker, (size, port, iterations, batch, horizon, out.name), nprocs=size)
            rates[size] = float(Path(out.name).read_text())
    return ScaleBenchmark(iterations, batch, horizon, rates, rates[2] / rates[1])
