"""The evaluation's random streams: one per purpose, spawned from the run's seed, never shared.

A randomised defender is only as robust as the strongest attack that takes the expectation over
its randomness (Athalye, Carlini and Wagner 2018), and an attack that happens to see the very
draws it is judged on is measured too kindly. So every random draw of an evaluation comes from one
of these streams, each spawned from the run's seed by numpy's `SeedSequence` with its own spawn
key (the stream's index, then a key of its own: a judge draw's number), so no two overlap:

- "attack": what an attack samples while it climbs (views, trajectories, the defender's own draws);
- "restarts": the random starting patches of an attack's restarts after the first;
- "selection": the fixed draws on which each scene's final patch is chosen among the iterates;
- "judge": the draws of a stochastic defender on which the figures are computed, one per key.
"""

from __future__ import annotations

import numpy as np
import torch

STREAMS = ("attack", "restarts", "selection", "judge")


def stream_seed(seed: int, name: str, *key: int) -> int:
    """A 63-bit seed of the named stream of the run's `seed` (`key`: a sub-stream, such as the
    number of a judge draw); distinct names or keys give independent streams."""
    if name not in STREAMS:
        raise ValueError(f"unknown random stream {name!r}; choose from {STREAMS}")
    return _seed_of(np.random.SeedSequence(entropy=seed, spawn_key=(STREAMS.index(name), *key)))


def _seed_of(sequence: np.random.SeedSequence) -> int:
    """A 63-bit seed (torch's `manual_seed` takes no more) from a seed sequence."""
    return int(sequence.generate_state(1, np.uint64)[0] >> np.uint64(1))


def generator(seed: int, name: str, *key: int) -> torch.Generator:
    """A torch generator of the named stream (`stream_seed`)."""
    return torch.Generator().manual_seed(stream_seed(seed, name, *key))


def own_entropy() -> torch.Generator:
    """A generator seeded from fresh operating-system entropy: what a stochastic defender draws from
    when it is given no random source, so that it is never silently deterministic and never draws
    from (or moves) torch's global generator."""
    return torch.Generator().manual_seed(_seed_of(np.random.SeedSequence()))
