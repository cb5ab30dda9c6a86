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
