"""Resumable training phases: the state a killed run needs to continue where it stopped.

Every `every` iterations a phase writes its defender, optimiser and random generators as an
artefact of the run's store (`train.artefacts`: with the config inside, atomically); a resumed
phase loads them (with `weights_only=True`) and continues at the next iteration with the same
random draws it would have made. In a distributed run rank 0 writes the file with every rank's
random generators in it, and each rank resumes with its own.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch

from reinead.distributed import gather, ranks
from reinead.errors import ConfigError, TrainingError, warn
from reinead.io import load_state
from reinead.train.artefacts import Artefacts

PARTIAL_KEYS = ("iteration", "config", "rng", "generator", "model", "optimizer")


@dataclass(frozen=True)
class Resumable:
    """Where a phase keeps its partial state (the artefact `name` of `store`), how often it writes
    it, and the config it is made with."""

    store: Artefacts
    name: str
    every: int = 25
    config: dict = field(default_factory=dict)

    @property
    def path(self) -> Path:
        return self.store.path(self.name)


def partial_every(iterations: int, most: int = 25) -> int:
    """How often a phase of `iterations` writes its partial state: five times over the phase, at
    most every `most` iterations, at least every iteration, so a short phase (the tiny preset's)
    can resume mid-way too."""
    return max(1, min(most, iterations // 5))


def resume_state(resumable: Resumable | None, model: torch.nn.Module, optimizer: torch.optim.Optimizer,
                 rng: np.random.Generator, generator: torch.Generator) -> int:
    """Load a partial state if there is one; returns the iteration to start at."""
    if resumable is None or not resumable.path.is_file():
        return 0
    try:
        state = resumable.store.read(resumable.name, PARTIAL_KEYS)
    except ConfigError as error:  # a kill mid-write cannot cause this (writes are atomic); a damaged disk can
        warn(f"{error}; the phase starts again from its first iteration")
        return 0
    resumable.store.checked(resumable.name, state, resumable.config)
    if len(state["rng"]) != ranks().size:
        raise ConfigError(f"{resumable.path} was written by {len(state['rng'])} processes; resume it with as many")
    load_state(model, state["model"], resumable.path, "partial checkpoint")
    load_state(optimizer, state["optimizer"], resumable.path, "partial checkpoint")
    rng.bit_generator.state = state["rng"][ranks().rank]
    generator.set_state(state["generator"][ranks().rank])
    return int(state["iteration"])


def saved_iterations(store: Artefacts, name: str) -> int:
    """How many iterations the partial checkpoint `name` of `store` holds (0 when it is missing or
    unreadable)."""
    try:
        return int(store.read(name, PARTIAL_KEYS)["iteration"]) if store.path(name).is_file() else 0
    except ConfigError:
        return 0


def check_finite(phase: str, iteration: int, loss: torch.Tensor, parameters: list[torch.nn.Parameter]) -> None:
    """Stop the phase when its loss or its (averaged) gradient is not finite, before the optimiser
    step spreads it into the parameters; every rank stops together, and the last partial
    checkpoint, written from finite parameters, stays the one to resume from."""
    gradients = [p.grad.detach().abs().max() for p in parameters if p.grad is not None]
    values = torch.stack([loss.detach().float().reshape(()), *(g.float().cpu() for g in gradients)]).cpu()
    if any(gather([not bool(torch.isfinite(values).all())])):
        raise TrainingError(f"the {phase} phase met a NaN or an infinity in its loss or gradient at iteration "
                            f"{iteration} (loss {loss.item():.4g}): stopped; lower the learning rate, and "
                            "--resume continues from the last partial checkpoint")


def snapshot(resumable: Resumable | None, iteration: int, model: torch.nn.Module, optimizer: torch.optim.Optimizer,
             rng: np.random.Generator, generator: torch.Generator) -> None:
    """Write the state after `iteration` iterations, every `resumable.every` of them."""
    if resumable is None or iteration % resumable.every:
        return
    rngs, generators = gather([rng.bit_generator.state]), gather([generator.get_state()])
    if ranks().main:
        state = {"iteration": iteration, "model": model.state_dict(), "optimizer": optimizer.state_dict(),
                 "rng": rngs, "generator": generators}
        resumable.store.save(resumable.name, resumable.config, state)
