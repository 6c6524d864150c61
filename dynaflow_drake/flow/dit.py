"""A 1D Diffusion Transformer over the planning horizon (adaLN-Zero conditioning on time and c)."""

from __future__ import annotations

import dataclasses
import functools
import math
from typing import Annotated

import flax.linen as nn
import jax
import jax.numpy as jnp

from dynaflow_drake.config_schema import Range
from dynaflow_drake.errors import UserInputError


@dataclasses.dataclass(frozen=True)
class DiTConfig:
    """Size of the network; `in_dim`/`out_dim` are set by the method (DynaFlow: 37 -> 12 actions)."""

    d_model: Annotated[int, Range(2, 8192)] = 416
    num_heads: Annotated[int, Range(1, 256)] = 8
    depth: Annotated[int, Range(1, 64)] = 3
    mlp_ratio: Annotated[float, Range(0.0, 64.0, open="lo")] = 4.0
    cond_hidden: Annotated[int, Range(1, 65536)] = 512
    time_freqs: Annotated[int, Range(2, 65536)] = 256

    def check(self, key: str = "model") -> None:
        """Raise UserInputError unless the sizes fit together: the position and time features are sin/cos pairs
        (d_model, time_freqs even), the heads split d_model evenly, the MLP has a unit."""
        if self.d_model % 2 or self.d_model % self.num_heads:
            raise UserInputError(f"{key}.d_model: expected an even multiple of {key}.num_heads ({self.num_heads}), got {self.d_model}")
        if self.time_freqs % 2:
            raise UserInputError(f"{key}.time_freqs: expected an even number (sin/cos pairs), got {self.time_freqs}")
        if int(self.d_model * self.mlp_ratio) < 1:
            raise UserInputError(f"{key}.mlp_ratio: expected d_model x mlp_ratio >= 1, got {self.mlp_ratio}")

    @classmethod
    def preset(cls, name: str) -> "DiTConfig":
        """'default' (~10.3 M parameters with DynaFlow's dims) or 'small' (CPU tests and CPU-only users)."""
        presets = {"default": cls(), "small": cls(d_model=96, num_heads=4, depth=3, cond_hidden=128, time_freqs=64)}
        if name not in presets:
            raise UserInputError(f"model preset: expected one of {sorted(presets)}, got {name!r}")
        return presets[name]


def sinusoidal(x: jnp.ndarray, dim: int, max_period: float = 10_000.0) -> jnp.ndarray:
    """Sinusoidal features of x (...,) -> (..., dim)."""
    half = dim // 2
    freqs = jnp.exp(-math.log(max_period) * jnp.arange(half) / half)
    args = x[..., None] * freqs
    return jnp.concatenate([jnp.cos(args), jnp.sin(args)], axis=-1)


def _modulate(x, shift, scale):
    return x * (1.0 + scale[:, None, :]) + shift[:, None, :]


class DiTBlock(nn.Module):
    """Self-attention + MLP, each modulated (shift, scale, gate) by the conditioning embedding."""

    d_model: int
    num_heads: int
    mlp_ratio: float
    dtype: jnp.dtype = jnp.float32

    @nn.compact
    def __call__(self, x, emb):
        dense = functools.partial(nn.Dense, dtype=self.dtype)
        norm = functools.partial(nn.LayerNorm, use_bias=False, use_scale=False, dtype=self.dtype)
        mod = dense(6 * self.d_model, kernel_init=nn.initializers.zeros)(nn.silu(emb))
        shift1, scale1, gate1, shift2, scale2, gate2 = jnp.split(mod, 6, axis=-1)
        h = _modulate(norm()(x), shift1, scale1)
        h = nn.MultiHeadDotProductAttention(num_heads=self.num_heads, dtype=self.dtype)(h, h)
        x = x + gate1[:, None, :] * h
        h = _modulate(norm()(x), shift2, scale2)
        h = dense(int(self.d_model * self.mlp_ratio))(h)
        h = dense(self.d_model)(nn.gelu(h))
        return x + gate2[:, None, :] * h


class DiT1D(nn.Module):
    """D(X_t, c, t): X_t (B, H, in_dim), c (B, cond_dim), t (B,) -> (B, H, out_dim) float32.

    dtype: the compute dtype of every layer (parameters stay float32); bfloat16 is a training-speed
    option, the output is cast back to float32 before tanh, so Φ never sees it."""

    config: DiTConfig
    out_dim: int
    bounded: bool  # tanh output in [-1, 1] (actions)
    dtype: jnp.dtype = jnp.float32

    @nn.compact
    def __call__(self, x_t, cond, t):
        cfg = self.config
        dense = functools.partial(nn.Dense, dtype=self.dtype)
        horizon = x_t.shape[1]
        x = dense(cfg.d_model)(x_t) + sinusoidal(jnp.arange(horizon, dtype=x_t.dtype), cfg.d_model)[None]
        t_emb = dense(cfg.d_model)(nn.silu(dense(cfg.d_model)(sinusoidal(t * 1000.0, cfg.time_freqs))))
        c_emb = dense(cfg.d_model)(nn.silu(dense(cfg.cond_hidden)(cond)))
        emb = t_emb + c_emb
        for _ in range(cfg.depth):
            x = DiTBlock(cfg.d_model, cfg.num_heads, cfg.mlp_ratio, self.dtype)(x, emb)
        shift, scale = jnp.split(dense(2 * cfg.d_model, kernel_init=nn.initializers.zeros)(nn.silu(emb)), 2, axis=-1)
        x = _modulate(nn.LayerNorm(use_bias=False, use_scale=False, dtype=self.dtype)(x), shift, scale)
        out = dense(self.out_dim, kernel_init=nn.initializers.zeros)(x).astype(jnp.float32)
        return jnp.tanh(out) if self.bounded else out


def count_params(params) -> int:
    """Number of scalars in a parameter pytree."""
    return int(sum(p.size for p in jax.tree_util.tree_leaves(params)))
