"""Benchmarks that print figures: `reinead bench render` measures the renderer.

Speed targets live here, not in the tests: a benchmark reports medians of repeated runs
measured in one process, and the ratio of two costs measured side by side.
"""

from __future__ import annotations

import statistics
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import torch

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


@dataclass(frozen=True)
class RenderBenchmark:
    """Figures of `bench render`."""

    batch: int
    image_size: int
    runs: int
    threads: int
    seconds_per_batch: float
    raycast_seconds_per_batch: float
    observations_per_second: float
    ratio_to_raycast: float


def bench_render(batch: int = 64, image_size: int = 64, runs: int = 7, seed: int = 0) -> RenderBenchmark:
    """Observations per second of full renders (rays, Embree, interpolation, textures, patch)
    against raw Embree ray casting of the same rays on the same thread pool."""
    world = World(WorldConfig(image_size=image_size, train_instances=max(1, batch // 12 + 1)))
    rng = np.random.default_rng(seed)
    indices = rng.choice(world.num_scenes("train"), size=batch, replace=batch > world.num_scenes("train"))
    scenes = [world.scene("train", int(i)) for i in indices]
    states = np.stack([rng.uniform(-35, 35, batch), rng.uniform(0, 30, batch)], axis=1)
    textures = torch.rand(batch, 3, world.config.patch_texture_size, world.config.patch_texture_size)
    origins, directions = world.camera.rays(states)

    def render() -> None:
        with torch.no_grad():
            world.render(scenes, states, textures)

    def raycast() -> None:
        list(worker_pool().map(lambda i: scenes[i].geometry.caster.cast(origins[i], directions[i]), range(batch)))

    full = median_seconds(render, runs)
    raw = median_seconds(raycast, runs)
    return RenderBenchmark(batch, image_size, runs, worker_count(), full, raw, batch / full, full / raw)
