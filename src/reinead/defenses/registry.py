"""Every defender by name, built from the models a run trained: the one place the demo,
`reinead evaluate` and `reinead attack` take their defenders from.

`DefenseParts` holds what defenders are made of; `DEFENSES` maps each name to how it is built
and which training stages, beyond the shared backbone, it owes its models to (the overhead
table's training time). The order of `DEFENSES` is the order of the paper's tables.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace

from reinead.defenses.base import Defense, Embodiment, Undefended
from reinead.defenses.doa import DOA
from reinead.defenses.jpeg import JPEG
from reinead.defenses.lgs import LGS
from reinead.defenses.pad import PAD
from reinead.defenses.patchzero import PatchZero
from reinead.defenses.random_movement import RandomMovement
from reinead.defenses.rein_ead import ReinEAD
from reinead.defenses.sac import SAC
from reinead.errors import ConfigError
from reinead.models.backbone import Backbone
from reinead.models.defender import ActiveDefender
from reinead.models.segmenter import PatchSegmenter


@dataclass(frozen=True)
class DefenseParts:
    """What the defenders are made of: the embodiment they share (world, backbone bound to the
    task, task, dynamics), the trained Rein-EAD defender, and the baselines' trained models
    (None where nothing trained them): the segmenters, DOA's backbone, EAD's defender."""

    body: Embodiment
    defender: ActiveDefender
    segmenter: PatchSegmenter | None = None
    segmenter_dagger: PatchSegmenter | None = None
    doa_backbone: Backbone | None = None
    ead_defender: ActiveDefender | None = None

    def needs(self, name: str, part: str) -> object:
        """The part, or a ConfigError saying which defender wanted it."""
        value = getattr(self, part)
        if value is None:
            raise ConfigError(f"defender {name} needs the trained {part}, which this run has not trained")
        return value


@dataclass(frozen=True)
class Registered:
    """How a defender is built, and the training stages beyond the backbone its models come from."""

    build: Callable[[DefenseParts], Defense]
    stages: tuple[str, ...] = ()


def _plain(kind: type[Defense]) -> Registered:
    return Registered(lambda p: kind(p.body))


def _segmenting(kind: type[Defense], name: str, part: str) -> Registered:
    return Registered(lambda p: kind(p.body, p.needs(name, part), name), (part,))


def _rein_ead(name: str, moves: bool, policy: str) -> Registered:
    def build(p: DefenseParts) -> Defense:
        return ReinEAD(p.body, p.defender, p.body.dynamics.horizon if moves else 0, name, policy)

    return Registered(build, ("oapa", "offline", "online"))


DEFENSES: dict[str, Registered] = {
    "undefended": _plain(Undefended),
    "random_movement": Registered(lambda p: RandomMovement(p.body, p.body.dynamics.horizon)),
    "jpeg": _plain(JPEG),
    "lgs": _plain(LGS),
    "pad": _plain(PAD),
    "sac": _segmenting(SAC, "sac", "segmenter"),
    "sac_dagger": _segmenting(SAC, "sac_dagger", "segmenter_dagger"),
    "pz": _segmenting(PatchZero, "pz", "segmenter"),
    "pz_dagger": _segmenting(PatchZero, "pz_dagger", "segmenter_dagger"),
    "doa": Registered(lambda p: DOA(replace(p.body, backbone=p.needs("doa", "doa_backbone"))), ("doa",)),
    "ead": Registered(lambda p: ReinEAD(p.body, p.needs("ead", "ead_defender"), p.body.dynamics.horizon, "ead",
                                        "mean"), ("oapa", "offline", "ead")),
    "rein_ead_single_view": _rein_ead("rein_ead_single_view", moves=False, policy="mean"),
    "rein_ead_random": _rein_ead("rein_ead_random", moves=True, policy="uniform"),
    "rein_ead_sweep": _rein_ead("rein_ead_sweep", moves=True, policy="sweep"),
    "rein_ead_sided_sweep": _rein_ead("rein_ead_sided_sweep", moves=True, policy="sided_sweep"),
    "rein_ead_mean": _rein_ead("rein_ead_mean", moves=True, policy="mean"),
    "rein_ead": _rein_ead("rein_ead", moves=True, policy="sample"),
}
"""The defenders of the paper's tables, in their order: undefended, random movement, the passive
baselines, EAD (the same architecture trained by backpropagation through the camera,
`train.ead`), and Rein-EAD with the controls of its policy (the same perception model standing
still, moving by uniform random actions, sweeping to the region's edge (one edge, or a side a
coin picks per episode), and taking the learned policy's mean actions; Rein-EAD itself samples
them, a_t ~ pi(b_t), as the paper's framework executes its policy)."""

DEMO_DEFENSES = ("undefended", "random_movement", "rein_ead_single_view", "rein_ead_random", "rein_ead_sweep",
                 "rein_ead_sided_sweep", "rein_ead_mean", "rein_ead")
"""The defenders a run alone can build (no baseline trained): the demo's and `reinead attack`'s."""


def check_defenses(names: Sequence[str]) -> None:
    unknown = [name for name in names if name not in DEFENSES]
    if unknown:
        raise ConfigError(f"unknown defenders {', '.join(unknown)}; choose from {', '.join(DEFENSES)}")


def build_defenses(names: Sequence[str], parts: DefenseParts) -> dict[str, Defense]:
    """The named defenders, in the order given, all on the same frozen backbone."""
    check_defenses(names)
    return {name: DEFENSES[name].build(parts) for name in names}
