"""Training that really learns, on a tiny world, and OAPA patches that really hurt the backbone."""

import numpy as np
import pytest
import torch

from reinead.errors import ConfigError
from reinead.models.backbone import freeze
from reinead.rollout import rollout
from reinead.tasks import Classification
from reinead.train.backbone import BackboneConfig, accuracy, train_backbone, view_dataset
from reinead.train.oapa import OAPAConfig, PatchBank, build_patch_bank
from reinead.train.offline import OfflineConfig, train_offline
from reinead.train.online import OnlineConfig, train_online
from reinead.train.run_config import preset
from reinead.train.trained import build_defender
from reinead.world.dynamics import OrbitDynamics
from reinead.world.world import World, WorldConfig


@pytest.fixture(scope="module")
def trained():
    world = World(WorldConfig(classes=("mug", "car", "tree", "house"), train_instances=4, test_instances=3))
    task = Classification(4)
    dynamics = OrbitDynamics(horizon=2)
    backbone, metrics = train_backbone(world, task, dynamics, BackboneConfig(epochs=6, views_per_instance=12))
    return world, task, dynamics, freeze(backbone), metrics


def test_backbone_learns_above_chance(trained):
    *_, metrics = trained
    assert metrics["clean_test_accuracy"] > 0.5  # chance is 0.25


def test_oapa_bank_patch_raises_the_backbone_loss(trained, tmp_path):
    world, task, dynamics, backbone, _ = trained
    bank = build_patch_bank(world, backbone, task, dynamics, OAPAConfig(steps=10, batch_size=16))
    assert bank.patches.shape == (16, 3, 32, 32) and bank.patches.min() >= 0 and bank.patches.max() <= 1
    scenes = [world.scene("train", int(i)) for i in bank.scenes]
    labels = torch.from_numpy(world.library.labels("train")[bank.scenes.numpy()])
    with torch.no_grad():
        def loss(patches):
            return task.loss(backbone(world.render(scenes, bank.states.numpy(), patches).image), labels).mean()
        assert loss(bank.patches) > loss(torch.rand(bank.patches.shape, generator=torch.Generator().manual_seed(1)))
    path = bank.save(tmp_path / "bank.pt")
    assert torch.equal(PatchBank.load(path).patches, bank.patches)


def test_the_backbone_and_the_bank_are_seeded_by_their_own_settings_not_the_run_seed(trained):
    """What lets runs that differ only in `RunConfig.seed` share these two stages' checkpoints
    (`train.stage_checkpoints.STAGE_SECTIONS`): the same weights and patches whatever the global seed."""
    world, task, dynamics, backbone, _ = trained
    made = []
    for run_seed in (0, 1):
        torch.manual_seed(run_seed)  # what train_stages seeds before the backbone stage
        weights, _ = train_backbone(world, task, dynamics, BackboneConfig(epochs=1, views_per_instance=2))
        torch.manual_seed(run_seed)  # as after a backbone loaded from its checkpoint
        bank = build_patch_bank(world, backbone, task, dynamics, OAPAConfig(steps=2, batch_size=16))
        made.append((weights.state_dict(), bank.patches))
    (weights_0, patches_0), (weights_1, patches_1) = made
    assert all(torch.equal(weights_0[key], weights_1[key]) for key in weights_0)
    assert torch.equal(patches_0, patches_1)


def test_online_training_keeps_what_the_offline_phase_learned(trained):
    """The offline phase lifts the defender far above chance and the online phase, which trains the
    perception further beside the policy, keeps it there and logs its losses. That PPO learns a
    policy is `test_policy_learning`'s proof, on a world where the best policy is known."""
    world, task, dynamics, backbone, _ = trained
    config = preset("tiny")
    defender = build_defender(world, backbone, config, task.num_outputs)
    rng, generator = np.random.default_rng(0), torch.Generator().manual_seed(0)
    test = [world.scene("test", i, patched=False) for i in range(world.num_scenes("test"))]
    labels = torch.from_numpy(world.library.labels("test"))
    start = dynamics.initial_states(np.random.default_rng(3), len(test))

    def test_accuracy() -> float:
        with torch.no_grad():
            outputs = rollout(world, backbone, defender, test, None, start, dynamics, 2, "mean").outputs
        return task.correct(outputs[-1], labels).float().mean().item()

    train_offline(world, backbone, defender, task, None, dynamics, 2, OfflineConfig(iterations=40, batch=16),
                  rng, generator)
    assert test_accuracy() > 0.5  # chance 0.25
    logs = []
    train_online(world, backbone, defender, task, None, dynamics, 2, OnlineConfig(iterations=3, batch=16),
                 rng, generator, logs.append)
    assert {"losses/policy", "losses/value", "charts/mean_reward"} <= set(logs[-1])
    assert test_accuracy() > 0.5


def test_passes_past_perception_updates_train_the_heads_alone(trained):
    """A round of two passes whose second skips J_percep leaves the perception model where a round of
    the first pass alone leaves it, and moves the action head further."""
    world, task, dynamics, backbone, _ = trained
    config = preset("tiny")

    def one_round(updates: int, perception_updates: int | None):
        defender = build_defender(world, backbone, config, task.num_outputs)
        defender.load_state_dict(start)
        train_online(world, backbone, defender, task, None, dynamics, 2,
                     OnlineConfig(iterations=1, batch=8, updates=updates, perception_updates=perception_updates),
                     np.random.default_rng(0), torch.Generator().manual_seed(0))
        return defender

    def same(ours: list[torch.Tensor], theirs: list[torch.Tensor]) -> bool:
        return all(torch.equal(a, b) for a, b in zip(ours, theirs, strict=True))

    start = build_defender(world, backbone, config, task.num_outputs).state_dict()
    first, heads_again, both_again = one_round(1, None), one_round(2, 1), one_round(2, None)
    assert same(first.perception_parameters(), heads_again.perception_parameters())
    assert not same(first.perception_parameters(), both_again.perception_parameters())
    assert not same(first.policy_parameters(), heads_again.policy_parameters())
    with pytest.raises(ConfigError, match="perception_updates"):
        OnlineConfig(updates=2, perception_updates=3)


def test_backbone_accuracy_helper_counts_right_answers(trained):
    world, task, dynamics, backbone, _ = trained
    images, labels = view_dataset(world, task, "test", 1, dynamics, np.random.default_rng(0))
    with torch.no_grad():
        expected = (backbone(images).argmax(1) == labels).float().mean().item()
    assert accuracy(backbone, task, images, labels) == pytest.approx(expected)


def test_view_dataset_without_negatives_draws_what_it_always_drew(trained):
    """A task without negatives (absent_share 0) draws no extra random numbers, so classification's
    training views are what they were before detection's negatives existed."""
    world, task, dynamics, _, _ = trained
    rng, reference = np.random.default_rng(3), np.random.default_rng(3)
    view_dataset(world, task, "test", 1, dynamics, rng)
    dynamics.sample_states(reference, world.num_scenes("test"))
    assert rng.random() == reference.random()


def test_a_checkpoint_older_than_a_setting_matches_while_the_setting_keeps_its_default(tmp_path):
    """A stage saved before `online.perception_steps` existed is the same stage while the setting
    is at its default ("every", what the code did before), and another config once it is not; a
    setting the saved config has and the code lacks is another config too."""
    from dataclasses import replace

    from reinead.config import to_dict
    from reinead.errors import ConfigError
    from reinead.train.stage_checkpoints import Checkpoints

    config = preset("tiny")
    checkpoints = Checkpoints(tmp_path, config)
    older = checkpoints.stage_config("online")
    del older["online"]["perception_steps"]
    checkpoints.store.save("defender_online", older, {"state": {}})
    assert checkpoints.load("defender_online", "online") == {"state": {}, "config": older}
    last = replace(config, online=replace(config.online, perception_steps="last"))
    with pytest.raises(ConfigError, match="another config"):
        Checkpoints(tmp_path, last).load("defender_online", "online")
    removed = {**to_dict(config)["online"], "retired_setting": 1}
    checkpoints.store.save("defender_online", {**older, "online": removed}, {"state": {}})
    with pytest.raises(ConfigError, match="another config"):
        checkpoints.load("defender_online", "online")


@pytest.mark.parametrize("attack", ["usp", "full_pipeline"])
def test_the_bank_refresh_remakes_count_patches_that_the_defender_finds_harder(trained_run, attack):
    """`count` patches are re-made against the defender, the rest and every scene index kept, and
    the defender's loss at its last step (from the front, its own policy, the same draws) is higher
    on the new patches than on plain grey ones of the same scenes. At 5 steps the two were within
    a few per cent of each other (0.0075 against 0.0077 on one CI machine); at 20 the new patches'
    loss was above 1 and the grey ones' below 0.01."""
    from reinead.train.oapa import refresh_patch_bank

    trained, defenses = trained_run
    bank, defense = trained.bank, defenses["rein_ead"]
    refreshed = refresh_patch_bank(bank, trained.world, defense, 6, 20, np.random.default_rng(0),
                                   torch.Generator().manual_seed(0), attack)
    changed = (refreshed.patches != bank.patches).flatten(1).any(1)
    assert int(changed.sum()) == 6 and torch.equal(refreshed.scenes, bank.scenes)
    rows = changed.nonzero()[:, 0]
    scenes = [trained.world.scene("train", int(i)) for i in bank.scenes[rows]]
    labels = defense.task.labels(trained.world, "train")[bank.scenes[rows]]
    front = np.zeros((len(rows), 2))

    def final_loss(patches: torch.Tensor) -> float:
        with torch.no_grad():
            outputs = defense.predict(scenes, patches, front, torch.Generator().manual_seed(0))[-1]
        return defense.task.loss(outputs, labels).mean().item()

    assert final_loss(refreshed.patches[rows]) > final_loss(torch.full_like(refreshed.patches[rows], 0.5))
