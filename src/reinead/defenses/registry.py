"""Every defender by name, built from the models a run trained: the one place the demo,
`reinead evaluate` and `reinead attack` take their defenders from.

A defender is registered as attacks are (`attacks.base.register`): `@register_defense(name,
needs=...)` files a frozen dataclass of its typed parameters, with today's settings as defaults,
whose `build(body, *models)` makes the defender from the shared embodiment and the trained parts
it `needs` (fields of `DefenseParts`, in that order). `create_defense(name, parts, **params)`
refuses unknown names and parameters, converts each value to its field's type (as `create_attack`,
`config.from_params`) and builds it; the defender's constructor checks the ranges. The training
stages it owes its models to (`TRAINED_BY`, the overhead table's training time) follow from what it
needs; the order of registration is the tables' (docs/extending.md: how to add one).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, fields, is_dataclass, replace
from typing import ClassVar, TypeVar

from reinead.config import from_params
from reinead.defenses.base import Defense, Embodiment, Undefended
from reinead.defenses.calibration import CALIBRATION_VIEWS, clean_training_views
from reinead.defenses.doa import DOA
from reinead.defenses.jpeg import JPEG
from reinead.defenses.lgs import LGS, calibrate_threshold, published_window
from reinead.defenses.pad import PAD, calibrate_levels
from reinead.defenses.parts import TRAINED_BY, DefenseParts
from reinead.defenses.patchzero import PatchZero
from reinead.defenses.random_movement import RandomMovement
from reinead.defenses.rein_ead import FixedTour, ReinEAD
from reinead.defenses.sac import SAC
from reinead.errors import ConfigError
from reinead.models.backbone import Backbone
from reinead.models.defender import ActiveDefender
from reinead.models.segmenter import PatchSegmenter

S = TypeVar("S", bound=type)


@dataclass(frozen=True)
class Registered:
    """A registered defender: its name, its parameters' dataclass, the trained parts it needs, and
    how it departs from the paper ("" where it does not; the tables dagger its name and print
    this as its footnote)."""

    name: str
    settings: type
    needs: tuple[str, ...] = ()
    departs: str = ""

    @property
    def stages(self) -> tuple[str, ...]:
        """The training stages beyond the backbone its models come from, each once, in order."""
        return tuple(dict.fromkeys(stage for part in self.needs for stage in TRAINED_BY[part]))

    @property
    def parameters(self) -> tuple[str, ...]:
        """The names of its parameters."""
        return tuple(field.name for field in fields(self.settings) if field.init)


DEFENSES: dict[str, Registered] = {}
"""The registered defenders by name, in the order of the paper's tables (the order of registration)."""


def register_defense(name: str, needs: Sequence[str] = (), departs: str = "") -> Callable[[S], S]:
    """Class decorator: file the frozen dataclass of a defender's parameters under `name`. Its
    method `build(body, *models) -> Defense` makes the defender from the shared `Embodiment` and
    the trained parts of `DefenseParts` it `needs`, handed over in that order. One dataclass may be
    filed under several names (SAC on either segmenter). A defender beyond the paper says how in
    `departs`, which the tables print as its footnote."""
    def register(cls: S) -> S:
        if not is_dataclass(cls) or not cls.__dataclass_params__.frozen or not callable(getattr(cls, "build", None)):
            raise ValueError(f"defender {name} must be registered as a frozen dataclass with a build method")
        unknown = [part for part in needs if part not in TRAINED_BY]
        if unknown:
            raise ValueError(f"defender {name} needs {', '.join(unknown)}: no such trained part; "
                             f"choose from {', '.join(TRAINED_BY)}")
        known = DEFENSES.get(name)
        if known is not None and known.settings.__qualname__ != cls.__qualname__:
            raise ValueError(f"defender {name} is registered already, by {known.settings.__qualname__}")
        DEFENSES[name] = Registered(name, cls, tuple(needs), departs)
        return cls

    return register


def create_defense(name: str, parts: DefenseParts, **params: object) -> Defense:
    """Build a registered defender from `parts` with `params` on top of its defaults (unknown names
    and parameters refused clearly; a trained part it needs but `parts` lacks too). The report
    knows it by `name`."""
    check_defenses([name])
    registered = DEFENSES[name]
    settings = from_params(registered.settings, params, f"defender {name}")
    defense = settings.build(parts.body, *(parts.needs(name, part) for part in registered.needs))
    defense.name = name
    return defense


@register_defense("undefended")
@dataclass(frozen=True)
class UndefendedSettings:
    """The backbone on the first view: no parameters."""

    def build(self, body: Embodiment) -> Defense:
        return Undefended(body)


@register_defense("random_movement")
@dataclass(frozen=True)
class RandomMovementSettings:
    """Uniform random actions for the dynamics' horizon, the views' features averaged."""

    def build(self, body: Embodiment) -> Defense:
        return RandomMovement(body, body.dynamics.horizon)


@register_defense("jpeg")
@dataclass(frozen=True)
class JPEGSettings:
    """JPEG compression (`defenses.jpeg`): `quality` 1 to 95, the paper's 75."""

    quality: int = 75

    def build(self, body: Embodiment) -> Defense:
        return JPEG(body, self.quality)


@register_defense("lgs")
@dataclass(frozen=True)
class LGSSettings:
    """Local gradient smoothing (`defenses.lgs`): window and overlap in pixels (None: the
    published 15 and 5 scaled to the image side), the window threshold (None: the level `share`
    of the windows of `views` of the world's clean training views exceed, `defenses.calibration`;
    the published 0.1 smooths a small render's outline) and the smoothing factor lambda (the
    published 2.3). How the share was chosen: docs/results.md, "Passive baselines"."""

    window: int | None = None
    overlap: int | None = None
    threshold: float | None = None
    share: float = 0.02
    views: int = CALIBRATION_VIEWS
    factor: float = 2.3

    def build(self, body: Embodiment) -> Defense:
        window, overlap = published_window(body.world.config.image_size, self.window, self.overlap)
        threshold = self.threshold if self.threshold is not None else \
            calibrate_threshold(clean_training_views(body, self.views), window, overlap, self.share)
        return LGS(body, window, overlap, threshold, self.factor)


@register_defense("pad")
@dataclass(frozen=True)
class PADSettings:
    """PAD (`defenses.pad`): its levels (`PADLevels`) calibrated on `views` of the world's clean
    training views (`defenses.calibration`): each map's scale the `scale_quantile` of its values
    there, the threshold the fused level `share` of their pixels exceed. How the share was chosen:
    docs/results.md, "Passive baselines"."""

    share: float = 0.002
    scale_quantile: float = 0.99
    views: int = CALIBRATION_VIEWS

    def build(self, body: Embodiment) -> Defense:
        return PAD(body, calibrate_levels(clean_training_views(body, self.views), self.share, self.scale_quantile))


@dataclass(frozen=True)
class SACSettings:
    """SAC (`defenses.sac`): the segmenter's threshold, the least area of a patch region in
    pixels, and the margin its box grows by."""

    threshold: float = 0.5
    min_area: int = 8
    margin: int = 1

    def build(self, body: Embodiment, segmenter: PatchSegmenter) -> Defense:
        return SAC(body, segmenter, threshold=self.threshold, min_area=self.min_area, margin=self.margin)


@dataclass(frozen=True)
class PatchZeroSettings:
    """PatchZero (`defenses.patchzero`): the segmenter's threshold."""

    threshold: float = 0.5

    def build(self, body: Embodiment, segmenter: PatchSegmenter) -> Defense:
        return PatchZero(body, segmenter, threshold=self.threshold)


register_defense("sac", needs=("segmenter",))(SACSettings)  # on Gaussian-noise patches
register_defense("sac_dagger", needs=("segmenter_dagger",))(SACSettings)  # on EoT patches
register_defense("pz", needs=("segmenter",))(PatchZeroSettings)
register_defense("pz_dagger", needs=("segmenter_dagger",))(PatchZeroSettings)


@register_defense("doa", needs=("doa_backbone",))
@dataclass(frozen=True)
class DOASettings:
    """DOA: the single view on the backbone fine-tuned against occlusion attacks."""

    def build(self, body: Embodiment, backbone: Backbone) -> Defense:
        return DOA(replace(body, backbone=backbone))


@register_defense("ead", needs=("ead_defender",))
@dataclass(frozen=True)
class EADSettings:
    """EAD: Rein-EAD's architecture trained through the camera (`train.ead`), its mean actions."""

    def build(self, body: Embodiment, defender: ActiveDefender) -> Defense:
        return ReinEAD(body, defender, body.dynamics.horizon, "ead", "mean")


@dataclass(frozen=True)
class ReinEADSettings:
    """Rein-EAD as the paper tests it: the run's defender for the dynamics' horizon, moving by its
    policy's mean actions (classification appendix: "in testing, we use it directly as the actual
    action value"; the other tasks, where it is silent, the same); the controls below move otherwise."""

    policy: ClassVar[str] = "mean"
    moves: ClassVar[bool] = True

    def build(self, body: Embodiment, defender: ActiveDefender) -> Defense:
        return ReinEAD(body, defender, body.dynamics.horizon if self.moves else 0, policy=self.policy)


@register_defense("rein_ead_single_view", needs=("defender",))
@dataclass(frozen=True)
class SingleViewSettings(ReinEADSettings):
    """The same perception model stopped after its first observation."""

    moves: ClassVar[bool] = False


@register_defense("rein_ead_random", needs=("defender",))
@dataclass(frozen=True)
class UniformActionsSettings(ReinEADSettings):
    """The same perception model moving by uniform random actions."""

    policy: ClassVar[str] = "uniform"


@register_defense("rein_ead_sweep", needs=("defender",))
@dataclass(frozen=True)
class SweepSettings(ReinEADSettings):
    """The same perception model sweeping to the region's edge at full speed."""

    policy: ClassVar[str] = "sweep"


@register_defense("rein_ead_sided_sweep", needs=("defender",))
@dataclass(frozen=True)
class SidedSweepSettings(ReinEADSettings):
    """The same perception model sweeping to the edge of a side a coin picks per episode."""

    policy: ClassVar[str] = "sided_sweep"


@register_defense("rein_ead_tour", needs=("defender", "fixed_tour"))
@dataclass(frozen=True)
class FixedTourSettings:
    """The same perception model taking the best fixed tour of the training scenes (`train.tour`)."""

    def build(self, body: Embodiment, defender: ActiveDefender, tour: FixedTour) -> Defense:
        return ReinEAD(body, defender, body.dynamics.horizon, policy="tour", tour=tour)


register_defense("rein_ead", needs=("defender",))(ReinEADSettings)  # after its controls, as in the tables


@dataclass(frozen=True)
class SampledSettings(ReinEADSettings):
    """Rein-EAD's actions drawn from its policy at test, a_t ~ pi(.), as the sided variant moves."""

    policy: ClassVar[str] = "sample"


SIDED = ("beyond the paper (`train.sided`), Rein-EAD whose policy turns to one side per episode, a fair coin "
         "picking it, reading the camera state instead of b_t, its actions sampled at test, trained on a bank that "
         "USP re-makes against it during its online phase (`baselines.sided.refresh_every`): adversarial training "
         "with the evaluation's own attack, where the paper's Rein-EAD involves none.")
register_defense("rein_ead_sided_random", needs=("sided_defender",),
                 departs="rein_ead_sided's perception model moving by uniform random actions.")(UniformActionsSettings)
register_defense("rein_ead_sided", needs=("sided_defender",), departs=SIDED)(SampledSettings)

DEMO_DEFENSES = ("undefended", "random_movement", "rein_ead_single_view", "rein_ead_random", "rein_ead_sweep",
                 "rein_ead_sided_sweep", "rein_ead")
"""The defenders a run alone builds (nothing trained beside it): `reinead attack`'s, and the demo's."""


def check_defenses(names: Sequence[str]) -> None:
    if unknown := [name for name in names if name not in DEFENSES]:
        raise ConfigError(f"unknown defenders {', '.join(unknown)}; choose from {', '.join(DEFENSES)}")


def build_defenses(names: Sequence[str], parts: DefenseParts) -> dict[str, Defense]:
    """The named defenders at their default settings, in the order given, on one frozen backbone."""
    check_defenses(names)
    return {name: create_defense(name, parts) for name in names}
