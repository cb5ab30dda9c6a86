"""The active defender: cached stepping matches the full prefix, causality, bounds, parameter groups."""

from __future__ import annotations

import math

import pytest
import torch

from reinead.errors import ConfigError
from reinead.models.defender import ActiveDefender, DefenderConfig
from reinead.models.transformer import CausalTransformer, KVCache, TransformerConfig

D, K, B, T = 16, 5, 3, 6
MAX_STEP = (10.0, 5.0)
LOW, HIGH = (-60.0, -20.0), (60.0, 40.0)


def make_model(max_steps: int = 32) -> ActiveDefender:
    torch.manual_seed(0)
    config = DefenderConfig(transformer=TransformerConfig(d_model=32, layers=2, heads=4, max_steps=max_steps))
    return ActiveDefender(D, K, MAX_STEP, LOW, HIGH, config).eval()


def episode(t: int = T, seed: int = 1) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Random features B x t x D, states B x t x 2 and previous actions B x t x 2 (zeros at t = 0)."""
    g = torch.Generator().manual_seed(seed)
    features = torch.randn(B, t, D, generator=g)
    states = torch.rand(B, t, 2, generator=g) * (torch.tensor(HIGH) - torch.tensor(LOW)) + torch.tensor(LOW)
    actions = (torch.rand(B, t, 2, generator=g) * 2 - 1) * torch.tensor(MAX_STEP)
    actions[:, 0] = 0
    return features, states, actions


def test_cached_steps_match_full_prefix() -> None:
    model = make_model()
    features, states, actions = episode()
    with torch.no_grad():
        full = model(features, states, actions)
        cache = None
        for t in range(T):
            out, cache = model.step(features[:, t], states[:, t], actions[:, t], cache)
            assert cache.steps == t + 1
            assert out.outputs.shape == (B, K) and out.action_mean.shape == (B, 2) and out.value.shape == (B,)
            torch.testing.assert_close(out.outputs, full.outputs[:, t], atol=1e-5, rtol=0)
            torch.testing.assert_close(out.action_mean, full.action_mean[:, t], atol=1e-5, rtol=0)
            torch.testing.assert_close(out.value, full.value[:, t], atol=1e-5, rtol=0)
    assert full.outputs.shape == (B, T, K) and full.action_mean.shape == (B, T, 2) and full.value.shape == (B, T)


def test_step_does_not_change_the_given_cache() -> None:
    model = make_model()
    features, states, actions = episode()
    with torch.no_grad():
        _, cache = model.step(features[:, 0], states[:, 0], actions[:, 0])
        a, _ = model.step(features[:, 1], states[:, 1], actions[:, 1], cache)
        b, _ = model.step(features[:, 1], states[:, 1], actions[:, 1], cache)
    assert cache.steps == 1
    torch.testing.assert_close(a.outputs, b.outputs)


def test_causal() -> None:
    model = make_model()
    features, states, actions = episode()
    changed = features.clone()
    # Not a constant shift: the feature LayerNorm would erase it.
    changed[:, 4] = torch.randn(B, D, generator=torch.Generator().manual_seed(7))
    with torch.no_grad():
        before, after = model(features, states, actions), model(changed, states, actions)
    for x, y in zip(before, after, strict=True):
        torch.testing.assert_close(x[:, :4], y[:, :4], atol=1e-6, rtol=0)
        assert not torch.allclose(x[:, 4], y[:, 4], atol=1e-6)


def test_action_mean_within_bounds_for_extreme_inputs() -> None:
    model = make_model()
    features, states, actions = episode()
    with torch.no_grad():
        out = model(features * 100, states * 100, actions * 100)
    bound = torch.tensor(MAX_STEP)
    assert (out.action_mean.abs() <= bound).all()


def test_action_distribution_fixed_std_and_log_prob() -> None:
    model = make_model()
    mean = torch.tensor([[1.0, -2.0]])
    dist = model.action_distribution(mean)
    std = torch.tensor([[0.3 * MAX_STEP[0], 0.3 * MAX_STEP[1]]])
    torch.testing.assert_close(dist.stddev, std)
    torch.testing.assert_close(dist.mean, mean)
    action = torch.tensor([[3.0, 0.5]])
    expected = sum(
        -((a - m) ** 2) / (2 * s**2) - math.log(s) - 0.5 * math.log(2 * math.pi)
        for a, m, s in zip(action[0].tolist(), mean[0].tolist(), std[0].tolist(), strict=True)
    )
    log_prob = model.log_prob(mean, action)
    assert log_prob.shape == (1,)
    assert log_prob.item() == pytest.approx(expected, abs=1e-5)
    assert model.log_prob(torch.zeros(B, T, 2), torch.ones(B, T, 2)).shape == (B, T)


def test_exceeding_max_steps_raises() -> None:
    model = make_model(max_steps=4)
    features, states, actions = episode(t=5)
    with torch.no_grad():
        model(features[:, :4], states[:, :4], actions[:, :4])
        with pytest.raises(ValueError, match="max_steps"):
            model(features, states, actions)
        cache = None
        for t in range(4):
            _, cache = model.step(features[:, t], states[:, t], actions[:, t], cache)
        with pytest.raises(ValueError, match="max_steps"):
            model.step(features[:, 4], states[:, 4], actions[:, 4], cache)


def test_transformer_step_matches_forward() -> None:
    torch.manual_seed(0)
    transformer = CausalTransformer(TransformerConfig(d_model=16, layers=1, heads=2, max_steps=8)).eval()
    tokens = torch.randn(2, 5, 16)
    with torch.no_grad():
        full = transformer(tokens)
        cache = KVCache.empty()
        for t in range(5):
            y, cache = transformer.step(tokens[:, t], cache)
            torch.testing.assert_close(y, full[:, t], atol=1e-5, rtol=0)


def grads(params: list[torch.nn.Parameter]) -> bool:
    return any(p.grad is not None and p.grad.abs().sum() > 0 for p in params)


def test_gradient_paths() -> None:
    model = make_model()
    features, states, actions = episode()
    model(features, states, actions).outputs.square().sum().backward()
    assert grads(list(model.feature_proj.parameters())) and grads(list(model.context_proj.parameters()))
    assert grads(list(model.transformer.parameters()))
    assert not grads(list(model.action_head.parameters()))
    assert not grads(list(model.value_head.parameters()))

    model.zero_grad(set_to_none=True)
    model(features, states, actions).action_mean.square().sum().backward()
    assert grads(model.policy_parameters())


def test_parameter_groups_partition_all_parameters() -> None:
    model = make_model()
    groups = [model.policy_parameters(), model.perception_parameters(), model.value_parameters()]
    ids = [{id(p) for p in g} for g in groups]
    assert all(len(i) == len(g) and i for i, g in zip(ids, groups, strict=True))
    assert not (ids[0] & ids[1]) and not (ids[0] & ids[2]) and not (ids[1] & ids[2])
    assert ids[0] | ids[1] | ids[2] == {id(p) for p in model.parameters()}
    assert {id(p) for p in model.action_head.parameters()} == ids[0]
    assert {id(p) for p in model.value_head.parameters()} == ids[2]


def test_shape_errors() -> None:
    model = make_model()
    features, states, actions = episode()
    with pytest.raises(ValueError, match="features"):
        model(features[..., :-1], states, actions)
    with pytest.raises(ValueError, match="states"):
        model.step(features[:, 0], states[:, 0, :1], actions[:, 0])


def test_a_learned_std_starts_at_action_std_is_a_policy_parameter_and_learns() -> None:
    """With `learn_std` the std is a parameter of the policy group, starting where the fixed one
    is; raising the log-probability of actions far from the mean widens it."""
    torch.manual_seed(0)
    config = DefenderConfig(transformer=TransformerConfig(d_model=32, layers=2, heads=4), learn_std=True)
    model = ActiveDefender(D, K, MAX_STEP, LOW, HIGH, config)
    mean = torch.zeros(1, 2)
    torch.testing.assert_close(model.action_distribution(mean).stddev, torch.tensor([[3.0, 1.5]]))
    assert any(p is model.log_std for p in model.policy_parameters())
    groups = [model.policy_parameters(), model.perception_parameters(), model.value_parameters()]
    assert sum(len(g) for g in groups) == len(list(model.parameters()))
    optimizer = torch.optim.SGD([model.log_std], lr=0.1)
    for _ in range(5):
        optimizer.zero_grad()
        (-model.log_prob(mean, torch.tensor([[9.0, 4.5]]))).sum().backward()  # 3 stds out
        optimizer.step()
    assert torch.all(model.action_distribution(mean).stddev > torch.tensor([[3.0, 1.5]]))


@pytest.mark.parametrize("policy_input", ["belief", "state"])
def test_only_a_belief_reading_policy_follows_the_observations(policy_input: str) -> None:
    """Other features (another patch in the views) change the belief policy's actions and leave
    the state policy's alone, while both perception outputs change: a patch cannot steer it."""
    torch.manual_seed(0)
    config = DefenderConfig(transformer=TransformerConfig(d_model=32, layers=2, heads=4), policy_input=policy_input)
    model = ActiveDefender(D, K, MAX_STEP, LOW, HIGH, config).eval()
    features, states, actions = episode()
    with torch.no_grad():
        one, other = model(features, states, actions), model(features + torch.randn_like(features), states, actions)
    assert not torch.allclose(one.outputs, other.outputs)
    assert torch.allclose(one.action_mean, other.action_mean) == (policy_input == "state")
    with pytest.raises(ConfigError, match="policy_input"):
        DefenderConfig(policy_input="image")
