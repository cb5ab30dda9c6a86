"""The interface every defender answers, so attacks and evaluation never special-case one.

`respond` plays B episodes and returns what the defender said after each step (one row for
a single-view defender; the last row is its answer), the beliefs it said it from, and the
actions its policy chose. Everything is differentiable with respect to the patch textures,
which is what white-box and adaptive attacks need; it takes the actions to follow when an
attack draws them (the uniform superset policy), and can recompute its observations in the
backward pass instead of storing them (gradient checkpointing, for long trajectories).
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Iterator, Sequence
from contextlib import AbstractContextManager, contextmanager, nullcontext
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
import torch

from reinead.models.backbone import Backbone
from reinead.streams import own_entropy
from reinead.tasks.base import Task
from reinead.world.dynamics import OrbitDynamics
from reinead.world.scene import Scene
from reinead.world.world import World


class Response(NamedTuple):
    """What a defender did in B episodes of horizon H.

    Attributes:
        outputs: (H + 1) x B x K task outputs after each step; the last row is the answer.
        beliefs: (H + 1) x B x d the internal state each output is read from (the belief b_t
            of the paper; backbone features for a passive model).
        actions: H x B x 2 the actions taken, in degrees (with gradients where a policy chose them).
        states: (H + 1) x B x 2 the camera states (yaw, pitch) of the observations, in degrees.
    """

    outputs: torch.Tensor
    beliefs: torch.Tensor
    actions: torch.Tensor
    states: torch.Tensor


@dataclass(frozen=True)
class Embodiment:
    """What a defender perceives with and in, the bundle every defender and its trainers share:
    the world, the frozen backbone bound to the task (`Task.bind`), the task, and how the camera
    may move (its horizon is every moving defender's)."""

    world: World
    backbone: Backbone
    task: Task
    dynamics: OrbitDynamics


class Defense(ABC):
    """A defended perception system in the world.

    Attributes:
        name: the name the report uses.
        horizon: actions per episode (0 for a single view).
        stochastic: its answer depends on random draws (report mean and std over seeds).
    """

    name: str
    horizon: int
    stochastic: bool = False

    def __init__(self, body: Embodiment) -> None:
        self.body = body

    @property
    def world(self) -> World:
        return self.body.world

    @property
    def backbone(self) -> Backbone:
        return self.body.backbone

    @property
    def task(self) -> Task:
        return self.body.task

    @property
    def dynamics(self) -> OrbitDynamics:
        return self.body.dynamics

    @abstractmethod
    def respond(self, scenes: Sequence[Scene], patches: torch.Tensor | None, initial_states: np.ndarray,
                generator: torch.Generator | None = None, actions: torch.Tensor | None = None,
                checkpointing: bool = False, follow_camera: bool = False) -> Response:
        """Play the episodes; `actions` (horizon x B x 2) overrides the policy. With
        `follow_camera`, a defender whose policy moves the camera moves it in torch and renders
        differentiably in it (`rollout.rollout`), so its answers carry the gradient of where the
        patch makes it look; the others have no such path and answer as without it."""

    def random_source(self, generator: torch.Generator | None) -> torch.Generator | None:
        """The generator the defender draws from: the one given, or, for a stochastic defender given
        none, one of fresh entropy (`streams.own_entropy`), so that called from Python without a
        random source it meets an attack with the same distribution of draws as in the tables,
        never a fixed or a global-generator one."""
        return own_entropy() if generator is None and self.stochastic else generator

    @property
    def steered_by_views(self) -> bool:
        """Whether its actions depend on what it sees, so that a patch can move its camera; where they
        do not, an attack that follows the camera's movement (`follow_camera`) has no gradient
        through it and is the attack that holds the camera. None of the passive or random ones."""
        return False

    @property
    def perception_key(self) -> object:
        """What decides the defender's answers once its actions are given: defenders with equal keys
        (the same perception model and horizon under another policy) answer alike under an attack
        that drives the camera itself. Its name unless a subclass knows better."""
        return self.name

    def softened(self, temperature: float) -> AbstractContextManager:
        """Within it, a defender whose answer averages probabilities over its views takes each view's
        softmax at `temperature` (an adaptive attack's climb, `AdaptiveClimb.temperature`: views the
        backbone is sure of saturate the softmax and pass almost no gradient, softened ones do);
        any other answers as it is."""
        return nullcontext()

    def predict(self, scenes: Sequence[Scene], patches: torch.Tensor | None, initial_states: np.ndarray,
                generator: torch.Generator | None = None, actions: torch.Tensor | None = None) -> torch.Tensor:
        """(horizon + 1) x B x K outputs after each step."""
        return self.respond(scenes, patches, initial_states, generator, actions).outputs


@contextmanager
def temporarily(owner: object, name: str, value: object) -> Iterator[None]:
    """`owner.name` set to `value` within the block, restored after it."""
    old = getattr(owner, name)
    setattr(owner, name, value)
    try:
        yield
    finally:
        setattr(owner, name, old)


class Undefended(Defense):
    """The backbone on the first view s_0, the passive baseline every defense is compared to.

    Passive input defenses (JPEG, LGS, SAC, PatchZero) are this with `preprocess` overridden:
    the observation is purified before the backbone sees it, and the purification's backward
    pass is what their adaptive attacks differentiate through (BPDA, straight-through estimators).
    """

    name = "undefended"
    horizon = 0

    def preprocess(self, images: torch.Tensor) -> torch.Tensor:
        """B x 3 x H x W observations in [0, 1] as the backbone sees them (unchanged here)."""
        return images

    def respond(self, scenes, patches, initial_states, generator=None, actions=None, checkpointing=False,
                follow_camera=False):
        images = self.world.render(scenes, initial_states, patches).image
        features = self.backbone.forward_features(self.preprocess(images))
        return Response(self.backbone.forward_head(features)[None], features[None],
                        torch.zeros(0, len(scenes), 2, device=features.device),
                        torch.as_tensor(initial_states, dtype=torch.float32)[None])
