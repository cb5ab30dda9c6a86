"""The Rein-EAD active defender: a causal transformer over (feature, camera state, last action) steps.

Each step t is one token built from the frozen backbone's feature f_t (dim D), the camera state
s_t = (yaw, pitch) in degrees normalised to [-1, 1] over the feasible region, and the previous
action a_{t-1} normalised by the per-step bound (zeros at t = 0). Three heads read the
transformer's output at t: the task output (class logits), the mean of the next camera action
(degrees, within +-max_step) and the value for PPO. The module never sees images: the caller
runs the backbone and passes features. Beyond the paper, the task output may instead be a weighted
average of the frozen backbone's softmax over the views seen so far (`DefenderConfig.fusion`).
"""

from __future__ import annotations

import copy
import math
from dataclasses import dataclass, field
from typing import NamedTuple

import torch
from torch import Tensor, nn
from torch.distributions import Normal

from reinead.errors import ConfigError
from reinead.models.transformer import CausalTransformer, KVCache, TransformerConfig

POLICY_INPUTS = ("belief", "state")
FUSIONS = ("head", "views")


@dataclass(frozen=True)
class DefenderConfig:
    """Settings of `ActiveDefender`."""

    transformer: TransformerConfig = field(default_factory=TransformerConfig)
    """Size of the causal transformer that fuses the steps."""
    action_std: float = 0.3
    """Exploration std of the action distribution, as a fraction of the per-step bound: fixed, as
    the paper's Gaussian policy, or where `learn_std` is set, the learned std's start."""
    learn_std: bool = False
    """Beyond the paper: the std (one per action dimension) is a parameter of the policy that PPO
    learns with the mean, so the policy may keep the randomness an attacker who knows its
    trajectory cannot plan for (`rein_ead`, which samples its actions)."""
    head_hidden: int = 128
    """Hidden width of the action and value MLP heads."""
    policy_input: str = "belief"
    """What the action head reads: "belief", the transformer's output b_t, as the paper's policy
    pi(b_t); or, beyond the paper, "state", the camera state and the last action alone, so that
    the policy is a distribution over trajectories that no observation, and so no patch, can
    steer (docs/results.md, the policy's contribution)."""
    sided: bool = False
    """Beyond the paper: the policy turns to one side per episode. Its mean yaw step is a magnitude
    in [0, max_step] signed by a fair coin drawn at the episode's start (`side`), so its
    trajectories come as two mirror images an attacker cannot tell apart in advance; the pitch
    step is as without it. Why: a Gaussian policy has one mode, and on the yaw-symmetric orbit
    the two sides' blind views average to the front (docs/results.md, the policy's contribution)."""
    fusion: str = "head"
    """How the task output y_t fuses the views: "head", the task head over b_t, as the paper's; or,
    beyond the paper (classification), "views", the frozen backbone's softmax over views 0..t
    averaged with weights exp(s_i), s_i a gate over b_i that starts at zero. So the fused answer
    starts as the plain average, which keeps what every view offers, and one view's share of it,
    a patched view's too, is bounded by its weight (`view_fusion`)."""

    def __post_init__(self) -> None:
        if self.policy_input not in POLICY_INPUTS:
            raise ConfigError(f"policy_input must be one of {', '.join(POLICY_INPUTS)}, got {self.policy_input!r}")
        if self.fusion not in FUSIONS:
            raise ConfigError(f"fusion must be one of {', '.join(FUSIONS)}, got {self.fusion!r}")
        if self.action_std <= 0:
            raise ConfigError(f"action_std must be positive, got {self.action_std}")
        if self.head_hidden <= 0:
            raise ConfigError(f"head_hidden must be positive, got {self.head_hidden}")


class DefenderOutput(NamedTuple):
    """What the defender predicts at each step (leading B, or B x T for `forward`)."""

    outputs: Tensor
    """Task head output: B x K (step) or B x T x K (forward)."""
    action_mean: Tensor
    """Mean of the next camera action (d_yaw, d_pitch) in degrees: B x 2 or B x T x 2."""
    value: Tensor
    """Value estimate: B or B x T."""
    belief: Tensor
    """The transformer's output b_t that the heads read: B x d or B x T x d."""


class StepCache(NamedTuple):
    """What `ActiveDefender.step` keeps of an episode's earlier steps."""

    transformer: KVCache
    """The transformer's keys and values."""
    evidence: tuple[Tensor, Tensor] | None = None
    """For `DefenderConfig.fusion` "views": logsumexp over the views so far of s_i + log p_i
    (B x K) and of s_i (B x 1), whose difference is the fused log-probabilities."""

    @property
    def steps(self) -> int:
        """Number of steps held, t."""
        return self.transformer.steps


def view_fusion(gates: Tensor, log_probs: Tensor, dim: int = 1) -> Tensor:
    """log sum_i w_i p_i with w_i = softmax(gates)_i over the views 0..t, for every t along `dim`:
    gates ... x T x 1, log_probs ... x T x K -> ... x T x K log-probabilities."""
    return torch.logcumsumexp(gates + log_probs, dim) - torch.logcumsumexp(gates, dim)


class ActiveDefender(nn.Module):
    """Perception and policy in one causal model over the steps of an episode.

    Args:
        feature_dim: D, the size of the backbone features.
        num_outputs: K, the size of the task output (number of classes).
        max_step: largest |d_yaw|, |d_pitch| of one action in degrees.
        state_low: (yaw, pitch) lower corner of the feasible region in degrees.
        state_high: (yaw, pitch) upper corner of the feasible region in degrees.
        config: model sizes and the exploration std.
        view_head: the frozen backbone's head (features to class logits), which the "views"
            fusion reads (`DefenderConfig.fusion`); copied into the model, frozen.
    """

    def __init__(
        self,
        feature_dim: int,
        num_outputs: int,
        max_step: tuple[float, float],
        state_low: tuple[float, float],
        state_high: tuple[float, float],
        config: DefenderConfig = DefenderConfig(),
        view_head: nn.Module | None = None,
    ) -> None:
        super().__init__()
        if feature_dim <= 0 or num_outputs <= 0:
            raise ConfigError(f"feature_dim and num_outputs must be positive, got {feature_dim}, {num_outputs}")
        if len(max_step) != 2 or min(max_step) <= 0:
            raise ConfigError(f"max_step must be two positive numbers, got {max_step}")
        if len(state_low) != 2 or len(state_high) != 2 or any(
            h <= lo for lo, h in zip(state_low, state_high, strict=True)
        ):
            raise ConfigError(f"state_high {state_high} must exceed state_low {state_low} in both dims")
        if (config.fusion == "views") != (view_head is not None):
            raise ConfigError("the views fusion reads the backbone's head (view_head), and only it does")
        self.config = config
        self.feature_dim = feature_dim
        d = config.transformer.d_model
        self.register_buffer("max_step", torch.tensor(max_step, dtype=torch.float32))
        self.register_buffer("state_low", torch.tensor(state_low, dtype=torch.float32))
        self.register_buffer("state_high", torch.tensor(state_high, dtype=torch.float32))

        # Token embedding. Backbone features can have any scale, hence the LayerNorm.
        self.feature_norm = nn.LayerNorm(feature_dim)
        self.feature_proj = nn.Linear(feature_dim, d)
        self.context_proj = nn.Linear(4, d)  # normalised (yaw, pitch, d_yaw, d_pitch)
        self.transformer = CausalTransformer(config.transformer)

        h = config.head_hidden
        if view_head is None:
            self.task_head = nn.Sequential(nn.LayerNorm(d), nn.Linear(d, num_outputs))
        else:
            self.view_head = copy.deepcopy(view_head).requires_grad_(False)
            self.view_temperature = 1.0  # the views' softmax temperature (`Defense.softened`)
            self.view_gate = nn.Linear(d, 1)
            nn.init.zeros_(self.view_gate.weight)
            nn.init.zeros_(self.view_gate.bias)
        self.action_head = nn.Sequential(nn.Linear(d if config.policy_input == "belief" else 4, h), nn.GELU(),
                                         nn.Linear(h, 2))
        self.value_head = nn.Sequential(nn.Linear(d, h), nn.GELU(), nn.Linear(h, 1))
        if config.learn_std:  # log of the std as a fraction of max_step
            self.log_std = nn.Parameter(torch.full((2,), math.log(config.action_std)))

    def context(self, states: Tensor, previous_actions: Tensor) -> Tensor:
        """... x 4 normalised (yaw, pitch, d_yaw, d_pitch) of states and previous actions (degrees),
        on the model's device."""
        states, previous_actions = states.to(self.max_step.device), previous_actions.to(self.max_step.device)
        state = 2 * (states - self.state_low) / (self.state_high - self.state_low) - 1
        return torch.cat((state, previous_actions / self.max_step), dim=-1)

    def embed(self, features: Tensor, context: Tensor) -> Tensor:
        """Tokens from features ... x D and their `context` ... x 4 -> ... x d."""
        return self.feature_proj(self.feature_norm(features)) + self.context_proj(context)

    def _heads(self, h: Tensor, context: Tensor, side: Tensor | None, outputs: Tensor) -> DefenderOutput:
        raw = self.action_head(h if self.config.policy_input == "belief" else context)
        if self.config.sided:  # the yaw step's magnitude, signed by the episode's side
            sign = 1.0 if side is None else side.to(raw.device).view(-1, *[1] * (raw.dim() - 1))
            unit = torch.cat((torch.sigmoid(raw[..., :1]) * sign, torch.tanh(raw[..., 1:])), dim=-1)
        else:
            unit = torch.tanh(raw)
        return DefenderOutput(outputs, unit * self.max_step, self.value_head(h).squeeze(-1), h)

    def _view_evidence(self, h: Tensor, features: Tensor) -> tuple[Tensor, Tensor]:
        """The gates s_i (... x 1) and the backbone's log-probabilities log p_i (... x K) of views."""
        logits = self.view_head(features.to(h.device)) / self.view_temperature
        return self.view_gate(h), torch.log_softmax(logits, dim=-1)

    def forward(self, features: Tensor, states: Tensor, previous_actions: Tensor,
                side: Tensor | None = None) -> DefenderOutput:
        """Predict at every step of a prefix (causal: step t sees only steps <= t).

        Args:
            features: B x T x D backbone features.
            states: B x T x 2 camera (yaw, pitch) in degrees.
            previous_actions: B x T x 2 action taken before each step in degrees (zeros at t = 0).
            side: B episodes' sides, +-1, of a `DefenderConfig.sided` policy (None: +1).

        Returns:
            `DefenderOutput` with outputs B x T x K, action_mean B x T x 2, value B x T.
        """
        self._check(features, states, previous_actions, batch_dims=2)
        context = self.context(states, previous_actions)
        h = self.transformer(self.embed(features, context))
        outputs = self.task_head(h) if self.config.fusion == "head" else view_fusion(*self._view_evidence(h, features))
        return self._heads(h, context, side, outputs)

    def step(
        self, features: Tensor, state: Tensor, previous_action: Tensor, cache: StepCache | None = None,
        side: Tensor | None = None,
    ) -> tuple[DefenderOutput, StepCache]:
        """Predict at the next step of an episode, reusing the cached earlier steps.

        Args:
            features: B x D backbone features of the new observation.
            state: B x 2 camera (yaw, pitch) in degrees.
            previous_action: B x 2 last action in degrees (zeros at the first step).
            cache: the cache returned by the previous call; None starts a new episode.
            side: B episodes' sides, +-1, of a `DefenderConfig.sided` policy (None: +1).

        Returns:
            `DefenderOutput` with outputs B x K, action_mean B x 2, value B; and the new cache.
        """
        self._check(features, state, previous_action, batch_dims=1)
        context = self.context(state, previous_action)
        h, layers = self.transformer.step(self.embed(features, context),
                                          KVCache.empty() if cache is None else cache.transformer)
        if self.config.fusion == "head":
            return self._heads(h, context, side, self.task_head(h)), StepCache(layers)
        gates, log_probs = self._view_evidence(h, features)
        evidence = (gates + log_probs, gates)
        if cache is not None:
            evidence = tuple(torch.logaddexp(old, new) for old, new in zip(cache.evidence, evidence, strict=True))
        return self._heads(h, context, side, evidence[0] - evidence[1]), StepCache(layers, evidence)

    def action_distribution(self, action_mean: Tensor) -> Normal:
        """Normal over actions (degrees) around action_mean (... x 2), std = action_std * max_step
        (fixed, or learned from there: `DefenderConfig.learn_std`).

        Sampled actions may exceed the bound; the environment clips them.
        """
        fraction = self.log_std.exp() if self.config.learn_std else self.config.action_std
        std = (fraction * self.max_step).expand_as(action_mean)
        return Normal(action_mean, std, validate_args=False)  # a NaN flows on to the loss, which stops the phase

    def log_prob(self, action_mean: Tensor, actions: Tensor) -> Tensor:
        """Log-density of actions ... x 2 under `action_distribution(action_mean)`, summed over the 2 dims -> ..."""
        return self.action_distribution(action_mean).log_prob(actions).sum(-1)

    def policy_parameters(self) -> list[nn.Parameter]:
        """The action head's parameters (and the learned std's, `DefenderConfig.learn_std`)."""
        return list(self.action_head.parameters()) + ([self.log_std] if self.config.learn_std else [])

    def value_parameters(self) -> list[nn.Parameter]:
        """The value head's parameters."""
        return list(self.value_head.parameters())

    def perception_parameters(self) -> list[nn.Parameter]:
        """Everything learned except the action and value heads: token embedding, transformer, task
        head (or the views fusion's gate)."""
        frozen = list(self.view_head.parameters()) if self.config.fusion == "views" else []
        heads = {id(p) for p in self.policy_parameters() + self.value_parameters() + frozen}
        return [p for p in self.parameters() if id(p) not in heads]

    def _check(self, features: Tensor, states: Tensor, actions: Tensor, batch_dims: int) -> None:
        lead = features.shape[:-1]
        if features.dim() != batch_dims + 1 or features.shape[-1] != self.feature_dim:
            raise ValueError(f"features must be {'B x T' if batch_dims == 2 else 'B'} x {self.feature_dim}, "
                             f"got {tuple(features.shape)}")
        for name, x in (("states", states), ("previous actions", actions)):
            if x.shape != (*lead, 2):
                raise ValueError(f"{name} must be {(*lead, 2)}, got {tuple(x.shape)}")
