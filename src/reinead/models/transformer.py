"""A small causal (GPT-style) transformer over the steps of an episode, with a key/value cache.

`CausalTransformer.forward` runs a whole prefix of T tokens at once (causal mask); `step` runs
one new token against a `KVCache` of the earlier steps, so step t costs O(t) instead of
re-running the prefix. Both give the same outputs up to float error.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
import torch.nn.functional as F
from torch import Tensor, nn


@dataclass(frozen=True)
class TransformerConfig:
    """Size of the causal transformer."""

    d_model: int = 128
    """Width of the tokens and of the residual stream."""
    layers: int = 2
    """Number of transformer blocks."""
    heads: int = 4
    """Attention heads per block; must divide d_model."""
    max_steps: int = 32
    """Longest history (tokens) the model accepts; the size of the position embedding."""
    dropout: float = 0.0
    """Dropout on attention weights and on the residual branches (training only)."""

    def __post_init__(self) -> None:
        if self.d_model <= 0 or self.layers <= 0 or self.heads <= 0 or self.max_steps <= 0:
            raise ValueError(f"transformer sizes must be positive, got {self}")
        if self.d_model % self.heads:
            raise ValueError(f"d_model {self.d_model} is not divisible by heads {self.heads}")
        if not 0.0 <= self.dropout < 1.0:
            raise ValueError(f"dropout must lie in [0, 1), got {self.dropout}")


LayerCache = tuple[Tensor, Tensor]
"""Keys and values of one layer, each B x heads x t x head_dim."""


# eq=False: the generated __eq__ would compare tensors, which has no single truth value.
@dataclass(frozen=True, eq=False)
class KVCache:
    """Keys and values of every layer for the steps run so far.

    Immutable: `CausalTransformer.step` returns a new cache, so an old one can be reused
    (e.g. to branch an episode). An empty cache has no layer entries.

    Attributes:
        keys: one B x heads x t x head_dim tensor per layer (empty tuple before the first step).
        values: same shapes as keys.
    """

    keys: tuple[Tensor, ...] = ()
    values: tuple[Tensor, ...] = ()

    @classmethod
    def empty(cls) -> KVCache:
        """A cache for a new episode (zero steps)."""
        return cls()

    @property
    def steps(self) -> int:
        """Number of steps (tokens) held, t."""
        return self.keys[0].shape[2] if self.keys else 0

    def layer(self, index: int) -> LayerCache | None:
        """The (keys, values) of layer `index`, or None for an empty cache."""
        return (self.keys[index], self.values[index]) if self.keys else None


class CausalSelfAttention(nn.Module):
    """Multi-head self-attention where a token sees only itself and earlier tokens."""

    def __init__(self, config: TransformerConfig) -> None:
        super().__init__()
        self.heads = config.heads
        self.dropout = config.dropout
        self.qkv = nn.Linear(config.d_model, 3 * config.d_model)
        self.proj = nn.Linear(config.d_model, config.d_model)
        self.resid_dropout = nn.Dropout(config.dropout)

    def forward(self, x: Tensor, cache: LayerCache | None = None) -> tuple[Tensor, LayerCache]:
        """Attend causally.

        Args:
            x: B x T x d, the new tokens.
            cache: keys and values of the earlier S steps (B x heads x S x head_dim each), or None.

        Returns:
            B x T x d outputs, and the keys and values of all S + T steps for the next call.
        """
        b, t, d = x.shape
        q, k, v = self.qkv(x).split(d, dim=2)
        q, k, v = (z.view(b, t, self.heads, d // self.heads).transpose(1, 2) for z in (q, k, v))
        dropout_p = self.dropout if self.training else 0.0
        if cache is None:
            y = F.scaled_dot_product_attention(q, k, v, dropout_p=dropout_p, is_causal=True)
        else:
            k = torch.cat((cache[0], k), dim=2)
            v = torch.cat((cache[1], v), dim=2)
            s = k.shape[2]
            # New token i sits at position s - t + i and sees every key up to there; is_causal
            # would align the mask to the top-left corner, which is wrong when s > t.
            mask = torch.ones(t, s, dtype=torch.bool, device=x.device).tril(diagonal=s - t)
            y = F.scaled_dot_product_attention(q, k, v, attn_mask=mask, dropout_p=dropout_p)
        y = y.transpose(1, 2).reshape(b, t, d)
        return self.resid_dropout(self.proj(y)), (k, v)


class Block(nn.Module):
    """Pre-LayerNorm transformer block: x + attn(ln(x)), then x + mlp(ln(x))."""

    def __init__(self, config: TransformerConfig) -> None:
        super().__init__()
        self.ln_1 = nn.LayerNorm(config.d_model)
        self.attn = CausalSelfAttention(config)
        self.ln_2 = nn.LayerNorm(config.d_model)
        self.mlp = nn.Sequential(
            nn.Linear(config.d_model, 4 * config.d_model),
            nn.GELU(),
            nn.Linear(4 * config.d_model, config.d_model),
            nn.Dropout(config.dropout),
        )

    def forward(self, x: Tensor, cache: LayerCache | None = None) -> tuple[Tensor, LayerCache]:
        """x: B x T x d -> (B x T x d, this layer's keys and values); see `CausalSelfAttention`."""
        a, kv = self.attn(self.ln_1(x), cache)
        x = x + a
        x = x + self.mlp(self.ln_2(x))
        return x, kv


class CausalTransformer(nn.Module):
    """Learned position embedding, `layers` blocks and a final LayerNorm."""

    def __init__(self, config: TransformerConfig = TransformerConfig()) -> None:
        super().__init__()
        self.config = config
        self.position = nn.Embedding(config.max_steps, config.d_model)
        self.dropout = nn.Dropout(config.dropout)
        self.blocks = nn.ModuleList(Block(config) for _ in range(config.layers))
        self.ln_f = nn.LayerNorm(config.d_model)
        self.apply(_init_weights)

    def forward(self, tokens: Tensor) -> Tensor:
        """Run a whole prefix: tokens B x T x d -> B x T x d; output t depends on tokens <= t."""
        t = tokens.shape[1]
        if t > self.config.max_steps:
            raise ValueError(f"history of {t} steps exceeds max_steps {self.config.max_steps}")
        x = self.dropout(tokens + self.position(torch.arange(t, device=tokens.device)))
        for block in self.blocks:
            x, _ = block(x)
        return self.ln_f(x)

    def step(self, token: Tensor, cache: KVCache) -> tuple[Tensor, KVCache]:
        """Run one new token at position `cache.steps`.

        Args:
            token: B x d.
            cache: the keys and values of the earlier steps (`KVCache.empty()` for a new episode).

        Returns:
            B x d output, and a new cache holding one more step (the given cache is not changed).
        """
        t = cache.steps
        if t >= self.config.max_steps:
            raise ValueError(f"history of {t + 1} steps exceeds max_steps {self.config.max_steps}")
        position = self.position(torch.tensor([t], device=token.device))
        x = self.dropout(token.unsqueeze(1) + position)
        keys, values = [], []
        for i, block in enumerate(self.blocks):
            x, (k, v) = block(x, cache.layer(i))
            keys.append(k)
            values.append(v)
        return self.ln_f(x).squeeze(1), KVCache(tuple(keys), tuple(values))


def _init_weights(module: nn.Module) -> None:
    # GPT-2 initialisation: small normal weights, zero biases.
    if isinstance(module, nn.Linear | nn.Embedding):
        nn.init.normal_(module.weight, mean=0.0, std=0.02)
    if isinstance(module, nn.Linear) and module.bias is not None:
        nn.init.zeros_(module.bias)
