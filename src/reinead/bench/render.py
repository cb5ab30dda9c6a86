"""`reinead bench render`: full renders against raw Embree ray casting, and their backward passes."""

from __future__ import annotations

import statistics
import time
from dataclasses import dataclass

import numpy as np
import torch

from reinead.bench.timing import interleaved_medians, median_seconds
from reinead.world.raycast import worker_count, worker_pool
from reinead.world.world import World, WorldConfig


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

    def report(self) -> list[str]:
        """What `reinead bench render` prints."""
        return [f"render benchmark: batch {self.batch}, {self.image_size} x {self.image_size}, "
                f"median of {self.runs} runs, {self.threads} worker threads",
                f"  full observation      {self.seconds_per_batch * 1000:8.1f} ms per batch",
                f"  raw Embree ray cast   {self.raycast_seconds_per_batch * 1000:8.1f} ms per batch (same threads, "
                "in turn with the renders)",
                f"  observations/second   {self.observations_per_second:8.0f}",
                f"  ratio to ray casting  {self.ratio_to_raycast:8.2f}",
                f"  raw Embree, one process a core  {self.raycast_processes_seconds_per_batch * 1000:8.1f} ms per "
                f"batch (ratio {self.ratio_to_raycast_processes:.2f})",
                f"  with the patch's gradient  {self.texture_gradient_seconds_per_batch * 1000:8.1f} ms per batch",
                f"  and the camera's too       {self.camera_gradient_seconds_per_batch * 1000:8.1f} ms per batch "
                f"({self.camera_gradient_ratio:.2f} times)"]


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
