"""The views fusion beyond the paper: the fused answer as a gated average of the frozen backbone's
softmax over the views seen so far (`DefenderConfig.fusion`)."""

from __future__ import annotations

import pytest
import torch
from torch import nn

from reinead.config import apply_overrides
from reinead.errors import ConfigError
from reinead.models.backbone import SmallCNN
from reinead.models.defender import ActiveDefender, DefenderConfig
from reinead.models.transformer import TransformerConfig
from reinead.train.run_config import RunConfig
from reinead.train.trained import build_defender

D, K, B, T = 16, 5, 3, 6
MAX_STEP, LOW, HIGH = (10.0, 5.0), (-60.0, -20.0), (60.0, 40.0)


def views_model(head: nn.Linear) -> ActiveDefender:
    torch.manual_seed(0)
    config = DefenderConfig(transformer=TransformerConfig(d_model=32, layers=2, heads=4), fusion="views")
    return ActiveDefender(D, K, MAX_STEP, LOW, HIGH, config, head)


def episode(seed: int = 1) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    g = torch.Generator().manual_seed(seed)
    return torch.randn(B, T, D, generator=g), torch.zeros(B, T, 2), torch.zeros(B, T, 2)


def head() -> nn.Linear:
    torch.manual_seed(3)
    return nn.Linear(D, K)


def test_untrained_it_is_the_softmax_average_of_the_views_so_far() -> None:
    view_head = head()
    features, states, actions = episode()
    with torch.no_grad():
        fused = views_model(view_head)(features, states, actions).outputs.exp()
        views = torch.softmax(view_head(features), dim=-1)
    average = views.cumsum(dim=1) / torch.arange(1, T + 1).view(1, T, 1)
    torch.testing.assert_close(fused, average, atol=1e-6, rtol=0)
    torch.testing.assert_close(fused[:, 0], views[:, 0], atol=1e-6, rtol=0)  # the first view alone at t = 0


def test_cached_steps_match_the_whole_prefix_after_the_gate_has_learned() -> None:
    model = views_model(head())
    nn.init.normal_(model.view_gate.weight, std=1.0)  # unequal weights, as after training
    features, states, actions = episode()
    with torch.no_grad():
        full = model(features, states, actions).outputs
        cache = None
        for t in range(T):
            out, cache = model.step(features[:, t], states[:, t], actions[:, t], cache)
            assert cache.steps == t + 1
            torch.testing.assert_close(out.outputs, full[:, t], atol=1e-5, rtol=0)
    assert not torch.allclose(full.exp().sum(-1), torch.zeros(B, T))
    torch.testing.assert_close(full.exp().sum(-1), torch.ones(B, T), atol=1e-5, rtol=0)  # log-probabilities


def test_a_view_moves_the_fused_answer_by_at_most_its_weight() -> None:
    """However confidently one view is wrong (a patched view), an untrained model's fused
    probability of any class moves by at most that view's weight, 1 / (t + 1)."""
    model = views_model(head())
    features, states, actions = episode()
    patched = features.clone()
    patched[:, 0] = 1e3 * model.view_head.weight[2]  # the first view screams class 2
    with torch.no_grad():
        clean = model(features, states, actions).outputs.exp()
        attacked = model(patched, states, actions).outputs.exp()
    assert attacked[:, 0, 2].min() > 0.99  # the first view alone is taken over
    bound = 1 / torch.arange(1, T + 1).view(1, T, 1)
    assert ((attacked - clean).abs() <= bound + 1e-5).all()
    assert ((attacked - clean).abs()[:, -1] > 0.5 * bound[:, -1]).any()  # and it does move it


def test_training_reaches_the_gate_and_leaves_the_backbone_head_frozen() -> None:
    view_head = head()
    model = views_model(view_head)
    before = view_head.weight.clone()
    features, states, actions = episode()
    features.requires_grad_(True)
    labels = torch.tensor([0, 1, 2])
    loss = nn.functional.cross_entropy(model(features, states, actions).outputs[:, -1], labels)
    loss.backward()
    assert model.view_gate.weight.grad.abs().sum() > 0 and features.grad.abs().sum() > 0  # attacks reach the views
    assert all(p.grad is None for p in model.view_head.parameters())
    learned = {id(p) for p in model.perception_parameters()}
    assert not learned & {id(p) for p in model.view_head.parameters()} and id(model.view_gate.weight) in learned
    assert not hasattr(model, "task_head")
    torch.testing.assert_close(view_head.weight, before)  # a copy: the backbone's own head is untouched
    assert model.view_head is not view_head


def test_build_defender_takes_the_backbone_head_and_refuses_other_tasks() -> None:
    backbone = SmallCNN(K, width=4)
    run = apply_overrides(RunConfig, RunConfig(), ["defender.fusion=\"views\""])
    defender = build_defender(None, backbone, run, K)
    torch.testing.assert_close(defender.view_head.weight, backbone.head.weight)
    with pytest.raises(ConfigError, match="classification only, not verification"):
        build_defender(None, backbone, apply_overrides(RunConfig, run, ["task=\"verification\""]), K)
    with pytest.raises(ConfigError, match="fusion must be one of head, views"):
        DefenderConfig(fusion="mean")
    with pytest.raises(ConfigError, match="view_head"):
        ActiveDefender(D, K, MAX_STEP, LOW, HIGH, DefenderConfig(fusion="views"))
    with pytest.raises(ConfigError, match="view_head"):
        ActiveDefender(D, K, MAX_STEP, LOW, HIGH, DefenderConfig(), head())


def marked_episodes(batch: int, seed: int) -> tuple[torch.Tensor, torch.Tensor]:
    """B x T x D features of episodes whose first half of the views, on every other episode, carry
    a patch: a confident vote for the wrong class plus a mark the gate can see (feature K); the
    other views are weaker, noisy votes for the right class. Labels B."""
    g = torch.Generator().manual_seed(seed)
    labels = torch.randint(0, K, (batch,), generator=g)
    features = torch.randn(batch, T, D, generator=g)
    features[..., :K] += 2.5 * nn.functional.one_hot(labels, K)[:, None]
    patched = torch.arange(batch) % 2 == 0
    wrong = (labels + 1) % K
    features[patched, : T // 2, :K] = 12.0 * nn.functional.one_hot(wrong[patched], K)[:, None]
    features[patched, : T // 2, K] = 3.0
    return features, labels


def test_the_gate_learns_to_distrust_the_patched_views_which_the_plain_average_cannot() -> None:
    view_head = nn.Linear(D, K)
    with torch.no_grad():  # the backbone's head reads the class votes
        view_head.weight.zero_()
        view_head.weight[:, :K] = torch.eye(K)
        view_head.bias.zero_()
    model = views_model(view_head)
    test_features, test_labels = marked_episodes(512, seed=9)
    still = torch.zeros(512, T, 2)
    with torch.no_grad():
        before = (model(test_features, still, still).outputs[:, -1].argmax(-1) == test_labels).float().mean()
    optimizer = torch.optim.Adam(model.perception_parameters(), lr=3e-3)
    for step in range(150):
        features, labels = marked_episodes(128, seed=step)
        outputs = model(features, torch.zeros(128, T, 2), torch.zeros(128, T, 2)).outputs
        loss = nn.functional.cross_entropy(outputs.reshape(-1, K), labels.repeat_interleave(T))
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
    with torch.no_grad():
        after = (model(test_features, still, still).outputs[:, -1].argmax(-1) == test_labels).float().mean()
    assert before < 0.65  # the patched views outvote the rest on most patched episodes
    assert after > max(before + 0.3, 0.9)


def test_softened_takes_the_views_softmax_at_the_temperature_and_restores_it(trained_run) -> None:
    """An adaptive climb's softening (`Defense.softened`): the views fusion, and random movement's
    average, take each view's softmax at the temperature within it and at 1 after it; a task head
    answers as it is."""
    from reinead.defenses.rein_ead import ReinEAD

    _, defenses = trained_run
    model = views_model(head())
    features, states, actions = episode()
    with torch.no_grad():
        views = torch.softmax(model.view_head(features) / 4.0, dim=-1)
        fused = ReinEAD(defenses["rein_ead"].body, model, horizon=2, policy="mean")
        with fused.softened(4.0):
            soft = model(features, states, actions).outputs.exp()
        plain = model(features, states, actions).outputs.exp()
    average = views.cumsum(dim=1) / torch.arange(1, T + 1).view(1, T, 1)
    torch.testing.assert_close(soft, average, atol=1e-6, rtol=0)
    assert model.view_temperature == 1.0 and not torch.allclose(plain, soft, atol=1e-3)
    moving = defenses["random_movement"]
    with moving.softened(4.0):
        assert moving.temperature == 4.0
    assert moving.temperature == 1.0
    with defenses["rein_ead"].softened(4.0):
        assert not hasattr(defenses["rein_ead"].defender, "view_temperature")


def test_an_adaptive_climb_softens_its_defender_only_while_it_climbs(trained_run) -> None:
    from reinead.attacks import AttackTarget, create_attack
    from reinead.eval.scenes import held_out_scenes

    trained, defenses = trained_run
    moving = defenses["random_movement"]
    seen = []
    original = moving.respond

    def respond(*args, **kwargs):
        seen.append(moving.temperature)
        return original(*args, **kwargs)

    moving.respond = respond
    try:
        data = held_out_scenes(trained.world, moving.dynamics, seed=1, limit=2)
        attack = create_attack("usp", steps=2, max_steps=2, samples=1, restarts=1, selection_draws=2, temperature=4.0)
        target = AttackTarget(moving, data.patched, data.targets_for(moving), data.initial_states, data.mask,
                              torch.Generator().manual_seed(0), 0)
        attack.run(target, trained.world.config.patch_texture_size)
    finally:
        del moving.respond
    assert 4.0 in seen and seen[-1] == 1.0 and moving.temperature == 1.0  # the selection judges it as it is
    with pytest.raises(ConfigError, match="temperature must be positive"):
        create_attack("usp", temperature=0.0)
