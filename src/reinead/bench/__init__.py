"""Benchmarks that print figures: `reinead bench render | defender | attacks | training | scale | memory`.

Speed targets live here, not in the tests: a benchmark reports medians of repeated runs
measured in one process, and the ratio of two costs measured side by side. `timing` times,
`render` the renderer against raw ray casting, `defender`, `attacks` and `training` their steps,
`scale` the training's data-parallel scaling (all on the `untrained` networks), `memory` the
world's caches.
"""

from __future__ import annotations

from reinead.errors import ConfigError


def run_benchmark(what: str, batch: int, size: int, runs: int, source: str = "embedded"):
    """The figures of the benchmark `what` (render, defender, attacks, training, scale or memory; each
    has `report()`, its lines), with the batch, image size and number of runs where it takes them,
    and the world (`source`) the render benchmark renders."""
    from reinead.bench.attacks import bench_attacks
    from reinead.bench.defender import bench_defender
    from reinead.bench.memory import bench_memory
    from reinead.bench.render import bench_render
    from reinead.bench.scale import bench_scale
    from reinead.bench.training import bench_training

    benchmarks = {"render": lambda: bench_render(batch=batch, image_size=size, runs=runs, source=source),
                  "defender": lambda: bench_defender(runs=runs), "attacks": lambda: bench_attacks(batch=batch),
                  "training": lambda: bench_training(batch=batch, runs=runs), "scale": bench_scale,
                  "memory": bench_memory}
    if what not in benchmarks:
        raise ConfigError(f"unknown benchmark {what!r}; choose from: {', '.join(benchmarks)}")
    return benchmarks[what]()
