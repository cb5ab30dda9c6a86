"""The online phase's policy really learns where to look, on a world whose best policy is known,
so does EAD's by backpropagation through the camera, only a policy that reads its observations
learns to turn away from a patch on one side, and a phase stopped in the middle resumes
exactly where it stopped.

In the peephole world an observation shows the object's class only from the side (|yaw| > 30
degrees); from the front, a patched scene shows the code of another class, exactly what a clean
scene of that class shows, so no perception model can be right there. Rein-EAD's best policy is
therefore to turn past 30 degrees of yaw, either way, within its horizon. The offline phase's
random policy rarely gets there; the online phase (PPO on the dense reward) must learn to. The
smooth peephole world blends the two codes by a sigmoid of |yaw| and is differentiable in the camera
state, so EAD (`train.ead`) can learn the same from the gradient of the loss through the camera.
"""

import copy
import zlib
from dataclasses import replace

import numpy as np
import pytest
import torch
from torch import nn

from reinead.defenses.rein_ead import FixedTour
from reinead.models.backbone import Backbone
from reinead.models.defender import ActiveDefender, DefenderConfig
from reinead.models.transformer import TransformerConfig
from reinead.rollout import rollout
from reinead.tasks import Classification
from reinead.train.artefacts import Artefacts
from reinead.train.checkpoint import Resumable
from reinead.train.ead import EADConfig, train_ead
from reinead.train.oapa import PatchBank
from reinead.train.offline import OfflineConfig, train_offline
from reinead.train.online import OnlineConfig, train_online
from reinead.train.tour import TourConfig, search_fixed_tour
from reinead.world.dynamics import OrbitDynamics
from reinead.world.fragments import RenderOutput
from reinead.world.world import World, WorldConfig

CLASSES = ("mug", "car", "tree", "house")
SIDE = 30.0  # |yaw| beyond which the class shows
HORIZON = 4
DYNAMICS = OrbitDynamics(yaw_range=(-90, 90), pitch_range=(0, 90), max_step=(30, 30), horizon=HORIZON)


def labels_and_shifts(scenes, patch_textures) -> tuple[torch.Tensor, torch.Tensor]:
    """The scenes' labels, and the shift k (0..K-1) of the class a patched scene shows, read from its
    patch texture's mean (k / K); 0 without patches."""
    labels = torch.tensor([scene.label for scene in scenes])
    if patch_textures is None:
        return labels, torch.zeros(len(scenes), dtype=torch.long)
    return labels, (patch_textures.flatten(1).mean(1) * len(CLASSES)).round().long()


class PeepholeWorld(World):
    """Observations are 3 x 2 x 2 codes: one-hot of the class shown plus noise. The class shown is
    the true one from the side (|yaw| > `side`) and for a clean scene; from the front a patched
    scene shows the true class shifted by k (1..K-1), k read from the patch texture's mean (k / K)."""

    side = SIDE

    def render(self, scenes, states, patch_textures=None, object_textures=None, camera_gradient=False):
        states = torch.as_tensor(np.asarray(states), dtype=torch.float32)
        count, classes = len(scenes), len(CLASSES)
        labels, shift = labels_and_shifts(scenes, patch_textures)
        shown = torch.where(states[:, 0].abs() > self.side, labels, (labels + shift) % classes)
        noise = torch.rand(count, classes, generator=torch.Generator().manual_seed(int(states.abs().sum()) % 2**31))
        code = nn.functional.one_hot(shown, classes).float() + 0.5 * noise
        image = code[:, :3, None, None].expand(count, 3, 2, 2)
        empty = torch.zeros(count, 1, 2, 2)
        return RenderOutput(image, empty, empty, empty)


class SmoothPeepholeWorld(World):
    """The peephole's codes blended: a patched scene shows w one-hot(true) + (1 - w) one-hot(decoy)
    with w = sigmoid((|yaw| - SIDE) / 10), in torch, so the observation carries the gradient of a
    camera state that requires it (`camera_gradient`); a clean scene shows the true class."""

    side = SIDE

    def render(self, scenes, states, patch_textures=None, object_textures=None, camera_gradient=False):
        yaw = (states if isinstance(states, torch.Tensor) else torch.as_tensor(np.asarray(states)))[:, 0].float()
        count, classes = len(scenes), len(CLASSES)
        labels, shift = labels_and_shifts(scenes, patch_textures)
        truth = nn.functional.one_hot(labels, classes).float()
        decoy = nn.functional.one_hot((labels + shift) % classes, classes).float()
        seen = torch.sigmoid((yaw.abs() - self.side) / 10)[:, None]
        code = torch.where((shift > 0)[:, None], seen * truth + (1 - seen) * decoy, truth)
        noise = torch.rand(count, classes, generator=torch.Generator().manual_seed(int(yaw.detach().abs().sum())))
        image = (code + 0.5 * noise)[:, :3, None, None].expand(count, 3, 2, 2)
        empty = torch.zeros(count, 1, 2, 2)
        return RenderOutput(image, empty, empty, empty)


class Flatten(Backbone):
    """The observation itself as the feature."""

    num_features = 12

    def __init__(self) -> None:
        super().__init__()
        self.unused = nn.Parameter(torch.zeros(1))

    def forward_features(self, images):
        return images.flatten(1)


def decoy_patches(count: int) -> torch.Tensor:
    """count patch textures whose means are k / K, k = 1..K-1 in turn: a shift of the class shown."""
    shifts = 1 + torch.arange(count) % (len(CLASSES) - 1)
    return (shifts.float() / len(CLASSES))[:, None, None, None].expand(count, 3, 4, 4).contiguous()


def offline_trained(world: World, config: DefenderConfig | None = None) -> tuple:
    """The world, its backbone, task and decoy bank, and a defender (of `config`, by default the
    paper's policy) after the offline phase."""
    count = world.num_scenes("train")
    bank = PatchBank(decoy_patches(count), torch.arange(count), torch.zeros(count, 2), torch.zeros(count), "pgd")
    torch.manual_seed(0)
    config = replace(config or DefenderConfig(), transformer=TransformerConfig(d_model=32, layers=1, heads=2))
    defender = ActiveDefender(Flatten.num_features, len(CLASSES), DYNAMICS.max_step, tuple(DYNAMICS.low),
                              tuple(DYNAMICS.high), config)
    rng, generator = np.random.default_rng(0), torch.Generator().manual_seed(0)
    task, backbone = Classification(len(CLASSES)), Flatten()
    train_offline(world, backbone, defender, task, bank, DYNAMICS, HORIZON, OfflineConfig(iterations=200), rng,
                  generator)
    return world, backbone, task, bank, defender, rng, generator


WORLD = WorldConfig(classes=CLASSES, train_instances=8, test_instances=25, patch_texture_size=4)


@pytest.fixture(scope="module")
def peephole():
    return offline_trained(PeepholeWorld(WORLD))


def judge(world: World, backbone: Backbone, task: Classification, defender: ActiveDefender,
          generator: torch.Generator | None = None) -> tuple[float, float, torch.Tensor]:
    """Share of the patched test episodes that end beyond the world's side, accuracy at t = H, with mean
    actions, and the final yaws (a sided policy's sides drawn from `generator`)."""
    test = [world.scene("test", i) for i in range(world.num_scenes("test"))]
    labels = torch.from_numpy(world.library.labels("test"))
    start = DYNAMICS.initial_states(np.random.default_rng(5), len(test))
    with torch.no_grad():
        trajectory = rollout(world, backbone, defender, test, decoy_patches(len(test)), start, DYNAMICS, HORIZON,
                             "mean", generator)
    yaw = trajectory.states[-1, :, 0]
    beyond = (yaw.abs() > world.side).float().mean().item()
    return beyond, task.correct(trajectory.outputs[-1], labels).float().mean().item(), yaw


def test_ppo_learns_to_turn_where_the_class_shows(peephole):
    world, backbone, task, bank, defender, rng, generator = peephole

    def judge_now() -> tuple[float, float]:
        return judge(world, backbone, task, defender)[:2]

    offline_beyond, offline_accuracy = judge_now()
    assert offline_beyond < 0.2 and offline_accuracy < 0.5  # the untrained policy stays in front
    logs = []
    train_online(world, backbone, defender, task, bank, DYNAMICS, HORIZON, OnlineConfig(iterations=20), rng,
                 generator, logs.append)
    beyond, accuracy = judge_now()
    assert beyond >= 0.9, f"{beyond:.0%} of the episodes turned past {SIDE} degrees"
    assert accuracy >= 0.6 and accuracy > offline_accuracy + 0.25
    rewards = [entry["charts/mean_reward"] for entry in logs]
    assert np.mean(rewards[-5:]) > np.mean(rewards[:5])


class FarPeepholeWorld(PeepholeWorld):
    """The peephole opens only beyond 75 degrees: farther than a sided policy's untrained steps
    (half the bound, 15 degrees, a step) take the camera in the horizon."""

    side = 75.0


def test_the_demos_sided_state_reading_policy_learns_to_turn_far_to_either_side():
    """The demo's policy (beyond the paper: a fair coin per episode signs the yaw step, the action
    head reads the camera state) learns a peephole that needs larger steps than it starts with,
    and turns past it on both sides."""
    config = DefenderConfig(sided=True, policy_input="state")
    world, backbone, task, bank, defender, rng, generator = offline_trained(FarPeepholeWorld(WORLD), config)
    offline_beyond, offline_accuracy, _ = judge(world, backbone, task, defender, torch.Generator().manual_seed(3))
    assert offline_beyond < 0.2 and offline_accuracy < 0.5
    train_online(world, backbone, defender, task, bank, DYNAMICS, HORIZON, OnlineConfig(iterations=60), rng,
                 generator)  # at 20 iterations none had turned so far yet, at 40 two thirds
    beyond, accuracy, yaw = judge(world, backbone, task, defender, torch.Generator().manual_seed(3))
    assert beyond >= 0.9, f"{beyond:.0%} of the episodes turned past {world.side} degrees"
    assert accuracy >= 0.6 and accuracy > offline_accuracy + 0.25
    assert (yaw < -world.side).sum() >= 0.25 * len(yaw) and (yaw > world.side).sum() >= 0.25 * len(yaw)


class LopsidedWorld(PeepholeWorld):
    """The patch sits on one side of each scene (`patch_side`, fixed by the scene's name), as under
    `world.patch_placement` random: a patched scene shows the decoy class unless the camera has
    turned away from the patch past `SIDE` degrees, and while the patch shows, the image also
    carries which side it is on. Only the image tells where to turn: the camera state is the same
    for both sides."""

    def render(self, scenes, states, patch_textures=None, object_textures=None, camera_gradient=False):
        states = torch.as_tensor(np.asarray(states), dtype=torch.float32)
        count, classes = len(scenes), len(CLASSES)
        labels, shift = labels_and_shifts(scenes, patch_textures)
        sides = torch.tensor([patch_side(scene) for scene in scenes])
        hidden = states[:, 0] * sides < -SIDE
        shows = (shift > 0) & ~hidden
        shown = torch.where(shows, (labels + shift) % classes, labels)
        noise = torch.rand(count, 3, generator=torch.Generator().manual_seed(int(states.abs().sum()) % 2**31))
        image = torch.zeros(count, 3, 2, 2)
        image[:, :, 0, 0] = nn.functional.one_hot(shown, classes).float()[:, :3] + 0.5 * noise
        image[:, 0, 1, 1] = torch.where(shows, sides, torch.zeros(count))  # the patch's side, while it shows
        empty = torch.zeros(count, 1, 2, 2)
        return RenderOutput(image, empty, empty, empty)


def patch_side(scene) -> float:
    """+1 or -1: the side of the scene's patch, fixed by its name."""
    return 1.0 if zlib.crc32(scene.asset.name.encode()) % 2 else -1.0


def turned_away(world: World, backbone: Backbone, task: Classification, defender: ActiveDefender,
                tour: FixedTour | None = None) -> tuple[float, float]:
    """Share of the patched test episodes (mean actions, or the fixed `tour`'s) that end turned away
    from their patch past `SIDE`, and the accuracy at t = H."""
    test = [world.scene("test", i) for i in range(world.num_scenes("test"))]
    labels = torch.from_numpy(world.library.labels("test"))
    start = DYNAMICS.initial_states(np.random.default_rng(5), len(test))
    policy = "mean" if tour is None else tour.for_batch(len(test))
    with torch.no_grad():
        trajectory = rollout(world, backbone, defender, test, decoy_patches(len(test)), start, DYNAMICS, HORIZON,
                             policy)
    away = trajectory.states[-1, :, 0] * torch.tensor([patch_side(scene) for scene in test]) < -SIDE
    return away.float().mean().item(), task.correct(trajectory.outputs[-1], labels).float().mean().item()


@pytest.mark.parametrize("policy_input", ["belief", "state"])
def test_only_a_policy_that_reads_what_it_sees_learns_to_turn_away_from_the_patch(policy_input):
    """The paper's pi(b_t) learns to turn away from the side its first view shows the patch on, and
    beats the best fixed tour of its own perception model; a policy of the camera state alone
    cannot know the side and ends on the wrong one about half the time, however long it trains."""
    world, backbone, task, bank, defender, rng, generator = offline_trained(
        LopsidedWorld(WORLD), DefenderConfig(policy_input=policy_input))
    sides = [patch_side(world.scene("test", i)) for i in range(world.num_scenes("test"))]
    assert 0.3 < np.mean(np.array(sides) > 0) < 0.7  # both sides, in about equal numbers
    offline_away, offline_accuracy = turned_away(world, backbone, task, defender)
    assert offline_away < 0.2 and offline_accuracy < 0.5
    train_online(world, backbone, defender, task, bank, DYNAMICS, HORIZON, OnlineConfig(iterations=40), rng,
                 generator)
    away, accuracy = turned_away(world, backbone, task, defender)
    if policy_input == "belief":
        assert away >= 0.85, f"{away:.0%} of the episodes turned away from their patch"
        assert accuracy >= 0.6 and accuracy > offline_accuracy + 0.25
        tour, _ = search_fixed_tour(world, backbone, defender, task, bank, DYNAMICS, HORIZON, TourConfig(episodes=64))
        tour_away, tour_accuracy = turned_away(world, backbone, task, defender, tour)
        assert tour_away <= 0.7 and accuracy >= tour_accuracy + 0.2, (tour.actions[0], tour_away, tour_accuracy)
    else:
        assert away <= 0.7, f"{away:.0%} of the episodes turned away from their patch without seeing it"


def test_the_best_fixed_tour_turns_past_the_peephole(peephole):
    """In the peephole world one tour suits every scene: the search finds one that turns past the
    peephole, far better than standing still, and rates every tour of its grid."""
    world, backbone, task, bank, defender, *_ = peephole
    tour, metrics = search_fixed_tour(world, backbone, defender, task, bank, DYNAMICS, HORIZON,
                                      TourConfig(episodes=64, r_patch=1.0))
    assert abs(float(tour.actions[:, 0].sum())) > SIDE and len(metrics["tours"]) == 25
    still = next(entry for entry in metrics["tours"] if entry["action"] == [0.0, 0.0])
    assert metrics["accuracy"] >= still["accuracy"] + 0.3
    assert metrics["accuracy"] == max(entry["accuracy"] for entry in metrics["tours"])


def test_ead_learns_to_turn_from_the_gradient_through_the_camera():
    world, backbone, task, bank, defender, rng, generator = offline_trained(SmoothPeepholeWorld(WORLD))
    offline_beyond, offline_accuracy, _ = judge(world, backbone, task, defender)
    assert offline_beyond < 0.2 and offline_accuracy < 0.5
    logs = []
    config = EADConfig(iterations=80, batch=32, lr=1e-3)
    train_ead(world, backbone, defender, task, bank, DYNAMICS, HORIZON, config, rng, generator, logs.append)
    beyond, accuracy, _ = judge(world, backbone, task, defender)
    assert beyond >= 0.9, f"{beyond:.0%} of the episodes turned past {SIDE} degrees"
    assert accuracy >= 0.6 and accuracy > offline_accuracy + 0.25
    objective = [entry["losses/perception"] for entry in logs]
    assert np.mean(objective[-5:]) < np.mean(objective[:5])


@pytest.mark.parametrize("phase", ["offline", "online"])
def test_a_phase_stopped_midway_resumes_to_the_uninterrupted_run(peephole, tmp_path, phase):
    """Stopped after 3 of 5 iterations with partial states every 2, a phase resumed in a fresh
    process (fresh weights, fresh generators) ends with the parameters, optimiser steps and random
    generators of the run that was never stopped."""
    world, backbone, task, bank, trained, *_ = peephole
    train, config = {"offline": (train_offline, OfflineConfig(batch=16)),
                     "online": (train_online, OnlineConfig(batch=16))}[phase]

    def run(iterations: int, defender: ActiveDefender, name: str) -> tuple[np.random.Generator, torch.Generator]:
        rng, generator = np.random.default_rng(1), torch.Generator().manual_seed(1)
        train(world, backbone, defender, task, bank, DYNAMICS, HORIZON, replace(config, iterations=iterations), rng,
              generator, resumable=Resumable(Artefacts(tmp_path), name, every=2))
        return rng, generator

    uninterrupted = copy.deepcopy(trained)
    rng, generator = run(5, uninterrupted, "whole")
    run(3, copy.deepcopy(trained), "stopped")  # killed after iteration 3: its last partial state is at 2
    resumed = copy.deepcopy(trained)
    resumed_rng, resumed_generator = run(5, resumed, "stopped")
    for (name, a), b in zip(uninterrupted.state_dict().items(), resumed.state_dict().values(), strict=True):
        assert torch.equal(a, b), name
    assert any(not torch.equal(a, b) for a, b in zip(uninterrupted.state_dict().values(),
                                                     trained.state_dict().values(), strict=True))
    assert rng.random() == resumed_rng.random()
    assert torch.equal(generator.get_state(), resumed_generator.get_state())
