"""The ODE vector field f_theta(z, t): a small time-conditioned UNet (docs/method.md, "The vector field").

Channels-last throughout; circular padding in every 3x3 convolution; zero-initialised head, so that at
initialisation dz/dt is exactly 0.
"""

from __future__ import annotations

import dataclasses

import equinox as eqx
import jax
import jax.numpy as jnp
from jaxtyping import Array, Float, PRNGKeyArray

from .layers import TIME_ENCODINGS, Conv, GroupNorm, Linear, downsample2, num_groups, upsample2


@dataclasses.dataclass(frozen=True)
class UNetConfig:
    channels: int = 12
    widths: tuple[int, ...] = (32, 64, 128)
    attention: bool = True
    heads: int = 4
    head_dim: int = 8
    time_encoding: str = "transformer"  # how t enters the time MLP (layers.TIME_ENCODINGS); "octaves" varies
    # every frequency over [t_I, t_E], "transformer" (the default, what older runs were trained with) two of them

    @property
    def multiple(self) -> int:
        """Spatial sizes must be divisible by this (one halving per level below the top)."""
        return 2 ** (len(self.widths) - 1)

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)


class ConvBlock(eqx.Module):
    """conv -> GroupNorm -> AdaGN x*(1+scale)+shift (zero-initialised) -> Swish (or Sigmoid)."""

    conv: Conv
    norm: GroupNorm
    film: Linear
    sigmoid: bool = eqx.field(static=True)

    def __init__(self, cin: int, cout: int, temb: int, *, key: PRNGKeyArray, kernel: int = 3, sigmoid: bool = False):
        ckey, fkey = jax.random.split(key)
        self.conv = Conv(cin, cout, kernel, key=ckey)
        self.norm = GroupNorm(num_groups(cout), cout)
        self.film = Linear(temb, 2 * cout, key=fkey, zero=True)
        self.sigmoid = sigmoid

    def __call__(self, x: Float[Array, "h w cin"], temb: Float[Array, " e"]) -> Float[Array, "h w cout"]:
        x = self.norm(self.conv(x))
        scale, shift = jnp.split(self.film(jax.nn.silu(temb)), 2)
        x = x * (1.0 + scale) + shift
        return jax.nn.sigmoid(x) if self.sigmoid else jax.nn.swish(x)


class LinearAttention(eqx.Module):
    """Residual linear-time self-attention over pixels (softmax over keys along pixels, context = k v^T)."""

    norm: GroupNorm
    qkv: Linear
    out: Linear
    heads: int = eqx.field(static=True)
    head_dim: int = eqx.field(static=True)

    def __init__(self, channels: int, heads: int, head_dim: int, *, key: PRNGKeyArray):
        qkey, okey = jax.random.split(key)
        inner = heads * head_dim
        self.norm = GroupNorm(num_groups(channels), channels)
        self.qkv = Linear(channels, 3 * inner, key=qkey)
        self.out = Linear(inner, channels, key=okey, zero=True)
        self.heads, self.head_dim = heads, head_dim

    def __call__(self, x: Float[Array, "h w c"]) -> Float[Array, "h w c"]:
        h, w, c = x.shape
        qkv = self.qkv(self.norm(x)).reshape(h * w, 3, self.heads, self.head_dim)
        q, k, v = qkv[:, 0], qkv[:, 1], qkv[:, 2]  # (N, heads, d)
        q = jax.nn.softmax(q, axis=-1) * self.head_dim**-0.5
        k = jax.nn.softmax(k, axis=0)
        context = jnp.einsum("nhd,nhe->hde", k, v)
        y = jnp.einsum("nhd,hde->nhe", q, context).reshape(h, w, self.heads * self.head_dim)
        return x + self.out(y)


class Identity(eqx.Module):
    def __call__(self, x):
        return x


class UNet(eqx.Module):
    """f_theta(z, t) for one latent image z of shape (H, W, C)."""

    config: UNetConfig = eqx.field(static=True)
    time_mlp: tuple[Linear, Linear]
    stem: ConvBlock
    down_blocks: tuple[ConvBlock, ...]
    down_attn: tuple[eqx.Module, ...]
    down_convs: tuple[Conv, ...]
    mid_block: ConvBlock
    mid_attn: eqx.Module
    up_convs: tuple[Conv, ...]
    up_blocks: tuple[ConvBlock, ...]
    up_attn: tuple[eqx.Module, ...]
    head_block: ConvBlock
    head: Conv

    def __init__(self, config: UNetConfig, *, key: PRNGKeyArray):
        self.config = config
        ws = config.widths
        base, temb = ws[0], 2 * ws[0]
        keys = iter(jax.random.split(key, 64))

        def attn(c):
            return LinearAttention(c, config.heads, config.head_dim, key=next(keys)) if config.attention else Identity()

        self.time_mlp = (Linear(base, temb, key=next(keys)), Linear(temb, temb, key=next(keys)))
        self.stem = ConvBlock(config.channels, base, temb, key=next(keys))
        levels = ws[:-1]
        self.down_blocks = tuple(ConvBlock(w, w, temb, key=next(keys)) for w in levels)
        self.down_attn = tuple(attn(w) for w in levels)
        self.down_convs = tuple(Conv(w, wn, 3, key=next(keys)) for w, wn in zip(levels, ws[1:]))
        self.mid_block = ConvBlock(ws[-1], ws[-1], temb, key=next(keys))
        self.mid_attn = attn(ws[-1])
        rev = list(reversed(levels))
        self.up_convs = tuple(Conv(wn, w, 3, key=next(keys)) for w, wn in zip(rev, reversed(ws[1:])))
        self.up_blocks = tuple(ConvBlock(2 * w, w, temb, key=next(keys)) for w in rev)
        self.up_attn = tuple(attn(w) for w in rev)
        self.head_block = ConvBlock(2 * base, base, temb, kernel=1, sigmoid=True, key=next(keys))
        self.head = Conv(base, config.channels, 1, key=next(keys), zero=True)

    def __call__(self, t: Float[Array, ""], z: Float[Array, "h w c"]) -> Float[Array, "h w c"]:
        emb = TIME_ENCODINGS[self.config.time_encoding](t, self.config.widths[0])
        emb = self.time_mlp[1](jax.nn.silu(self.time_mlp[0](emb)))
        x0 = self.stem(z, emb)
        x, skips = x0, []
        for block, at, down in zip(self.down_blocks, self.down_attn, self.down_convs):
            x = at(block(x, emb))
            skips.append(x)
            x = down(downsample2(x))
        x = self.mid_attn(self.mid_block(x, emb))
        for up, block, at in zip(self.up_convs, self.up_blocks, self.up_attn):
            x = up(upsample2(x))
            x = at(block(jnp.concatenate([x, skips.pop()], axis=-1), emb))
        x = self.head_block(jnp.concatenate([x, x0], axis=-1), emb)
        return self.head(x)


def count_parameters(model: eqx.Module) -> int:
    return sum(x.size for x in jax.tree_util.tree_leaves(eqx.filter(model, eqx.is_inexact_array)))
