"""Verification: is the object in view the identity it is claimed to be? (paper section 4.1)

The protocol is the face-recognition one. The backbone is pre-trained with a softmax loss
over the training identities (`Identities`, appendix C.5) and then used as an embedder: its
features are the embedding, compared by cosine similarity. On the embedded world an
identity is an object instance (two renders of one instance from different views are a
positive pair); with a mesh folder, an identity is a mesh; a face data set plugs in the same
way, one identity per face.

The defender's output y_t is an embedding in the backbone's feature space. Targets come in
two kinds, told apart by their dtype:
- training targets are identity indices (integers): L is the softmax loss of the pre-trained
  backbone's frozen identity classifier applied to y_t, as the paper maps the fused
  embedding to logits with a linear layer, and H is that softmax's entropy;
- pair targets (floats, `pair_targets`) hold a reference embedding, whether the pair is
  genuine and the acceptance threshold: a pair is accepted when cos(y_t, reference) >=
  threshold. L is 1 - cos for a genuine pair and 1 + cos for an impostor pair, so an
  untargeted attack that raises L is a dodging attack on a genuine pair and an
  impersonation attack on an impostor pair.
"""

from __future__ import annotations

import numpy as np
import torch
import torch.nn.functional as F

from reinead.errors import ConfigError
from reinead.models.backbone import Backbone
from reinead.tasks.base import Task
from reinead.tasks.classification import Classification

DEFAULT_THRESHOLD = 0.5
"""The threshold of the pair targets `Verification.labels` gives held-out scenes, used only by
training-side metrics; an evaluation chooses each defender's threshold on its own pairs."""


def pair_targets(references: torch.Tensor, genuine: torch.Tensor, threshold: torch.Tensor | float) -> torch.Tensor:
    """B x (2 + E) float targets: genuine flag, threshold, then the B x E reference embedding."""
    count = len(references)
    threshold = torch.as_tensor(threshold, dtype=torch.float32).expand(count)
    return torch.cat([genuine.float().view(count, 1), threshold.reshape(count, 1), references.float().cpu()], 1)


def cosine(outputs: torch.Tensor, targets: torch.Tensor) -> torch.Tensor:
    """B cosine similarities of the outputs with the pair targets' references."""
    return F.cosine_similarity(outputs, targets[:, 2:].to(outputs.device), dim=-1)


class Embedder(Backbone):
    """A backbone pre-trained to classify identities, seen as an embedder: its output is its
    features less their mean over the training identities' front views. The small CNN's
    features are averages of rectified activations, all positive, so uncentred they point the
    same way for every object (cosine similarities of 0.98 between different identities);
    centred, the cosine compares what tells identities apart.

    Args:
        backbone: the pre-trained identity classifier.
        centre: num_features mean feature, subtracted from every embedding.
    """

    def __init__(self, backbone: Backbone, centre: torch.Tensor) -> None:
        super().__init__()
        self.backbone = backbone
        self.num_features = backbone.num_features
        self.register_buffer("centre", centre.detach().clone())

    def forward_features(self, images: torch.Tensor) -> torch.Tensor:
        return self.backbone.forward_features(images)

    def forward_head(self, features: torch.Tensor) -> torch.Tensor:
        return features - self.centre

    def classify(self, embeddings: torch.Tensor) -> torch.Tensor:
        """B x identities logits of the pre-trained classifier for B embeddings."""
        return self.backbone.forward_head(embeddings + self.centre)


def front_embeddings(world, backbone: Backbone, split: str, chunk: int = 256) -> torch.Tensor:
    """N x D outputs of the backbone on the clean front views of every scene of the split, on the CPU."""
    count, outputs = world.num_scenes(split), []
    with torch.no_grad():
        for start in range(0, count, chunk):
            scenes = [world.scene(split, i, patched=False) for i in range(start, min(start + chunk, count))]
            outputs.append(backbone(world.render(scenes, np.zeros((len(scenes), 2))).image).cpu())
    return torch.cat(outputs)


class Identities(Classification):
    """Softmax classification of the training identities: what the verification backbone is
    pre-trained on. Test identities are never trained on, so it is measured on fresh views of
    the training identities."""

    name = "identities"
    held_out_split = "train"

    def __init__(self, identities: int) -> None:
        super().__init__(identities)

    def labels(self, world, split: str) -> torch.Tensor:
        if split != "train":
            raise ConfigError(f"identity labels exist for the training split only, not {split!r}")
        return torch.arange(world.num_scenes("train"))

    def bind(self, backbone: Backbone, world) -> tuple[Task, Backbone]:
        centre = front_embeddings(world, Embedder(backbone, torch.zeros(backbone.num_features)), "train").mean(0)
        embedder = Embedder(backbone, centre.to(backbone.device))
        return Verification(embedder), embedder


class Verification(Task):
    """Verification by cosine similarity of embeddings.

    Args:
        embedder: the frozen pre-trained backbone as an embedder; its classifier maps an
            embedding to the training identities' logits.
    """

    name = "verification"

    def __init__(self, embedder: Embedder) -> None:
        self.embedder = embedder
        self.num_outputs = embedder.num_features

    def labels(self, world, split: str) -> torch.Tensor:
        """Identity indices on the training split; on another split, genuine pair targets whose
        reference is the backbone's embedding of the scene's clean front view (what an untargeted
        attack on a held-out scene dodges)."""
        if split == "train":
            return torch.arange(world.num_scenes("train"))
        references = front_embeddings(world, self.embedder, split)
        return pair_targets(references, torch.ones(len(references), dtype=torch.bool), DEFAULT_THRESHOLD)

    def logits(self, outputs: torch.Tensor) -> torch.Tensor:
        """B x identities logits of the frozen identity classifier."""
        return self.embedder.classify(outputs)

    def loss(self, outputs: torch.Tensor, targets: torch.Tensor) -> torch.Tensor:
        if not targets.is_floating_point():
            return F.cross_entropy(self.logits(outputs), targets.to(outputs.device), reduction="none")
        genuine = targets[:, 0].to(outputs.device) > 0.5
        similarity = cosine(outputs, targets)
        return torch.where(genuine, 1 - similarity, 1 + similarity)

    def entropy(self, outputs: torch.Tensor) -> torch.Tensor:
        log_p = F.log_softmax(self.logits(outputs), dim=-1)
        return -(log_p.exp() * log_p).sum(dim=-1)

    def target_probability(self, outputs: torch.Tensor, targets: torch.Tensor) -> torch.Tensor:
        if not targets.is_floating_point():
            return F.softmax(self.logits(outputs), dim=-1).gather(-1, targets.to(outputs.device)[:, None])[:, 0]
        return 1 - self.loss(outputs, targets) / 2

    def correct(self, outputs: torch.Tensor, targets: torch.Tensor) -> torch.Tensor:
        if not targets.is_floating_point():
            return self.logits(outputs).argmax(dim=-1).cpu() == targets.cpu()
        accepted = cosine(outputs, targets).cpu() >= targets[:, 1]
        return accepted == (targets[:, 0] > 0.5)

    def fuse(self, outputs: torch.Tensor) -> torch.Tensor:
        """The normalised mean of the views' normalised embeddings."""
        return F.normalize(F.normalize(outputs, dim=-1).mean(0), dim=-1)


def best_threshold(similarities: np.ndarray, genuine: np.ndarray) -> tuple[float, float]:
    """The threshold t (accept when similarity >= t) with the highest accuracy on the pairs, and
    that accuracy. Candidates lie midway between consecutive distinct similarities, plus one
    below all and one above all; ties go to the lowest threshold."""
    values = np.unique(similarities)
    candidates = np.concatenate([[values[0] - 1e-6], (values[1:] + values[:-1]) / 2, [values[-1] + 1e-6]])
    accuracies = ((similarities[None, :] >= candidates[:, None]) == genuine[None, :]).mean(1)
    best = int(np.argmax(accuracies))
    return float(candidates[best]), float(accuracies[best])


def lfw_accuracy(similarities: np.ndarray, genuine: np.ndarray, folds: int = 10, seed: int = 0) -> float:
    """The LFW protocol's accuracy: the pairs are split into `folds` folds; for each fold the
    threshold is chosen on the other folds (`best_threshold`) and the fold is judged with it;
    the accuracy is the mean over the folds."""
    similarities, genuine = np.asarray(similarities, float), np.asarray(genuine, bool)
    if len(similarities) < folds:
        raise ConfigError(f"the LFW protocol needs at least {folds} pairs, got {len(similarities)}")
    order = np.random.default_rng(seed).permutation(len(similarities))
    scores = []
    for fold in np.array_split(order, folds):
        rest = np.setdiff1d(order, fold)
        threshold, _ = best_threshold(similarities[rest], genuine[rest])
        scores.append(((similarities[fold] >= threshold) == genuine[fold]).mean())
    return float(np.mean(scores))
