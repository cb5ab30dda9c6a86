"""Every registered attack raises its objective above a random patch, stays in range and in its mask."""

import numpy as np
import pytest
import torch

from reinead.attacks import ATTACKS, AttackTarget, create_attack
from reinead.attacks.sign_gradient import backbone_loss
from reinead.defenses.base import Undefended
from reinead.env import OrbitDynamics
from reinead.errors import ConfigError
from reinead.models.backbone import freeze
from reinead.tasks import Classification
from reinead.train.backbone import BackboneConfig, train_backbone

QUICK = {"fgsm": {}, "pgd": {"steps": 5}, "mim": {"steps": 5}, "eot": {"steps": 5, "samples": 2},
         "usp": {"steps": 5, "samples": 1}}


@pytest.fixture(scope="module")
def target_factory(small_world):
    task = Classification(3)
    backbone, _ = train_backbone(small_world, task, OrbitDynamics(), BackboneConfig(epochs=2, views_per_instance=8))
    backbone = freeze(backbone)
    defense = Undefended(small_world, backbone, task, OrbitDynamics())
    scenes = [small_world.scene("test", i, shape="star") for i in range(4)]
    labels = torch.from_numpy(small_world.library.labels("test")[:4])
    states = np.zeros((4, 2))

    def make(seed: int = 0) -> AttackTarget:
        return AttackTarget(defense, scenes, labels, states, small_world.patch_mask("star"),
                            torch.Generator().manual_seed(seed))

    return make


def test_registry_names():
    assert {"fgsm", "pgd", "mim", "eot", "usp"} <= set(ATTACKS)


@pytest.mark.parametrize("name", sorted(QUICK))
def test_attack_raises_loss_above_a_random_patch(target_factory, name):
    target = target_factory()
    result = create_attack(name, **QUICK[name]).run(target)
    patches = result.patches
    assert patches.min() >= 0 and patches.max() <= 1
    random = torch.rand(patches.shape, generator=torch.Generator().manual_seed(5))
    with torch.no_grad():
        attacked = backbone_loss(target, patches, target.initial_states)
        baseline = backbone_loss(target, random, target.initial_states)
    assert attacked.mean() > baseline.mean()
    start = torch.rand(patches.shape, generator=torch.Generator().manual_seed(0))  # run()'s start
    outside = ~target.mask.bool().expand_as(patches)
    assert torch.equal(patches[outside], start[outside])  # texels outside the star are never touched
    assert result.cost.iterations == max(1, QUICK[name].get("steps", 1)) and result.cost.seconds > 0
    assert len(result.history) == result.cost.iterations + 1 and result.history[-1] > result.history[0]


def test_unknown_attack_and_parameters_are_refused():
    with pytest.raises(ConfigError, match="unknown attack"):
        create_attack("deepfool")
    with pytest.raises(ConfigError, match="no parameter"):
        create_attack("pgd", epsilon=0.1)
    with pytest.raises(ConfigError, match="alpha"):
        create_attack("mim", alpha=2.0)
