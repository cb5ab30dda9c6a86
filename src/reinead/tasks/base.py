"""The task interface the trainer, the attacks and the evaluation talk to.

A task says what the perception model's output y_t is and how it is judged: the targets y of
the scenes, the loss L(y_t, y) of the paper's objective and reward, the predictive entropy
H(y_t) of its regulariser, the probability the model gives the target (the binary-outcome
reward of appendix C.10), the loss an untargeted attack raises, whether a prediction is
correct, and how predictions from several views are combined (the random-movement baseline).
A task may pre-train the backbone on a task of its own (verification pre-trains on its
training identities) and then `bind` the trained backbone: what it returns is what every
defender, attack and trainer uses, so nothing else depends on the task.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from typing import TYPE_CHECKING

import numpy as np
import torch

if TYPE_CHECKING:
    from reinead.models.backbone import Backbone
    from reinead.world.world import World


class Task(ABC):
    """A perception task; every method works on a batch and returns one value per sample.

    Targets may live on the CPU while outputs live on the model's device: losses come back on
    the outputs' device, `correct` on the CPU.
    """

    name: str
    num_outputs: int
    held_out_split: str = "test"
    """The split on whose fresh views a backbone pre-trained on the task is measured."""
    absent_share: float = 0.0
    """Share of training views and episodes whose target is left out of the scene
    (`World.scene(present=False)`): a detector's negatives, from which its objectness learns
    what no object looks like."""
    scored_on_answers: bool = False
    """Whether the task's metric reads the final outputs of every scene together (a detector's
    AP), which an evaluation's cells then keep; a task scored scene by scene keeps its right
    answers alone."""

    def labels(self, world: World, split: str) -> torch.Tensor:
        """The targets y of every scene of a split, in scene order (the class labels here)."""
        return torch.from_numpy(world.library.labels(split))

    def view_labels(self, world: World, split: str, indices: np.ndarray, states: np.ndarray,
                    present: np.ndarray | None = None) -> torch.Tensor:
        """The targets of scenes `indices` seen from `states` (N x 2), their targets left out where
        `present` is false: the scenes' targets unless they depend on the view (a detector's box)."""
        return self.labels(world, split)[torch.from_numpy(indices)]

    def bind(self, backbone: Backbone, world: World) -> tuple[Task, Backbone]:
        """The task and the backbone as the defenders use them, once the backbone has been
        pre-trained on this task in the world (here: both unchanged)."""
        return self, backbone

    @abstractmethod
    def loss(self, outputs: torch.Tensor, targets: torch.Tensor) -> torch.Tensor:
        """B losses L(y_t, y) of B x num_outputs outputs against B targets."""

    @abstractmethod
    def entropy(self, outputs: torch.Tensor) -> torch.Tensor:
        """B predictive entropies H(y_t)."""

    @abstractmethod
    def target_probability(self, outputs: torch.Tensor, targets: torch.Tensor) -> torch.Tensor:
        """B probabilities the outputs give the targets."""

    @abstractmethod
    def correct(self, outputs: torch.Tensor, targets: torch.Tensor) -> torch.Tensor:
        """B booleans: the prediction is right."""

    def attack_loss(self, outputs: torch.Tensor, targets: torch.Tensor) -> torch.Tensor:
        """B values an untargeted attack maximises; the task loss unless a task says otherwise."""
        return self.loss(outputs, targets)

    @abstractmethod
    def fuse(self, outputs: torch.Tensor) -> torch.Tensor:
        """B x num_outputs prediction from V x B x num_outputs predictions of V views."""
