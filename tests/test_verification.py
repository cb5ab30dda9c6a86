"""Verification: the pair loss and judgement by hand, the LFW threshold protocol, the pairs of
the evaluation, and a tiny run through the whole chain that learns to tell identities apart."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from reinead.defenses.registry import DEMO_DEFENSES
from reinead.errors import ConfigError
from reinead.eval.scenes import held_out_scenes
from reinead.eval.verification import impostors
from reinead.models.backbone import SmallCNN, freeze
from reinead.tasks import Identities, Verification, create_task
from reinead.tasks.verification import Embedder, best_threshold, lfw_accuracy, pair_targets


@pytest.fixture(scope="module")
def verification(small_world):
    """An untrained small CNN bound as the verification task of the small world (6 training identities)."""
    torch.manual_seed(0)
    pretraining = create_task("verification", small_world)
    assert isinstance(pretraining, Identities) and pretraining.num_outputs == 6
    return pretraining.bind(freeze(SmallCNN(6)), small_world)


def test_pair_loss_and_judgement_by_hand(verification):
    task, _ = verification
    reference = torch.tensor([[1.0, 0.0], [1.0, 0.0]])
    outputs = torch.tensor([[1.0, 1.0], [1.0, 1.0]])  # cos 45 degrees = 0.7071 with the reference
    genuine = pair_targets(reference, torch.tensor([True, False]), 0.8)
    cos = 2 ** -0.5
    assert task.loss(outputs, genuine).tolist() == pytest.approx([1 - cos, 1 + cos])
    assert task.target_probability(outputs, genuine).tolist() == pytest.approx([(1 + cos) / 2, (1 - cos) / 2])
    # below the threshold 0.8: the genuine pair is rejected (wrong), the impostor pair too (right)
    assert task.correct(outputs, genuine).tolist() == [False, True]
    assert task.correct(outputs, pair_targets(reference, torch.tensor([True, False]), 0.7)).tolist() == [True, False]


def test_an_attack_raising_the_loss_dodges_and_impersonates(verification):
    """Gradient ascent on L moves the output away from a genuine reference and towards an impostor's."""
    task, _ = verification
    reference = torch.tensor([[1.0, 0.0, 0.0], [1.0, 0.0, 0.0]])
    targets = pair_targets(reference, torch.tensor([True, False]), 0.5)
    outputs = torch.tensor([[0.6, 0.8, 0.0], [0.6, 0.8, 0.0]], requires_grad=True)
    task.loss(outputs, targets).sum().backward()
    moved = outputs + 0.1 * outputs.grad
    before = torch.cosine_similarity(outputs, reference, dim=-1)
    after = torch.cosine_similarity(moved, reference, dim=-1)
    assert after[0] < before[0] and after[1] > before[1]


def test_identity_targets_use_the_frozen_classifier(verification):
    task, embedder = verification
    images = torch.rand(4, 3, 64, 64)
    embeddings = embedder(images)
    identities = torch.tensor([0, 1, 2, 3])
    logits = embedder.backbone(images)
    expected = torch.nn.functional.cross_entropy(logits, identities, reduction="none")
    assert task.loss(embeddings, identities).tolist() == pytest.approx(expected.tolist(), rel=1e-5)
    assert task.correct(embeddings, identities).tolist() == (logits.argmax(1) == identities).tolist()


def test_embedder_centres_the_features_on_the_training_identities(small_world, verification):
    _, embedder = verification
    assert isinstance(embedder, Embedder)
    images = small_world.render([small_world.scene("train", i, patched=False) for i in range(6)],
                                np.zeros((6, 2))).image
    with torch.no_grad():
        assert embedder(images).mean(0).abs().max().item() < 1e-5


def test_identity_labels_exist_for_the_training_split_only(small_world):
    pretraining = create_task("verification", small_world)
    assert pretraining.labels(small_world, "train").tolist() == list(range(6))
    with pytest.raises(ConfigError, match="training split"):
        pretraining.labels(small_world, "test")


def test_held_out_labels_are_genuine_pairs_with_the_clean_front_view(small_world, verification):
    task, embedder = verification
    targets = task.labels(small_world, "test")
    assert targets.shape == (6, 2 + embedder.num_features) and targets[:, 0].eq(1).all()
    front = small_world.render([small_world.scene("test", i, patched=False) for i in range(6)], np.zeros((6, 2)))
    with torch.no_grad():
        assert task.loss(embedder(front.image), targets).abs().max().item() < 1e-5


def test_fuse_is_the_normalised_mean_direction(verification):
    task, _ = verification
    views = torch.tensor([[[2.0, 0.0]], [[0.0, 5.0]]])
    assert task.fuse(views)[0].tolist() == pytest.approx([2 ** -0.5, 2 ** -0.5])


def test_best_threshold_sweep_by_hand():
    similarities = np.array([0.9, 0.8, 0.4, 0.7, 0.3, 0.1])
    genuine = np.array([True, True, True, False, False, False])
    # accept >= t: t in (0.7, 0.8] misses the genuine 0.4, t in (0.3, 0.4] accepts the impostor 0.7:
    # 5/6 each, the best there is; the tie goes to the lower, the midpoint 0.35
    threshold, accuracy = best_threshold(similarities, genuine)
    assert threshold == pytest.approx(0.35) and accuracy == pytest.approx(5 / 6)
    threshold, accuracy = best_threshold(np.array([0.2, 0.6]), np.array([False, True]))
    assert threshold == pytest.approx(0.4) and accuracy == 1.0


def test_lfw_accuracy_chooses_each_folds_threshold_on_the_others():
    rng = np.random.default_rng(0)
    genuine = np.r_[np.ones(50, bool), np.zeros(50, bool)]
    separable = np.where(genuine, rng.uniform(0.6, 1.0, 100), rng.uniform(-1.0, 0.4, 100))
    assert lfw_accuracy(separable, genuine) == 1.0
    noise = rng.uniform(-1, 1, 100)
    assert 0.3 < lfw_accuracy(noise, genuine) < 0.7
    with pytest.raises(ConfigError, match="at least 10 pairs"):
        lfw_accuracy(np.zeros(5), np.ones(5, bool))


def test_impostors_are_other_identities_of_the_same_class(small_world):
    from reinead.world.dynamics import OrbitDynamics

    data = held_out_scenes(small_world, OrbitDynamics(), 0)
    partners = impostors(data)
    labels = data.labels.numpy()
    assert (partners != np.arange(len(labels))).all()
    assert (labels[partners] == labels).all()


@pytest.mark.slow
def test_demo_verification_runs_and_learns_above_chance(tmp_path, seed_stages):
    """The tiny preset through the CLI: results in the promised shape, and an LFW accuracy
    of the trained Rein-EAD above the 50 % of guessing."""
    from reinead.cli import main

    out = seed_stages(tmp_path / "verification", "verification")  # shared with the evaluate test
    assert main(["demo", "--task", "verification", "--preset", "tiny", "--out", str(out),
                 "--set", "online.iterations=2"]) == 0
    results = json.loads((out / "results.json").read_text())
    assert results["task"] == "verification"
    defenders = results["defenders"]
    assert set(defenders) == set(DEMO_DEFENSES)
    for entry in defenders.values():
        assert set(entry["asr"]) == {f"{mode}_{attack}" for mode in ("impersonation", "dodging")
                                     for attack in ("mim", "eot", "usp", "worst_case")}
        for mode in ("impersonation", "dodging"):  # a pair broken by any attack of its mode
            asr = entry["asr"]
            assert asr[f"{mode}_worst_case"] >= max(asr[f"{mode}_{a}"] for a in ("mim", "eot", "usp"))
    assert defenders["rein_ead"]["clean_accuracy"] > 0.55
    assert defenders["undefended"]["clean_accuracy"] > 0.55
    text = (out / "results.md").read_text()
    assert "Impersonation" in text and "Dodging" in text
    assert (out / "episode.png").is_file()


def test_task_names_are_checked():
    from reinead.train.run_config import RunConfig

    with pytest.raises(ConfigError, match="unknown task"):
        RunConfig(task="segmentation")


def test_the_bound_task_is_verification(verification):
    task, embedder = verification
    assert isinstance(task, Verification) and task.num_outputs == embedder.num_features


def test_an_arcface_backbone_trains_restores_and_embeds(small_world):
    """A backbone pre-trained with the angular margin comes back from its checkpoint with the same
    embeddings, and its identity classifier's logits are s times cosines; detection, with no
    classes, refuses the margin."""
    from reinead.tasks.detection import Detection
    from reinead.train.backbone import BackboneConfig, train_backbone
    from reinead.train.run_config import RunConfig
    from reinead.train.trained import restore_backbone
    from reinead.world.dynamics import OrbitDynamics

    config = RunConfig(task="verification", backbone=BackboneConfig(epochs=1, views_per_instance=2, margin=0.3))
    pretraining = create_task("verification", small_world)
    torch.manual_seed(0)
    backbone, _ = train_backbone(small_world, pretraining, OrbitDynamics(), config.backbone)
    task, embedder, _ = restore_backbone({"state": backbone.state_dict(), "metrics": {}}, config, small_world, "cpu")
    images = small_world.render([small_world.scene("test", 0, patched=False)], np.zeros((1, 2))).image
    assert torch.allclose(embedder.backbone(images), backbone.eval()(images))
    logits = task.logits(embedder(images))
    assert logits.abs().max() <= config.backbone.scale + 1e-4
    with pytest.raises(ConfigError, match="no classes"):
        train_backbone(small_world, Detection(), OrbitDynamics(), config.backbone)
