"""Detection: boxes, IoU and the COCO AP against hand computations, the hiding loss, the task's
view-dependent targets, and a tiny run through the whole chain that beats a constant box."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
import torch

from conftest import DETECTION_RUN
from reinead.config import from_dict
from reinead.defenses.registry import DEMO_DEFENSES
from reinead.tasks import Detection, create_task
from reinead.tasks.detection import average_precision, box_iou, decode
from reinead.world.world import World, WorldConfig


def encode(boxes: torch.Tensor, objectness: float) -> torch.Tensor:
    """The outputs whose decoding gives these xyxy boxes (shares of the side) and objectness."""
    centre, size = (boxes[:, :2] + boxes[:, 2:]) / 2, boxes[:, 2:] - boxes[:, :2]
    logit = torch.full((len(boxes), 1), math.log(objectness / (1 - objectness)))
    return torch.cat([logit, torch.logit(centre), torch.logit(size)], dim=1)


def test_decode_inverts_encode_and_iou_by_hand():
    boxes = torch.tensor([[0.1, 0.2, 0.5, 0.6], [0.0, 0.0, 0.5, 0.5]])
    logit, decoded = decode(encode(boxes, 0.8))
    assert torch.sigmoid(logit).tolist() == pytest.approx([0.8, 0.8])
    assert decoded.tolist() == [pytest.approx(b, abs=1e-6) for b in boxes.tolist()]
    a, b = torch.tensor([[0.0, 0.0, 2.0, 2.0]]), torch.tensor([[1.0, 1.0, 3.0, 3.0]])
    assert box_iou(a, b).item() == pytest.approx(1 / 7)  # overlap 1, union 4 + 4 - 1
    assert box_iou(a, b, generalised=True).item() == pytest.approx(1 / 7 - (9 - 7) / 9)  # hull 3 x 3


def test_average_precision_by_hand():
    truth = torch.tensor([[0.0, 0.0, 0.5, 0.5], [0.5, 0.5, 1.0, 1.0]])
    assert average_precision(encode(truth, 0.9), truth) == pytest.approx(1.0)
    # the second object hidden (objectness under the confidence): recall 1/2 at precision 1, so
    # 51 of COCO's 101 recall points have precision 1
    hidden = encode(truth, 0.9)
    hidden[1, 0] = -5.0
    assert average_precision(hidden, truth) == pytest.approx(51 / 101, abs=1e-4)
    # IoU 0.72 with both: matched at the thresholds .50 to .70, 5 of the 10
    short = truth.clone()
    short[:, 3] = short[:, 1] + 0.36
    assert average_precision(encode(short, 0.9), truth) == pytest.approx(0.5, abs=1e-4)
    assert average_precision(encode(truth, 0.1), truth) == 0.0  # nothing above the confidence


def test_loss_hiding_loss_entropy_correct_and_fuse():
    task = Detection()
    truth = torch.tensor([[0.2, 0.2, 0.6, 0.7]])
    right, wrong = encode(truth, 0.9), encode(torch.tensor([[0.6, 0.6, 0.9, 0.9]]), 0.9)
    assert task.loss(right, truth).item() < task.loss(wrong, truth).item()
    assert task.correct(right, truth).tolist() == [True] and task.correct(wrong, truth).tolist() == [False]
    assert task.correct(encode(truth, 0.1), truth).tolist() == [False]  # found nothing
    assert task.attack_loss(encode(truth, 0.2), truth).item() > task.attack_loss(right, truth).item()
    assert task.entropy(encode(truth, 0.5)).item() == pytest.approx(math.log(2))
    views = torch.stack([encode(truth, 0.9), encode(torch.tensor([[0.0, 0.0, 0.3, 0.3]]), 0.5)])
    fused = task.fuse(views)
    assert fused[0, 0].item() == pytest.approx((math.log(9) + 0.0) / 2)
    assert decode(fused)[1].tolist() == [pytest.approx(b, abs=1e-6) for b in truth.tolist()]


@pytest.fixture(scope="module")
def room_world() -> World:
    return World(WorldConfig(classes=("mug", "car", "table"), train_instances=2, test_instances=2, ground=True,
                             distractors=2, patch_fraction=0.25))


def test_targets_are_the_boxes_of_the_object_mask(room_world):
    task = create_task("detection", room_world)
    front = task.labels(room_world, "test")
    assert front.shape == (6, 4) and ((front >= 0) & (front <= 1)).all()
    states = np.array([[0.0, 0.0], [50.0, 30.0]])
    seen = task.view_labels(room_world, "test", np.array([0, 0]), states)
    assert seen[0].tolist() == pytest.approx(front[0].tolist())
    assert not torch.allclose(seen[1], front[0])  # another view, another box


@pytest.mark.slow
def test_demo_detection_runs_and_beats_a_box_in_the_middle(tmp_path, seed_stages):
    from reinead.cli import main

    out = seed_stages(tmp_path / "detection", "detection", DETECTION_RUN)  # shared with the evaluate test
    settings = [arg for setting in DETECTION_RUN for arg in ("--set", setting)]
    assert main(["demo", "--task", "detection", "--preset", "tiny", "--out", str(out), *settings,
                 "--set", "online.iterations=2"]) == 0
    results = json.loads((out / "results.json").read_text())
    defenders = results["defenders"]
    assert set(defenders) == set(DEMO_DEFENSES)
    for entry in defenders.values():
        assert set(entry["ap"]) == {"eot", "uap", "sib", "advcat", "usp"}
        assert 0.0 <= entry["clean_ap"] <= 1.0
    world = World(from_dict(WorldConfig, results["config"]["run"]["world"]))
    truth = Detection().labels(world, "test")
    middle = encode(torch.tensor([[0.25, 0.25, 0.75, 0.75]]), 0.9).expand(len(truth), -1)  # a guess without looking
    constant = average_precision(middle, truth)
    assert defenders["undefended"]["clean_ap"] > constant
    assert defenders["rein_ead"]["clean_ap"] > constant
    assert (out / "episode.png").is_file() and "Clean" in (out / "results.md").read_text()


def test_absent_target_loss_and_judgement_by_hand():
    task = Detection()
    empty = torch.zeros(1, 4)
    confident = encode(torch.tensor([[0.2, 0.2, 0.6, 0.7]]), 0.9)
    # only the objectness term, towards 0: -log(1 - 0.9)
    assert task.loss(confident, empty).item() == pytest.approx(-math.log(0.1), rel=1e-4)
    assert task.correct(confident, empty).tolist() == [False]
    assert task.correct(encode(torch.tensor([[0.2, 0.2, 0.6, 0.7]]), 0.1), empty).tolist() == [True]
    assert task.target_probability(confident, empty).item() == pytest.approx(0.1, rel=1e-4)


def test_absent_scenes_show_the_surroundings_without_the_target(room_world):
    present, absent = room_world.scene("train", 0, patched=False), room_world.scene("train", 0, present=False)
    output = room_world.render([present, absent], np.zeros((2, 2)))
    assert output.object_mask[1].sum() == 0 and output.object_mask[0].sum() > 100
    outside = output.object_mask[0, 0] == 0  # off the target the two renders agree
    assert torch.allclose(output.image[0][:, outside], output.image[1][:, outside])
    task = create_task("detection", room_world)
    boxes = task.view_labels(room_world, "train", np.array([0, 0]), np.zeros((2, 2)), np.array([True, False]))
    assert boxes[1].eq(0).all() and (boxes[0, 2:] > boxes[0, :2]).all()


def test_training_episodes_leave_a_share_of_targets_out(room_world):
    from reinead.train.episodes import sample_episodes
    from reinead.world.dynamics import OrbitDynamics

    task = create_task("detection", room_world)
    episodes = sample_episodes(room_world, task, None, 64, 0.0, OrbitDynamics(initial_spread=(0.0, 0.0)),
                               np.random.default_rng(0))
    absent = ~(episodes.labels[:, 2:] > episodes.labels[:, :2]).all(1)
    assert 0.1 < absent.float().mean().item() < 0.45  # about the task's 25 %
    assert all(scene.patch is None for scene, gone in zip(episodes.scenes, absent, strict=True) if gone)
