"""`reinead bench attacks`: the memory of an attack's gradient (the full pipeline with and without
gradient checkpointing, EoT's views kept and recomputed) and the seconds of one iteration of
every attack, on an untrained Rein-EAD (speed and memory do not depend on the weights), and of the
full-pipeline attack at the evaluation protocol's K = 16 draws of the defender's own randomness, the
draws in turn and batched into one render (`AdaptiveClimb.batch_draws`)."""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
import torch

from reinead.bench.untrained import untrained
from reinead.progress import progress

if TYPE_CHECKING:
    from reinead.attacks.base import Attack, AttackTarget


@dataclass(frozen=True)
class AttackBenchmark:
    """Figures of `bench attacks`: the full-pipeline attack's memory with and without gradient
    checkpointing, EoT's over `eot_views` views of `eot_scenes` scenes with their graphs kept and
    recomputed (`attacks.ascent.VIEWS_IN_MEMORY`), the seconds one iteration of every attack takes
    at its quick preset, and of the full pipeline at the protocol's K draws (docs/protocol.md), in
    turn and batched into one render."""

    batch: int
    horizon: int
    peak_mib_plain: float
    peak_mib_checkpointing: float
    seconds_plain: float
    seconds_checkpointing: float
    eot_scenes: int
    eot_views: int
    peak_mib_eot: dict[str, float]
    seconds_eot: dict[str, float]
    seconds_per_iteration: dict[str, float]
    protocol_draws: int
    seconds_protocol: float
    seconds_protocol_batched: float

    def eot_summary(self) -> str:
        """The EoT gradient's peak memory and seconds, kept and recomputed, in one line."""
        costs = "; ".join(f"{kind} {mib:7.0f} MiB {self.seconds_eot[kind]:6.2f} s"
                          for kind, mib in self.peak_mib_eot.items())
        return f"EoT over {self.eot_views} views of {self.eot_scenes} scenes, one gradient: {costs}"

    def report(self) -> list[str]:
        """What `reinead bench attacks` prints."""
        return [f"attack benchmark: batch {self.batch}, untrained Rein-EAD",
                f"  full pipeline, H = {self.horizon}, one gradient: plain {self.peak_mib_plain:7.0f} MiB "
                f"{self.seconds_plain:6.2f} s; checkpointing {self.peak_mib_checkpointing:7.0f} MiB "
                f"{self.seconds_checkpointing:6.2f} s",
                f"  {self.eot_summary()}", "  seconds per iteration (quick preset, H = 4):",
                *(f"    {name:14s} {seconds:8.3f}" for name, seconds in self.seconds_per_iteration.items()),
                f"  full pipeline at the protocol's K = {self.protocol_draws} draws a step: "
                f"{self.seconds_protocol:.3f} s per iteration in turn, {self.seconds_protocol_batched:.3f} s "
                f"batched into one render"]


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


def gradient_cost(attack: Attack, target: AttackTarget) -> tuple[float, float]:
    """Peak MiB and seconds of one gradient of the attack's objective on random patches, after a
    pass without gradient that builds the scenes' ray casters; run it in a fresh process so that
    no earlier work has raised the memory the measurement starts from."""
    from reinead.memory import PeakMemory

    patches = torch.rand(len(target.scenes), 3, 32, 32)
    with torch.no_grad():
        attack.objective(target, patches)
    start = time.perf_counter()
    with PeakMemory() as memory:
        leaf = patches.clone().requires_grad_(True)
        torch.autograd.grad(attack.objective(target, leaf).sum(), leaf)
    return memory.mib, time.perf_counter() - start


def pipeline_iteration(batch: int, horizon: int, checkpointing: bool) -> tuple[float, float]:
    """`gradient_cost` of the full pipeline at `horizon` steps, with or without checkpointing."""
    from reinead.attacks import create_attack

    attack = create_attack("full_pipeline", checkpointing=checkpointing, samples=1)  # one trajectory's graph
    return gradient_cost(attack, _bench_target(batch, horizon))


def eot_iteration(batch: int, views: int, recomputed: bool) -> tuple[float, float]:
    """`gradient_cost` of EoT over `views` views, their graphs kept or recomputed in the backward
    pass (the horizon does not matter: EoT attacks the backbone)."""
    from reinead.attacks import ascent, create_attack

    ascent.VIEWS_IN_MEMORY = 0 if recomputed else batch * views
    return gradient_cost(create_attack("eot", samples=views), _bench_target(batch, 4))


def bench_attacks(batch: int = 16, horizon: int = 8, iterations: int = 2, eot_scenes: int = 16,
                  eot_views: int = 128) -> AttackBenchmark:
    """Memory of the full-pipeline attack at `horizon` steps and of EoT over `eot_views` views
    (the paper's M) of `eot_scenes` scenes (kept, about 2 GiB; each case in its own process), then
    seconds per iteration of every attack with its quick preset, at horizon 4."""
    import multiprocessing

    from reinead.attacks import ATTACKS, create_attack
    from reinead.attacks.presets import preset_parameters
    from reinead.train.surrogate import hand_surrogate

    with multiprocessing.get_context("spawn").Pool(1, maxtasksperchild=1) as pool:
        plain, checkpointed = (pool.apply(pipeline_iteration, (batch, horizon, flag)) for flag in (False, True))
        eot = {kind: pool.apply(eot_iteration, (eot_scenes, eot_views, kind == "recomputed"))
               for kind in ("kept", "recomputed")}
    target = _bench_target(batch, 4)
    seconds = {}
    for name in progress(sorted(ATTACKS), "attacks"):
        params = preset_parameters("quick", name)
        if ATTACKS[name].threat == "query":
            params["queries"] = iterations * (params["samples"] + 1) + 1
        elif name != "fgsm":
            params["steps"] = iterations
        if "selection_draws" in params:  # an iteration's cost, not the choice among the iterates
            params["selection_draws"] = 0
        attack = hand_surrogate(create_attack(name, **params), target.defense)  # training outside the timing
        result = attack.run(target)
        seconds[name] = result.cost.seconds / max(1, result.cost.iterations)
    protocol = {batched: create_attack("full_pipeline", steps=iterations, max_steps=0, restarts=1, selection_draws=0,
                                       batch_draws=batched).run(target).cost for batched in (False, True)}
    protocol_seconds = {batched: cost.seconds / max(1, cost.iterations) for batched, cost in protocol.items()}
    return AttackBenchmark(batch, horizon, plain[0], checkpointed[0], plain[1], checkpointed[1], eot_scenes, eot_views,
                           {kind: mib for kind, (mib, _) in eot.items()},
                           {kind: second for kind, (_, second) in eot.items()}, seconds,
                           ATTACKS["full_pipeline"].samples, protocol_seconds[False], protocol_seconds[True])
