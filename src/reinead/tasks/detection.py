"""Detection: where is the object, and is it there at all? (paper section 4.3)

A single-class, single-object detector, small enough to train here: the world's detection
scenes hold one target (the object the camera orbits) in a textured room among distractors
of other classes, and the target's box comes from the renderer's object mask
(`boxes_from_mask`). The output y_t is five numbers: an objectness logit and the box
(centre x, centre y, width, height through a sigmoid, as shares of the image side). The
objectness is trained towards the IoU of the predicted box with the true one, as YOLO's is,
so it says how well the object is found; the box by an L1 and a generalised-IoU loss.

What the defender answers is the object's box in the episode's first view s_0 (the image it
is asked about, the front view in the detection presets): the camera's moves gather evidence
for that answer, and the targets stay one per scene as the task interface has them. The
passive detector (the backbone) is pre-trained on the box of every random view it sees
(`view_labels`). A hiding attack (Thys et al. 2019) lowers the objectness; a detection counts
when its objectness clears `confidence`, and the figure is AP@[.50:.95] by the COCO
evaluation (`average_precision`, pycocotools).
"""

from __future__ import annotations

import contextlib
import io
from weakref import WeakKeyDictionary

import numpy as np
import torch
import torch.nn.functional as F

from reinead.tasks.base import Task
from reinead.world.boxes import boxes_from_mask


def decode(outputs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """B objectness logits and B x 4 boxes (x0, y0, x1, y1) as shares of the image side."""
    centre, size = torch.sigmoid(outputs[:, 1:3]), torch.sigmoid(outputs[:, 3:5])
    return outputs[:, 0], torch.cat([centre - size / 2, centre + size / 2], dim=1)


def present_in(targets: torch.Tensor) -> torch.Tensor:
    """B floats: 1 where the target box has an area, 0 for the empty box of an absent target."""
    return ((targets[:, 2:] > targets[:, :2]).all(1)).float()


def box_iou(a: torch.Tensor, b: torch.Tensor, generalised: bool = False) -> torch.Tensor:
    """B IoUs (or generalised IoUs, Rezatofighi et al. 2019) of paired xyxy boxes."""
    low, high = torch.maximum(a[:, :2], b[:, :2]), torch.minimum(a[:, 2:], b[:, 2:])
    inter = (high - low).clamp_min(0).prod(1)
    union = (a[:, 2:] - a[:, :2]).clamp_min(0).prod(1) + (b[:, 2:] - b[:, :2]).clamp_min(0).prod(1) - inter
    iou = inter / union.clamp_min(1e-9)
    if not generalised:
        return iou
    hull = (torch.maximum(a[:, 2:], b[:, 2:]) - torch.minimum(a[:, :2], b[:, :2])).prod(1).clamp_min(1e-9)
    return iou - (hull - union) / hull


def target_boxes(world, scenes, states: np.ndarray, chunk: int = 256) -> torch.Tensor:
    """N x 4 boxes of the scenes' targets seen from the states, as shares of the image side."""
    boxes = []
    with torch.no_grad():
        for start in range(0, len(scenes), chunk):
            mask = world.render(scenes[start:start + chunk], states[start:start + chunk]).object_mask
            boxes.append(boxes_from_mask(mask)[0] / world.config.image_size)
    return torch.cat(boxes)


class Detection(Task):
    """Single-object detection with an objectness score.

    Args:
        confidence: objectness below which a detection is dropped (YOLOv5 detect.py's default, 0.25).
        box_weight: weight of the box terms against the objectness term in L.
    """

    name = "detection"
    num_outputs = 5
    absent_share = 0.25
    scored_on_answers = True

    def __init__(self, confidence: float = 0.25, box_weight: float = 5.0) -> None:
        self.confidence, self.box_weight = confidence, box_weight
        self._front: WeakKeyDictionary = WeakKeyDictionary()  # world -> split -> boxes

    def labels(self, world, split: str) -> torch.Tensor:
        """The targets' boxes in the front view (0, 0), the first view of a detection episode
        (rendered once per world and split: every training iteration asks for them)."""
        known = self._front.setdefault(world, {})
        if split not in known:
            count = world.num_scenes(split)
            known[split] = target_boxes(world, [world.scene(split, i, patched=False) for i in range(count)],
                                        np.zeros((count, 2)))
        return known[split]

    def view_labels(self, world, split: str, indices: np.ndarray, states: np.ndarray,
                    present: np.ndarray | None = None) -> torch.Tensor:
        """The box of each view (what the passive detector is pre-trained on), the empty box
        (zeros) where the target is absent."""
        present = np.ones(len(indices), bool) if present is None else present
        return target_boxes(world, [world.scene(split, int(i), patched=False, present=bool(p))
                                    for i, p in zip(indices, present, strict=True)], states)

    def loss(self, outputs: torch.Tensor, targets: torch.Tensor) -> torch.Tensor:
        """Objectness towards the IoU (towards 0 where the target is absent) plus, where it is
        present, the box terms."""
        logit, boxes = decode(outputs)
        targets = targets.to(outputs.device)
        present = present_in(targets)
        iou = box_iou(boxes, targets) * present
        objectness = F.binary_cross_entropy_with_logits(logit, iou.detach(), reduction="none")
        box = F.l1_loss(boxes, targets, reduction="none").sum(1) + 1 - box_iou(boxes, targets, generalised=True)
        return objectness + self.box_weight * box * present

    def attack_loss(self, outputs: torch.Tensor, targets: torch.Tensor) -> torch.Tensor:
        """The hiding loss: -log sigmoid(objectness), which rises as the object disappears."""
        return F.softplus(-outputs[:, 0])

    def entropy(self, outputs: torch.Tensor) -> torch.Tensor:
        """Binary entropy of the objectness."""
        logit = outputs[:, 0]
        p = torch.sigmoid(logit)
        return -(p * F.logsigmoid(logit) + (1 - p) * F.logsigmoid(-logit))

    def target_probability(self, outputs: torch.Tensor, targets: torch.Tensor) -> torch.Tensor:
        """The objectness times the IoU with the true box; where the target is absent, one less
        the objectness."""
        logit, boxes = decode(outputs)
        targets = targets.to(outputs.device)
        score = torch.sigmoid(logit)
        return torch.where(present_in(targets) > 0, score * box_iou(boxes, targets), 1 - score)

    def correct(self, outputs: torch.Tensor, targets: torch.Tensor) -> torch.Tensor:
        """Detected (objectness >= confidence) with IoU >= 0.5; where the target is absent, nothing found."""
        logit, boxes = decode(outputs.detach())
        targets = targets.to(outputs.device)
        found = torch.sigmoid(logit) >= self.confidence
        right = torch.where(present_in(targets) > 0, found & (box_iou(boxes, targets) >= 0.5), ~found)
        return right.cpu()

    def fuse(self, outputs: torch.Tensor) -> torch.Tensor:
        """The mean objectness over the views with the first view's box: later views see the
        object from elsewhere, so their boxes are not boxes in the first view."""
        return torch.cat([outputs[:, :, :1].mean(0), outputs[0, :, 1:]], dim=1)


def average_precision(outputs: torch.Tensor, targets: torch.Tensor, confidence: float = 0.25,
                      image_size: float = 1.0) -> float:
    """AP@[.50:.95] of B detections (one per image, dropped below `confidence`) against one true
    box per image, by pycocotools' COCO evaluation (boxes scaled to pixels by `image_size`)."""
    from pycocotools.coco import COCO
    from pycocotools.cocoeval import COCOeval

    logit, boxes = decode(outputs.detach().cpu().float())
    scores = torch.sigmoid(logit)

    def xywh(box: torch.Tensor) -> list[float]:
        x0, y0, x1, y1 = (image_size * box).tolist()
        return [x0, y0, x1 - x0, y1 - y0]

    truth = COCO()
    truth.dataset = {"images": [{"id": i} for i in range(len(targets))], "categories": [{"id": 1}],
                     "annotations": [{"id": i + 1, "image_id": i, "category_id": 1, "bbox": xywh(box), "iscrowd": 0,
                                      "area": xywh(box)[2] * xywh(box)[3]} for i, box in enumerate(targets.cpu())]}
    detections = [{"image_id": i, "category_id": 1, "bbox": xywh(box), "score": float(score)}
                  for i, (box, score) in enumerate(zip(boxes, scores, strict=True)) if score >= confidence]
    if not detections:
        return 0.0
    with contextlib.redirect_stdout(io.StringIO()):  # pycocotools prints its progress
        truth.createIndex()
        evaluation = COCOeval(truth, truth.loadRes(detections), "bbox")
        evaluation.evaluate()
        evaluation.accumulate()
        evaluation.summarize()
    return max(float(evaluation.stats[0]), 0.0)
