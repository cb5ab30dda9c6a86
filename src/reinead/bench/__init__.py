"""Benchmarks that print figures: `reinead bench render | defender | attacks | training | scale | memory`.

Speed targets live here, not in the tests: a benchmark reports medians of repeated runs
measured in one process, and the ratio of two costs measured side by side. `timing` times,
`render` the renderer against raw ray casting, `models` the defender's, the attacks' and the
training's steps and their data-parallel scaling, `memory` the world's caches.
"""

from __future__ import annotations

from reinead.errors import ConfigError


def run_benchmark(what: str, batch: int, size: int, runs: int):
    """The figures of the benchmark `what` (render, defender, attacks, training, scale or memory; each
    has `report()`, its lines), with the batch, image size and number of runs where it takes them."""
    from reinead.bench.memory import bench_memory
    from reinead.bench.models import bench_attacks, bench_defender, bench_scale, bench_training
    from reinead.bench.render import bench_render

    benchmarks = {"render": lambda: bench_render(batch=batch, image_size=size, runs=runs),
                  "defender": lambda: bench_defender(runs=runs), "attacks": lambda: bench_attacks(batch=batch),
                  "training": lambda: bench_training(batch=batch, runs=runs), "scale": bench_scale,
                  "memory": bench_memory}
    if what not in benchmarks:
        raise ConfigError(f"unknown benchmark {what!r}; choose from: {', '.join(benchmarks)}")
    return benchmarks[what]()
