"""`reinead bench scale`: the offline phase's episodes per second with 1 and 2 data-parallel
processes, on untrained networks (speed does not depend on the weights)."""

from __future__ import annotations

import time
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
import torch

from reinead.bench.untrained import untrained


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
