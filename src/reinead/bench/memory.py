"""`reinead bench memory`: resident memory while a world's caches fill."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from reinead.progress import progress
from reinead.world.world import World, WorldConfig


@dataclass(frozen=True)
class MemoryBenchmark:
    """Figures of `bench memory`: resident memory (MiB) after each block of distinct scenes
    rendered, with the world's caches bounded and unbounded."""

    scenes: int
    capacity: int
    checkpoints: list[int]
    bounded_mib: list[float]
    unbounded_mib: list[float]

    def report(self) -> list[str]:
        """What `reinead bench memory` prints."""
        rows = zip(self.checkpoints, self.bounded_mib, self.unbounded_mib, strict=True)
        return [f"memory benchmark: {self.scenes} distinct scenes of the demo's world rendered once each; "
                f"resident MiB after each block (caches of {self.capacity} entries against room for all)",
                *(f"  {count:5d} scenes: bounded {bounded:7.0f}  unbounded {unbounded:7.0f}"
                  for count, bounded, unbounded in rows)]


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
