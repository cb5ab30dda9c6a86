"""`reinead bench render`: full renders against raw Embree ray casting, and their backward passes."""

from __future__ import annotations

import os
import statistics
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
import torch

from reinead.bench.timing import interleaved_medians, median_seconds
from reinead.world.raycast import WORKER_PREFIX, map_shares, worker_count
from reinead.world.world import EMBEDDED, World, WorldConfig


@dataclass(frozen=True)
class RenderBenchmark:
    """Figures of `bench render`. The ray casting is timed twice, both in turn with the renders:
    on the renderer's thread pool, and in one process a core (`raycast_processes`, the rounds
    started and waited for by the benchmark, the processes idle meanwhile): the most this
    machine's cores cast, no interpreter or cache shared with a render. A render's CPU is
    split by thread (`cpu_by_thread`, None off Linux): the calling one, the pool's workers, and the
    others, where torch's OpenMP workers spin after each parallel region (docs/results.md)."""

    batch: int
    image_size: int
    source: str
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
    cpu_main_seconds_per_batch: float | None
    cpu_workers_seconds_per_batch: float | None
    cpu_other_seconds_per_batch: float | None

    def report(self) -> list[str]:
        """What `reinead bench render` prints."""
        cpu = [self.cpu_main_seconds_per_batch, self.cpu_workers_seconds_per_batch, self.cpu_other_seconds_per_batch]
        main, workers, other = ("n/a" if value is None else f"{value * 1000:.1f}" for value in cpu)
        return [f"render benchmark: batch {self.batch}, {self.image_size} x {self.image_size}, world {self.source}, "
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
                f"({self.camera_gradient_ratio:.2f} times)",
                f"  CPU per batch: main thread {main} ms, render workers {workers}, other threads {other} "
                "(torch's OpenMP workers among them)"]


def thread_cpu_seconds() -> dict[int, float] | None:
    """CPU seconds (user and system) each thread of this process has spent, by native thread id,
    from Linux's /proc; None where there is none."""
    tasks = Path("/proc/self/task")
    if not tasks.is_dir():
        return None
    tick, spent = os.sysconf("SC_CLK_TCK"), {}
    for task in tasks.iterdir():
        try:
            fields = (task / "stat").read_text().rsplit(")", 1)[1].split()
        except OSError:  # the thread ended meanwhile
            continue
        spent[int(task.name)] = (int(fields[11]) + int(fields[12])) / tick
    return spent


def cpu_by_thread(work: Callable[[], object], runs: int) -> tuple[float | None, float | None, float | None]:
    """CPU seconds a call of `work` spends on the calling thread, on the render pool's workers and on
    every other thread of the process, over `runs` calls (the clock ticks in hundredths of a second,
    so enough calls to make that small); None each where /proc is missing."""
    before = thread_cpu_seconds()
    for _ in range(runs):
        work()
    after = thread_cpu_seconds()
    if before is None or after is None:
        return None, None, None
    spent = {thread: seconds - before.get(thread, 0.0) for thread, seconds in after.items()}
    main = threading.get_native_id()
    workers = {t.native_id for t in threading.enumerate() if t.name.startswith(WORKER_PREFIX)}
    shares = (spent.get(main, 0.0), sum(spent.get(t, 0.0) for t in workers),
              sum(s for t, s in spent.items() if t != main and t not in workers))
    return shares[0] / runs, shares[1] / runs, shares[2] / runs


def _bench_batch(batch: int, image_size: int, seed: int, source: str) -> tuple[World, list, np.ndarray, torch.Tensor]:
    """The render benchmark's world (`source`: embedded or a mesh folder), scenes, camera states and
    patch textures (the same in every process that builds them)."""
    config = WorldConfig(image_size=image_size, source=source)
    world = World(config if source != EMBEDDED else replace(config, train_instances=max(1, batch // 12 + 1)))
    rng = np.random.default_rng(seed)
    indices = rng.choice(world.num_scenes("train"), size=batch, replace=batch > world.num_scenes("train"))
    scenes = [world.scene("train", int(i)) for i in indices]
    states = np.stack([rng.uniform(-35, 35, batch), rng.uniform(0, 30, batch)], axis=1)
    textures = torch.rand(batch, 3, world.config.patch_texture_size, world.config.patch_texture_size,
                          generator=torch.Generator().manual_seed(seed))
    return world, scenes, states, textures


def _cast_rounds(batch: int, image_size: int, seed: int, source: str, rows: range, start, end, stop, results
                 ) -> None:
    """One process's share of `CastingProcesses`: its rows' rays, cast once a round, each round
    begun and ended with the other processes and the benchmark's own process, until `stop` is set."""
    world, scenes, states, _ = _bench_batch(batch, image_size, seed, source)
    origins, directions = world.camera.rays(states)

    def cast() -> None:
        for row in rows:
            scenes[row].geometry.caster.cast(origins[row], directions[row])

    cast()  # builds the Embree scenes
    times = []
    while True:
        start.wait()
        if stop.is_set():
            break
        began = time.perf_counter()
        cast()
        times.append(time.perf_counter() - began)
        end.wait()
    results.put(times)


class CastingProcesses:
    """A batch's raw ray casting on every core, one process each (so no lock of the interpreter is
    shared): the physical limit. Each `cast` is one round, the processes started together and
    waited for, so that the benchmark can time it in turn with its renders while the machine's
    speed drifts; `seconds` is the median over rounds of the slowest process, by its own clock."""

    def __init__(self, batch: int, image_size: int, seed: int, source: str) -> None:
        import multiprocessing

        workers = worker_count()
        context = multiprocessing.get_context("spawn")
        # A timeout turns a process that died into an error here rather than a wait without end.
        self._start, self._end = (context.Barrier(workers + 1, timeout=300) for _ in range(2))
        self._stop, self._results = context.Event(), context.Queue()
        self._processes = [context.Process(target=_cast_rounds, args=(
            batch, image_size, seed, source, range(k, batch, workers), self._start, self._end, self._stop,
            self._results),
            daemon=True) for k in range(workers)]  # daemons: a benchmark that fails does not wait for them
        for process in self._processes:
            process.start()

    def cast(self) -> None:
        """One round: every process casts its share of the batch once."""
        self._start.wait()
        self._end.wait()

    def seconds(self) -> float:
        """Stop the processes; the median round (the first, a warm-up, left out)."""
        self._stop.set()
        self._start.wait()
        times = [self._results.get() for _ in self._processes]
        for process in self._processes:
            process.join()
        return statistics.median(max(round_times) for round_times in list(zip(*times, strict=True))[1:])


CPU_RUNS = 30
"""Renders over which `bench render` splits the CPU by thread (a clock tick, 10 ms, is 0.33 ms a batch)."""


def bench_render(batch: int = 64, image_size: int = 64, runs: int = 7, seed: int = 0, source: str = EMBEDDED
                 ) -> RenderBenchmark:
    """Observations per second of full renders (rays, Embree, interpolation, textures, patch)
    against raw Embree ray casting of the same rays, on the same thread pool and in one process a
    core (both timed in turn with the renders); and the cost of a render and its backward pass to the
    patch textures, alone and with the camera states too (`camera_gradient`)."""
    world, scenes, states, textures = _bench_batch(batch, image_size, seed, source)
    origins, directions = world.camera.rays(states)

    def render() -> None:
        with torch.no_grad():
            world.render(scenes, states, textures)

    def raycast() -> None:  # shared out over the pool as the renderer shares its scenes
        map_shares(lambda i: scenes[i].geometry.caster.cast(origins[i], directions[i]), batch)

    def backward(camera: bool) -> None:
        patches = textures.clone().requires_grad_(True)
        moving = torch.tensor(states, requires_grad=True) if camera else states
        world.render(scenes, moving, patches, camera_gradient=camera).image.sum().backward()

    casting = CastingProcesses(batch, image_size, seed, source)
    full, raw, _ = interleaved_medians([render, raycast, casting.cast], runs)
    processes = casting.seconds()
    texture, camera = (median_seconds(lambda camera=camera: backward(camera), runs) for camera in (False, True))
    return RenderBenchmark(batch, image_size, source, runs, worker_count(), full, raw, batch / full, full / raw,
                           processes, full / processes, texture, camera, camera / texture,
                           *cpu_by_thread(render, CPU_RUNS))
