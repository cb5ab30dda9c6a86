"""Benchmarks that print figures: `reinead bench render | defender | attacks | training | scale | memory`.

Speed targets live here, not in the tests: a benchmark reports medians of repeated runs
measured in one process, and the ratio of two costs measured side by side.
"""

from __future__ import annotations

import statistics
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
import torch

from reinead.progress import progress
from reinead.world.raycast import worker_count, worker_pool
from reinead.world.world import World, WorldConfig


def median_seconds(work: Callable[[], object], runs: int) -> float:
    """Median wall time of `runs` calls of `work`, after one warm-up call."""
    work()
    times = []
    for _ in range(runs):
        start = time.perf_counter()
        work()
        times.append(time.perf_counter() - start)
    return statistics.median(times)


def interleaved_medians(works: Sequence[Callable[[], object]], runs: int) -> list[float]:
    """Median wall times of `works` called in turn, `runs` rounds after a warm-up round: a ratio
    of two of them compares calls made side by side, while the machine's speed drifts."""
    for work in works:
        work()
    times: list[list[float]] = [[] for _ in works]
    for _ in range(runs):
        for work, spent in zip(works, times, strict=True):
            start = time.perf_counter()
            work()
            spent.append(time.perf_counter() - start)
    return [statistics.median(spent) for spent in times]


@dataclass(frozen=True)
class RenderBenchmark:
    """Figures of `bench render`. The ray casting is timed twice: on the renderer's thread pool,
    in turn with the renders, and in one process a core, alone (`raycast_processes`): the most
    this machine's cores cast, no interpreter or cache shared with a render."""

    batch: int
    image_size: int
    runs: int
    threads: int
    seconds_per_batch: float
    raycast_seconds_per_batch: float
    observations_per_second: float
    ratio_to_raycast: float
    raycast_processes_seconds_per_batch: float
    ratio_to_raycast_processes: float
    texture_gradient_seconds_per_batch: float
    camera_gradient_seconds_per_batch: float
    camera_gradient_ratio: float


def _bench_batch(batch: int, image_size: int, seed: int) -> tuple[World, list, np.ndarray, torch.Tensor]:
    """The render benchmark's world, scenes, camera states and patch textures (the same in every
    process that builds them)."""
    world = World(WorldConfig(image_size=image_size, train_instances=max(1, batch // 12 + 1)))
    rng = np.random.default_rng(seed)
    indices = rng.choice(world.num_scenes("train"), size=batch, replace=batch > world.num_scenes("train"))
    scenes = [world.scene("train", int(i)) for i in indices]
    states = np.stack([rng.uniform(-35, 35, batch), rng.uniform(0, 30, batch)], axis=1)
    textures = torch.rand(batch, 3, world.config.patch_texture_size, world.config.patch_texture_size,
                          generator=torch.Generator().manual_seed(seed))
    return world, scenes, states, textures


def _cast_rounds(batch: int, image_size: int, seed: int, rows: range, rounds: int, barrier, results) -> None:
    """One process's share of `raycast_in_processes`: its rows' rays, cast `rounds` times, each
    round started with the other processes."""
    world, scenes, states, _ = _bench_batch(batch, image_size, seed)
    origins, directions = world.camera.rays(states)

    def cast() -> None:
        for row in rows:
            scenes[row].geometry.caster.cast(origins[row], directions[row])

    cast()  # builds the Embree scenes
    times = []
    for _ in range(rounds):
        barrier.wait()
        start = time.perf_counter()
        cast()
        times.append(time.perf_counter() - start)
    results.put(times)


def raycast_in_processes(batch: int, image_size: int, seed: int, runs: int) -> float:
    """Seconds a batch's raw ray casting takes on every core, one process each (so no lock of the
    interpreter is shared): the median over rounds of the slowest process."""
    import multiprocessing

    workers = worker_count()
    context = multiprocessing.get_context("spawn")
    barrier, results = context.Barrier(workers), context.Queue()
    processes = [context.Process(target=_cast_rounds, args=(batch, image_size, seed, range(k, batch, workers), runs,
                                                            barrier, results)) for k in range(workers)]
    for process in processes:
        process.start()
    times = [results.get() for _ in processes]
    for process in processes:
        process.join()
    return statistics.median(max(round_times) for round_times in zip(*times, strict=True))


def bench_render(batch: int = 64, image_size: int = 64, runs: int = 7, seed: int = 0) -> RenderBenchmark:
    """Observations per second of full renders (rays, Embree, interpolation, textures, patch)
    against raw Embree ray casting of the same rays, on the same thread pool (timed in turn with
    the renders) and in one process a core; and the cost of a render and its backward pass to the
    patch textures, alone and with the camera states too (`camera_gradient`)."""
    world, scenes, states, textures = _bench_batch(batch, image_size, seed)
    origins, directions = world.camera.rays(states)

    def render() -> None:
        with torch.no_grad():
            world.render(scenes, states, textures)

    def raycast() -> None:
        list(worker_pool().map(lambda i: scenes[i].geometry.caster.cast(origins[i], directions[i]), range(batch)))

    def backward(camera: bool) -> None:
        patches = textures.clone().requires_grad_(True)
        moving = torch.tensor(states, requires_grad=True) if camera else states
        world.render(scenes, moving, patches, camera_gradient=camera).image.sum().backward()

    full, raw = interleaved_medians([render, raycast], runs)
    processes = raycast_in_processes(batch, image_size, seed, runs)
    texture, camera = (median_seconds(lambda camera=camera: backward(camera), runs) for camera in (False, True))
    return RenderBenchmark(batch, image_size, runs, worker_count(), full, raw, batch / full, full / raw, processes,
                           full / processes, texture, camera, camera / texture)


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
    return DefenderBenchmark(*figures[1], *figures[64], step_ms, prefix_ms)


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
    checkpointing, and the seconds one iteration of every attack takes."""

    batch: int
    horizon: int
    peak_mib_plain: float
    peak_mib_checkpointing: float
    seconds_plain: float
    seconds_checkpointing: float
    seconds_per_iteration: dict[str, float]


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


def pipeline_iteration(batch: int, horizon: int, checkpointing: bool) -> tuple[float, float]:
    """Peak MiB and seconds of one full-pipeline gradient; run it in a fresh process so that no
    earlier work has raised the memory the measurement starts from."""
    from reinead.attacks import create_attack
    from reinead.memory import PeakMemory

    target = _bench_target(batch, horizon)
    attack = create_attack("full_pipeline", checkpointing=checkpointing)
    patches = torch.rand(batch, 3, 32, 32)
    with torch.no_grad():
        attack.objective(target, patches)  # builds the scenes' ray casters before measuring
    start = time.perf_counter()
    with PeakMemory() as memory:
        leaf = patches.clone().requires_grad_(True)
        torch.autograd.grad(attack.objective(target, leaf).sum(), leaf)
    return memory.mib, time.perf_counter() - start


def bench_attacks(batch: int = 16, horizon: int = 8, iterations: int = 2) -> AttackBenchmark:
    """Memory of the full-pipeline attack at `horizon` steps (each case in its own process),
    then seconds per iteration of every attack with its quick preset, at horizon 4."""
    import multiprocessing

    from reinead.attacks import ATTACKS, create_attack
    from reinead.attacks.presets import preset_parameters
    from reinead.train.surrogate import hand_surrogate

    with multiprocessing.get_context("spawn").Pool(1, maxtasksperchild=1) as pool:
        plain, checkpointed = (pool.apply(pipeline_iteration, (batch, horizon, flag)) for flag in (False, True))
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
    return AttackBenchmark(batch, horizon, plain[0], checkpointed[0], plain[1], checkpointed[1], seconds)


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


@dataclass(frozen=True)
class MemoryBenchmark:
    """Figures of `bench memory`: resident memory (MiB) after each block of distinct scenes
    rendered, with the world's caches bounded and unbounded."""

    scenes: int
    capacity: int
    checkpoints: list[int]
    bounded_mib: list[float]
    unbounded_mib: list[float]


def resident_mib() -> float:
    """This process's resident memory now (Linux's /proc), in MiB."""
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024
    return float("nan")


def bench_memory(scenes: int = 480, capacity: int = 64, every: int = 80) -> MemoryBenchmark:
    """Walk through `scenes` distinct patched scenes of the demo's world (36 classes), rendering
    each once, as a long evaluation or training does, and record resident memory every `every`
    scenes: with the caches bounded to `capacity`, then (in a fresh world) with room for all.
    Each walk runs in its own world after a collection, so the two do not share what they built."""
    import gc

    config = WorldConfig(shades=3, train_instances=20, test_instances=5, patch_fraction=0.2)
    texture = torch.rand(3, config.patch_texture_size, config.patch_texture_size)
    figures = {}
    for label, room in (("bounded", capacity), ("unbounded", 10 * scenes)):
        gc.collect()
        world = World(config, cache_capacity=room)
        readings = []
        for index in progress(range(scenes), f"memory, {label} caches"):
            with torch.no_grad():
                world.render([world.scene("train", index)], np.zeros((1, 2)), texture)
            if (index + 1) % every == 0:
                readings.append(resident_mib())
        figures[label] = readings
        del world
    return MemoryBenchmark(scenes, capacity, list(range(every, scenes + 1, every)), figures["bounded"],
                           figures["unbounded"])
