"""`reinead bench training`: the seconds and peak memory of a training step of Rein-EAD's online
phase against one of EAD's, on untrained networks (speed and memory do not depend on the
weights)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from reinead.bench.timing import median_seconds
from reinead.bench.untrained import untrained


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
