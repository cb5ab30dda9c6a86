"""What the defenders are made of (`DefenseParts`): the embodiment they share and the trained
models some of them need, and the training stages each trained part comes from (`TRAINED_BY`),
which the registry (`defenses.registry`) reads to say what a defender owes its training time to.
"""

from __future__ import annotations

from dataclasses import dataclass

from reinead.defenses.base import Embodiment
from reinead.defenses.rein_ead import FixedTour
from reinead.errors import ConfigError
from reinead.models.backbone import Backbone
from reinead.models.defender import ActiveDefender
from reinead.models.segmenter import PatchSegmenter


@dataclass(frozen=True)
class DefenseParts:
    """What the defenders are made of: the embodiment they share (world, backbone bound to the
    task, task, dynamics), the trained Rein-EAD defender, and the models trained beside it (None
    where nothing trained them): the segmenters, DOA's backbone, EAD's defender and the sided
    variant's (`train.sided`), and the best fixed tour searched for the Rein-EAD defender's
    perception model (`train.tour`)."""

    body: Embodiment
    defender: ActiveDefender
    segmenter: PatchSegmenter | None = None
    segmenter_dagger: PatchSegmenter | None = None
    doa_backbone: Backbone | None = None
    ead_defender: ActiveDefender | None = None
    sided_defender: ActiveDefender | None = None
    fixed_tour: FixedTour | None = None

    def needs(self, name: str, part: str) -> object:
        """The part, or a ConfigError saying which defender wanted it."""
        value = getattr(self, part)
        if value is None:
            raise ConfigError(f"defender {name} needs the trained {part}, which this run has not trained")
        return value


TRAINED_BY = {
    "defender": ("oapa", "offline", "online"),
    "segmenter": ("segmenter",),
    "segmenter_dagger": ("segmenter_dagger",),
    "doa_backbone": ("doa",),
    "ead_defender": ("oapa", "offline", "ead"),
    "sided_defender": ("oapa", "offline", "sided"),
    "fixed_tour": ("oapa", "offline", "online", "tour"),
}
"""The training stages beyond the shared backbone that make each trained part of `DefenseParts`:
the run's (`train.stages`) for the Rein-EAD defender, the baselines' (`train.baselines`) for the
others (EAD's and the sided variant's defenders train on from the run's offline phase)."""
