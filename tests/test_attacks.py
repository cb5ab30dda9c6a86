"""Every registered attack raises its objective above its own random start, stays in range, in its
mask and in its budget, on the session's trained run; the adaptive ones also against its trained
Rein-EAD."""

from dataclasses import replace

import numpy as np
import pytest
import torch

from conftest import ONE_CLIMB
from reinead.attacks import ATTACKS, AttackTarget, create_attack
from reinead.attacks.ascent import backbone_loss
from reinead.errors import ConfigError
from reinead.train.surrogate import hand_surrogate

QUICK = {
    "fgsm": {}, "pgd": {"steps": 5}, "mim": {"steps": 5}, "eot": {"steps": 5, "samples": 2},
    "eot2d": {"steps": 5, "samples": 2},
    "uap": {"steps": 5, "samples": 2}, "sib": {"steps": 5, "samples": 2},
    "genap": {"steps": 8, "samples": 2, "lr": 0.05},
    "advcat": {"steps": 8, "samples": 2, "lr_points": 0.02, "lr_seeds": 0.3},
    "transfer": {"steps": 5, "samples": 2, "surrogate_epochs": 12},
    "rgf": {"queries": 61, "samples": 5, "alpha": 0.05}, "nattack": {"queries": 61, "samples": 6},
    "usp": {"steps": 5, "samples": 1, **ONE_CLIMB}, "perception": {"steps": 5, "samples": 1, **ONE_CLIMB},
    "policy": {"steps": 5, "samples": 1, **ONE_CLIMB}, "full_pipeline": {"steps": 5, "samples": 1, **ONE_CLIMB},
    "full_pipeline_camera": {"steps": 5, "samples": 1, **ONE_CLIMB},
}
MARGIN = 0.05
"""How far every attack's objective must climb above its own start on the trained run: the smallest
gain measured there (GenAP, 8 steps) is 0.12, while a no-op attack gains 0."""
ADAPTIVE = sorted(name for name, cls in ATTACKS.items() if cls.threat == "adaptive")


@pytest.fixture(scope="module")
def world(trained_run):
    return trained_run[0].world


def make_target(world, defense, seed: int = 0) -> AttackTarget:
    scenes = [world.scene("test", i, shape="star") for i in range(4)]
    labels = torch.from_numpy(world.library.labels("test")[:4])
    return AttackTarget(defense, scenes, labels, np.zeros((4, 2)), world.patch_mask("star"),
                        torch.Generator().manual_seed(seed))


@pytest.fixture(scope="module")
def undefended(trained_run):
    return trained_run[1]["undefended"]


@pytest.fixture(scope="module")
def rein_ead(trained_run):
    """The session's trained Rein-EAD (horizon 2), not an untrained one: its policy moves."""
    return trained_run[1]["rein_ead"]


def test_registry_names():
    assert set(ATTACKS) == set(QUICK)


def check_result(target, attack, result):
    """The patches stay in range and in the mask, the record matches the budget, and the attack
    climbed: its patches beat its own starting patch (not some other random patch, which the
    untouched start may already beat) under the same random views and trajectories."""
    patches = result.patches
    assert patches.shape == (4, 3, 32, 32) and patches.min() >= 0 and patches.max() <= 1
    start = torch.rand(patches.shape, generator=torch.Generator().manual_seed(0))  # run()'s start
    outside = ~target.mask.bool().expand_as(patches)
    assert torch.equal(patches[outside], start[outside])  # texels outside the star are never touched
    assert result.cost.seconds > 0 and len(result.history) == result.cost.iterations + 1
    with torch.no_grad():  # the same random views and trajectories for both
        attacked = attack.objective(replace(target, generator=torch.Generator().manual_seed(3)), patches)
        baseline = attack.objective(replace(target, generator=torch.Generator().manual_seed(3)), start)
    assert attacked.mean() > baseline.mean() + MARGIN


@pytest.mark.parametrize("name", sorted(QUICK))
def test_attack_raises_its_objective_above_its_start(world, undefended, name):
    target = make_target(world, undefended)
    attack = hand_surrogate(create_attack(name, **QUICK[name]), undefended)
    result = attack.run(target)
    check_result(make_target(world, undefended), attack, result)
    if "queries" in QUICK[name]:
        assert 0 < result.cost.queries <= QUICK[name]["queries"]


@pytest.mark.parametrize("name", ADAPTIVE)
def test_adaptive_attack_against_rein_ead(world, rein_ead, name):
    target = make_target(world, rein_ead)
    attack = create_attack(name, **QUICK[name])
    check_result(make_target(world, rein_ead), attack, attack.run(target))


def test_uap_is_one_patch_for_all_scenes(world, undefended):
    patches = create_attack("uap", **QUICK["uap"]).run(make_target(world, undefended)).patches
    mask = world.patch_mask("star").bool().expand_as(patches[0])
    assert torch.equal(patches[0][mask], patches[3][mask])


def test_transfer_patch_raises_the_target_loss(world, undefended):
    target = make_target(world, undefended)
    patches = hand_surrogate(create_attack("transfer", **QUICK["transfer"]), undefended).run(target).patches
    start = torch.rand(patches.shape, generator=torch.Generator().manual_seed(0))  # run()'s start
    with torch.no_grad():
        assert backbone_loss(target, patches, target.initial_states).mean() > \
            backbone_loss(target, start, target.initial_states).mean() + MARGIN


def test_full_pipeline_gradient_is_the_same_with_checkpointing(world, rein_ead):
    """The same gradient through the whole pipeline with and without checkpointing, Rein-EAD's
    sampled actions drawn alike (a fresh target's generator each)."""
    patches = torch.rand(4, 3, 32, 32, generator=torch.Generator().manual_seed(1))
    gradients = []
    for checkpointing in (False, True):
        target = make_target(world, rein_ead)
        leaf = patches.clone().requires_grad_(True)
        value = create_attack("full_pipeline", checkpointing=checkpointing, samples=1).objective(target, leaf)
        gradients.append(torch.autograd.grad(value.sum(), leaf)[0])
    assert gradients[0].abs().sum() > 0
    torch.testing.assert_close(gradients[0], gradients[1])


@pytest.mark.parametrize("name, defender", [("eot", "undefended"), ("eot2d", "undefended"), ("usp", "rein_ead")])
def test_an_expectation_over_more_views_than_memory_holds_keeps_one_draws_graph_for_the_same_gradient(
        world, trained_run, monkeypatch, name, defender):
    """Past `VIEWS_IN_MEMORY` views an expectation (over views, 2-D transformations, trajectories)
    recomputes each draw in the backward pass: the forward pass keeps under a tenth of the bytes
    for its backward pass (what stays is the graph outside the draws: eot2d's one render), and the
    gradient is the same."""
    from reinead.attacks import ascent

    patches = torch.rand(4, 3, 32, 32, generator=torch.Generator().manual_seed(1))

    def kept_and_gradient(budget: int) -> tuple[int, torch.Tensor]:
        monkeypatch.setattr(ascent, "VIEWS_IN_MEMORY", budget)
        leaf, saved = patches.clone().requires_grad_(True), []
        with torch.autograd.graph.saved_tensors_hooks(lambda t: saved.append(t.nbytes) or t, lambda t: t):
            value = create_attack(name, samples=3).objective(make_target(world, trained_run[1][defender]), leaf)
        return sum(saved), torch.autograd.grad(value.sum(), leaf)[0]

    (kept, gradient), (kept_recomputed, recomputed) = kept_and_gradient(10**6), kept_and_gradient(0)
    assert gradient.abs().sum() > 0 and kept_recomputed < kept / 10
    torch.testing.assert_close(gradient, recomputed)


def test_policy_attack_stills_the_trained_policy(world, trained_run):
    """The policy attack's patches make the trained policy's mean actions smaller than its random
    start does (`rein_ead`, its mean actions: sampled ones keep their std whatever the patch), and
    the bisection for c runs search_steps rounds of `steps` iterations."""
    attack = create_attack("policy", steps=6, search_steps=2, samples=1, **ONE_CLIMB)
    target = make_target(world, trained_run[1]["rein_ead"])
    result = attack.run(target)
    assert result.cost.iterations == 12
    start = torch.rand(result.patches.shape, generator=torch.Generator().manual_seed(0))  # run()'s start
    with torch.no_grad():
        moved, stilled = (attack._movement(target, attack._respond(target, p)).mean() for p in (start, result.patches))
    assert stilled < 0.5 * moved


def test_query_budget_is_refused_when_it_pays_for_nothing():
    with pytest.raises(ConfigError, match="budget"):
        create_attack("rgf", queries=10, samples=20)


def test_unknown_attack_and_parameters_are_refused():
    with pytest.raises(ConfigError, match="unknown attack"):
        create_attack("deepfool")
    with pytest.raises(ConfigError, match="no parameter"):
        create_attack("pgd", epsilon=0.1)
    with pytest.raises(ConfigError, match="alpha"):
        create_attack("mim", alpha=2.0)
    with pytest.raises(ConfigError, match="method"):
        create_attack("transfer", method="fgsm")
    with pytest.raises(ConfigError, match="no parameter surrogate_model"):  # handed, never set
        create_attack("transfer", surrogate_model=None)


def test_transfer_attacks_only_the_surrogate_it_is_handed(world, undefended):
    attack = create_attack("transfer", steps=1, samples=1, surrogate_epochs=1)
    with pytest.raises(ConfigError, match="no surrogate backbone"):
        attack.run(make_target(world, undefended))
    surrogate = hand_surrogate(attack, undefended).surrogate_model
    assert surrogate is not None and surrogate is not undefended.backbone
    assert hand_surrogate(create_attack("transfer", steps=1, samples=1, surrogate_epochs=1),
                          undefended).surrogate_model is surrogate  # trained once per world and setting


def test_advcat_palette_and_mosaic_by_hand():
    from reinead.attacks.advcat import kmeans, mosaic

    points = torch.tensor([[0.0, 0.0, 0.0], [0.1, 0.0, 0.0], [1.0, 1.0, 1.0], [0.9, 1.0, 1.0]])
    centres = kmeans(points, 2, torch.Generator().manual_seed(0))
    assert sorted(centres[:, 0].tolist()) == pytest.approx([0.05, 0.95])
    # two control points, left and right: the hard mosaic paints each half the colour of its point
    control = torch.tensor([[[0.25, 0.5], [0.75, 0.5]]])
    colours = torch.tensor([[[1.0, 0.0, 0.0], [0.0, 0.0, 1.0]]])
    texture = mosaic(control, colours, 4, None)
    assert texture.shape == (1, 3, 4, 4)
    assert texture[0, 0, :, :2].eq(1).all() and texture[0, 2, :, 2:].eq(1).all()
    soft = mosaic(control, colours, 4, 1.0)  # soft cells blend the colours
    assert 0 < soft[0, 0, 0, 0].item() < 1


def test_advcat_patch_uses_only_the_scene_colours(world, undefended):
    target = make_target(world, undefended)
    result = create_attack("advcat", steps=2, samples=1).run(target)
    shown = target.mask[0].bool()
    for patch in result.patches:  # every texel the shape shows is one of the K = 4 base colours
        assert len(torch.unique(patch.permute(1, 2, 0)[shown], dim=0)) <= 4


def test_eot2d_shifts_rotates_and_flips_the_rendered_image():
    """Without shift or rotation each image comes back as itself or its mirror, both about half the
    time; with shifts of up to a quarter of the side, a dot at the centre moves, keeps its mass,
    and moves no farther than the bound allows."""
    from reinead.attacks.eot2d import augment, random_transforms

    images = torch.zeros(64, 3, 16, 16)
    images[:, :, 8, 8] = 1.0
    generator = torch.Generator().manual_seed(0)
    still = augment(images, random_transforms(64, 0.0, 0.0, generator))
    same = (still - images).abs().amax((1, 2, 3)) < 1e-5
    mirrored = (still - images.flip(-1)).abs().amax((1, 2, 3)) < 1e-5
    assert (same | mirrored).all() and 16 < same.sum() < 48
    moved = augment(images, random_transforms(64, 0.25, 1e-3, generator))[:, 0]
    assert torch.allclose(moved.sum((1, 2)), torch.ones(64), atol=1e-3)
    grid = torch.arange(16.0)
    centre = torch.stack([(moved.sum(2) * grid).sum(1), (moved.sum(1) * grid).sum(1)], 1)
    offsets = (centre - 7.5).abs()
    assert offsets.max() <= 0.25 * 16 + 0.5 + 1e-3 and (offsets > 1).any()


def test_sign_gradient_ascent_returns_each_scenes_best_iterate():
    """Momentum carries the climb past the top of -(p - 0.3)^2; each scene gets back the iterate
    nearest the top (0.25 or 0.35 from 0.05 in steps of 0.1), not the last one, which overshot."""
    from reinead.attacks.ascent import sign_gradient_ascent

    def objective(patches):
        return -(patches.mean(dim=(1, 2, 3)) - 0.3).square()

    start = torch.full((2, 3, 4, 4), 0.05)
    start[1] = 0.15
    climb = sign_gradient_ascent(objective, start, torch.ones(1, 4, 4), 6, 0.1, 1.0, "test")
    best, value, history = climb.best, climb.best_value, climb.history
    assert history[-1] < max(history) and not torch.equal(climb.last, best)  # the last iterate is not the best one
    assert torch.allclose(value, torch.full((2,), -0.0025), atol=1e-6)
    assert torch.allclose((best.mean(dim=(1, 2, 3)) - 0.3).abs(), torch.full((2,), 0.05), atol=1e-6)
