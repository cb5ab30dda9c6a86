"""The defender registry: every name builds the defender of that name from a run's parts, in the
paper's order, the moving ones at the dynamics' horizon, and a missing trained model is refused."""

import copy
from dataclasses import replace

import pytest

from reinead.defenses.base import Embodiment
from reinead.defenses.registry import DEFENSES, DEMO_DEFENSES, DefenseParts, build_defenses
from reinead.errors import ConfigError
from reinead.models.segmenter import PatchSegmenter, freeze_segmenter
from reinead.world.dynamics import OrbitDynamics


@pytest.fixture(scope="module")
def parts(trained_run):
    trained, _ = trained_run
    body = Embodiment(trained.world, trained.backbone, trained.task, OrbitDynamics(horizon=3))
    return DefenseParts(body, trained.defender, freeze_segmenter(PatchSegmenter(8)),
                        freeze_segmenter(PatchSegmenter(8)), trained.backbone, copy.deepcopy(trained.defender))


def test_every_registered_defender_builds_under_its_name(parts):
    built = build_defenses(tuple(DEFENSES), parts)
    assert list(built) == list(DEFENSES) and all(defense.name == name for name, defense in built.items())
    assert list(DEFENSES)[:2] == ["undefended", "random_movement"] and list(DEFENSES)[-1] == "rein_ead"
    horizons = {name: getattr(built[name], "horizon", None) for name in DEMO_DEFENSES}
    assert horizons == {"undefended": 0, "random_movement": 3, "rein_ead_single_view": 0, "rein_ead_random": 3,
                        "rein_ead_sweep": 3, "rein_ead_sided_sweep": 3, "rein_ead_mean": 3, "rein_ead": 3}
    assert [built[name].policy for name in ("rein_ead_random", "rein_ead_sweep", "rein_ead_mean", "rein_ead")] == \
        ["uniform", "sweep", "mean", "sample"]
    assert [name for name, defense in built.items() if defense.stochastic] == \
        ["random_movement", "rein_ead_random", "rein_ead_sided_sweep", "rein_ead"]
    assert built["rein_ead_sided_sweep"].policy == "sided_sweep"
    assert built["ead"].policy == "mean"
    assert built["sac"].segmenter is parts.segmenter and built["pz_dagger"].segmenter is parts.segmenter_dagger
    assert DEFENSES["sac_dagger"].stages == ("segmenter_dagger",) and DEFENSES["jpeg"].stages == ()
    assert built["ead"].defender is parts.ead_defender and built["ead"].horizon == 3
    assert DEFENSES["ead"].stages == ("oapa", "offline", "ead")


def test_a_defender_without_its_trained_model_or_name_is_refused(parts):
    with pytest.raises(ConfigError, match="defender pz needs the trained segmenter"):
        build_defenses(("undefended", "pz"), replace(parts, segmenter=None))
    with pytest.raises(ConfigError, match="defender doa needs the trained doa_backbone"):
        build_defenses(("doa",), replace(parts, doa_backbone=None))
    with pytest.raises(ConfigError, match="defender ead needs the trained ead_defender"):
        build_defenses(("ead",), replace(parts, ead_defender=None))
    with pytest.raises(ConfigError, match="unknown defenders jpg"):
        build_defenses(("jpg",), parts)
    assert list(build_defenses(DEMO_DEFENSES, replace(parts, segmenter=None, doa_backbone=None))) == \
        list(DEMO_DEFENSES)  # the demo's defenders need no baseline


@pytest.mark.parametrize("policy_input", ["belief", "state"])
def test_only_a_learned_policy_reading_the_belief_can_be_steered_by_a_patch(parts, policy_input):
    def reading(defender):
        defender = copy.deepcopy(defender)
        defender.config = replace(defender.config, policy_input=policy_input)
        return defender

    built = build_defenses(tuple(DEFENSES), replace(parts, defender=reading(parts.defender),
                                                    ead_defender=reading(parts.ead_defender)))
    steered = [name for name, defense in built.items() if defense.steered_by_views]
    assert steered == (["ead", "rein_ead_mean", "rein_ead"] if policy_input == "belief" else [])
