"""The defender registry: every name builds the defender of that name from a run's parts, in the
paper's order, the moving ones at the dynamics' horizon, at today's settings unless parameters say
otherwise; unknown names and parameters and a missing trained model are refused."""

import copy
from dataclasses import dataclass, replace

import numpy as np
import pytest
import torch

from reinead.defenses.base import Embodiment
from reinead.defenses.calibration import clean_training_views
from reinead.defenses.lgs import calibrate_threshold
from reinead.defenses.pad import calibrate_levels
from reinead.defenses.parts import DefenseParts
from reinead.defenses.registry import (
    DEFENSES,
    DEMO_DEFENSES,
    JPEGSettings,
    PADSettings,
    build_defenses,
    create_defense,
    register_defense,
)
from reinead.defenses.rein_ead import FixedTour
from reinead.errors import ConfigError
from reinead.models.segmenter import PatchSegmenter, freeze_segmenter
from reinead.world.dynamics import OrbitDynamics


@pytest.fixture(scope="module")
def parts(trained_run):
    trained, _ = trained_run
    body = Embodiment(trained.world, trained.backbone, trained.task, OrbitDynamics(horizon=3))
    sided = copy.deepcopy(trained.defender)
    sided.config = replace(sided.config, sided=True)
    tour = FixedTour(3)
    tour.actions[:, 0] = 10.0
    return DefenseParts(body, trained.defender, freeze_segmenter(PatchSegmenter(8)),
                        freeze_segmenter(PatchSegmenter(8)), trained.backbone, copy.deepcopy(trained.defender), sided,
                        tour)


def test_only_a_defender_that_moves_at_random_is_stochastic(parts):
    """A sided policy's mean actions still follow the episode's coin; stopped after its first
    observation, the same perception model draws nothing and is judged once."""
    from reinead.defenses.rein_ead import ReinEAD

    sided = copy.deepcopy(parts.defender)
    sided.config = replace(sided.config, sided=True)
    assert ReinEAD(parts.body, sided, 3, policy="mean").stochastic
    assert not ReinEAD(parts.body, sided, 0, policy="mean").stochastic
    assert not ReinEAD(parts.body, sided, 0, policy="sample").stochastic


def test_every_registered_defender_builds_under_its_name(parts):
    built = build_defenses(tuple(DEFENSES), parts)
    assert list(built) == list(DEFENSES) and all(defense.name == name for name, defense in built.items())
    assert list(DEFENSES)[:2] == ["undefended", "random_movement"]
    assert list(DEFENSES)[-3:] == ["rein_ead", "rein_ead_sided_random", "rein_ead_sided"]
    horizons = {name: getattr(built[name], "horizon", None) for name in DEMO_DEFENSES}
    assert horizons == {"undefended": 0, "random_movement": 3, "rein_ead_single_view": 0, "rein_ead_random": 3,
                        "rein_ead_sweep": 3, "rein_ead_sided_sweep": 3, "rein_ead": 3}
    assert [built[name].policy for name in ("rein_ead_random", "rein_ead_sweep", "rein_ead", "rein_ead_sided_random",
                                            "rein_ead_sided")] == ["uniform", "sweep", "mean", "uniform", "sample"]
    assert [name for name, defense in built.items() if defense.stochastic] == \
        ["random_movement", "rein_ead_random", "rein_ead_sided_sweep", "rein_ead_sided_random", "rein_ead_sided"]
    assert built["rein_ead_sided_sweep"].policy == "sided_sweep"
    assert built["rein_ead_sided"].defender is parts.sided_defender is built["rein_ead_sided_random"].defender
    assert DEFENSES["rein_ead_sided"].stages == ("oapa", "offline", "sided")
    assert not DEFENSES["rein_ead"].departs and "adversarial training" in DEFENSES["rein_ead_sided"].departs
    assert built["ead"].policy == "mean"
    assert built["sac"].segmenter is parts.segmenter and built["pz_dagger"].segmenter is parts.segmenter_dagger
    assert DEFENSES["sac_dagger"].stages == ("segmenter_dagger",) and DEFENSES["jpeg"].stages == ()
    assert built["ead"].defender is parts.ead_defender and built["ead"].horizon == 3
    assert DEFENSES["ead"].stages == ("oapa", "offline", "ead")
    assert built["rein_ead_tour"].policy == "tour" and not built["rein_ead_tour"].stochastic
    assert DEFENSES["rein_ead_tour"].stages == ("oapa", "offline", "online", "tour")


def test_the_fixed_tour_takes_its_actions_on_every_scene(parts):
    tour = create_defense("rein_ead_tour", parts)
    scenes = [parts.body.world.scene("test", index, patched=False) for index in range(3)]
    response = tour.respond(scenes, None, np.zeros((3, 2)))
    assert torch.equal(response.actions, parts.fixed_tour.for_batch(3))
    np.testing.assert_allclose(response.states[-1].numpy(), [[30.0, 0.0]] * 3)


def test_a_defender_without_its_trained_model_or_name_is_refused(parts):
    with pytest.raises(ConfigError, match="defender pz needs the trained segmenter"):
        build_defenses(("undefended", "pz"), replace(parts, segmenter=None))
    with pytest.raises(ConfigError, match="defender doa needs the trained doa_backbone"):
        build_defenses(("doa",), replace(parts, doa_backbone=None))
    with pytest.raises(ConfigError, match="defender ead needs the trained ead_defender"):
        build_defenses(("ead",), replace(parts, ead_defender=None))
    with pytest.raises(ConfigError, match="defender rein_ead_sided needs the trained sided_defender"):
        build_defenses(("rein_ead_sided",), replace(parts, sided_defender=None))
    with pytest.raises(ConfigError, match="unknown defenders jpg"):
        build_defenses(("jpg",), parts)
    assert list(build_defenses(DEMO_DEFENSES, replace(parts, segmenter=None, doa_backbone=None, ead_defender=None,
                                                      sided_defender=None))) == list(DEMO_DEFENSES)  # the run's own


@pytest.mark.parametrize("policy_input", ["belief", "state"])
def test_only_a_learned_policy_reading_the_belief_can_be_steered_by_a_patch(parts, policy_input):
    def reading(defender):
        defender = copy.deepcopy(defender)
        defender.config = replace(defender.config, policy_input=policy_input)
        return defender

    built = build_defenses(tuple(DEFENSES), replace(parts, defender=reading(parts.defender),
                                                    ead_defender=reading(parts.ead_defender),
                                                    sided_defender=reading(parts.sided_defender)))
    steered = [name for name, defense in built.items() if defense.steered_by_views]
    assert steered == (["ead", "rein_ead", "rein_ead_sided"] if policy_input == "belief" else [])


def test_parameters_default_to_the_papers_settings_and_are_checked_when_built(parts):
    assert create_defense("jpeg", parts).quality == 75 and create_defense("jpeg", parts, quality=50).quality == 50
    lgs = create_defense("lgs", parts, threshold=0.2)
    assert (lgs.window, lgs.overlap, lgs.threshold, lgs.factor) == (3, 1, 0.2, 2.3)  # 15 and 5 scaled to 64 px
    views = clean_training_views(parts.body)  # the purifiers' thresholds: calibrated on these
    assert create_defense("lgs", parts).threshold == calibrate_threshold(views, 3, 1, 0.02)
    assert create_defense("lgs", parts, share=0.1).threshold < create_defense("lgs", parts).threshold
    assert create_defense("pad", parts).levels == calibrate_levels(views, 0.002)
    assert create_defense("pad", parts, share=0.02).levels.threshold < create_defense("pad", parts).levels.threshold
    dagger = create_defense("sac_dagger", parts, margin=0)
    assert (dagger.name, dagger.segmenter, dagger.threshold, dagger.min_area, dagger.margin) == \
        ("sac_dagger", parts.segmenter_dagger, 0.5, 8, 0)
    assert create_defense("pz", parts, threshold=0.7).threshold == 0.7
    assert DEFENSES["sac"].parameters == ("threshold", "min_area", "margin") and DEFENSES["doa"].parameters == ()
    assert DEFENSES["pz_dagger"].needs == ("segmenter_dagger",) and DEFENSES["rein_ead"].needs == ("defender",)
    for params, message in [({"qualty": 50}, "defender jpeg has no parameter qualty; it takes quality"),
                            ({"quality": "high"}, "defender jpeg.quality must be an integer, got 'high'"),
                            ({"quality": 0}, "JPEG quality must lie in \\[1, 95\\], got 0")]:
        with pytest.raises(ConfigError, match=message):
            create_defense("jpeg", parts, **params)
    with pytest.raises(ConfigError, match="defender rein_ead has no parameter policy; it takes none"):
        create_defense("rein_ead", parts, policy="mean")
    with pytest.raises(ConfigError, match="unknown defenders jpg; choose from undefended, random_movement, jpeg"):
        create_defense("jpg", parts)
    with pytest.raises(ConfigError, match="defender sac needs the trained segmenter"):
        create_defense("sac", replace(parts, segmenter=None), margin=2)


def test_a_registration_is_a_frozen_dataclass_that_needs_trained_parts_by_name():
    @dataclass
    class Thawed:
        def build(self, body):
            return None

    with pytest.raises(ValueError, match="needs classifier: no such trained part; choose from defender, "):
        register_defense("bad", needs=("classifier",))(JPEGSettings)
    with pytest.raises(ValueError, match="defender bad must be registered as a frozen dataclass"):
        register_defense("bad")(Thawed)
    with pytest.raises(ValueError, match="defender jpeg is registered already, by JPEGSettings"):
        register_defense("jpeg")(PADSettings)
    assert "bad" not in DEFENSES and DEFENSES["jpeg"].settings is JPEGSettings
