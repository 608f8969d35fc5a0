"""Channels-last (H, W, C) building blocks with circular padding.

Why not ``equinox.nn.Conv2d``: it is channels-first, and on XLA:CPU channels-first convolutions inside the ODE
solver's loop run several times slower than the same convolutions unrolled (jax-ml/jax#12868); channels-last ones
do not. Every array here is one unbatched image, (H, W, C), like equinox's own layers.
"""

from __future__ import annotations

import math

import equinox as eqx
import jax
import jax.numpy as jnp
from jaxtyping import Array, Float, PRNGKeyArray


def _conv_valid(xp: Float[Array, "h w cin"], w: Float[Array, "k k cin cout"]) -> Float[Array, "h2 w2 cout"]:
    return jax.lax.conv_general_dilated(
        xp[None], w, window_strides=(1, 1), padding="VALID", dimension_numbers=("NHWC", "HWIO", "NHWC")
    )[0]


def _patches(xp: Float[Array, "h w cin"], k: int, out_h: int, out_w: int) -> Float[Array, "n kkcin"]:
    """im2col: the k x k neighbourhoods of every output pixel, (out_h * out_w, k * k * cin), HWIO order."""
    cols = [xp[i : i + out_h, j : j + out_w] for i in range(k) for j in range(k)]
    return jnp.concatenate(cols, axis=-1).reshape(out_h * out_w, -1)


@jax.custom_vjp
def conv_valid(xp: Float[Array, "h w cin"], w: Float[Array, "k k cin cout"]) -> Float[Array, "h2 w2 cout"]:
    """A 'VALID' NHWC convolution whose backward pass stays fast inside loops.

    XLA:CPU's own gradient convolutions are 20-90x slower inside a while loop (the ODE solver's backward pass)
    than unrolled (benchmarks/); here the input gradient is a forward convolution with the flipped kernel and the
    weight gradient an im2col matmul, both of which keep their speed in a loop body. Same mathematics. The weight
    gradient is only computed when the weight is being differentiated (not for the fixed feature networks)."""
    return _conv_valid(xp, w)


def _conv_fwd(xp, w):
    return _conv_valid(xp.value, w.value), (xp.value, w.value, w.perturbed)


def _conv_bwd(res, g):
    xp, w, need_dw = res
    k, cin, cout = w.shape[0], w.shape[2], w.shape[3]
    oh, ow = g.shape[0], g.shape[1]
    if k == 1:
        dxp = g @ w[0, 0].T
        dw = (xp.reshape(-1, cin).T @ g.reshape(-1, cout)).reshape(w.shape) if need_dw else None
        return dxp, dw
    gp = jnp.pad(g, ((k - 1, k - 1), (k - 1, k - 1), (0, 0)))
    dxp = _conv_valid(gp, jnp.flip(w, (0, 1)).transpose(0, 1, 3, 2))
    dw = (_patches(xp, k, oh, ow).T @ g.reshape(-1, cout)).reshape(w.shape) if need_dw else None
    return dxp, dw


conv_valid.defvjp(_conv_fwd, _conv_bwd, symbolic_zeros=True)


def _uniform(key, shape, fan_in):
    bound = 1.0 / math.sqrt(fan_in)
    return jax.random.uniform(key, shape, minval=-bound, maxval=bound)


class Conv(eqx.Module):
    """k x k convolution, stride 1, circular ('wrap') padding so the output tiles seamlessly. Weight is HWIO."""

    weight: Float[Array, "k k cin cout"]
    bias: Float[Array, " cout"]

    def __init__(self, cin: int, cout: int, kernel: int, *, key: PRNGKeyArray, zero: bool = False):
        wkey, bkey = jax.random.split(key)
        fan_in = cin * kernel * kernel
        shape = (kernel, kernel, cin, cout)
        self.weight = jnp.zeros(shape) if zero else _uniform(wkey, shape, fan_in)
        self.bias = jnp.zeros((cout,)) if zero else _uniform(bkey, (cout,), fan_in)

    def __call__(self, x: Float[Array, "h w cin"]) -> Float[Array, "h w cout"]:
        k = self.weight.shape[0]
        if k > 1:
            p = k // 2
            x = jnp.pad(x, ((p, p), (p, p), (0, 0)), mode="wrap")
        return conv_valid(x, self.weight) + self.bias


class Linear(eqx.Module):
    weight: Float[Array, "cin cout"]
    bias: Float[Array, " cout"]

    def __init__(self, cin: int, cout: int, *, key: PRNGKeyArray, zero: bool = False):
        wkey, bkey = jax.random.split(key)
        self.weight = jnp.zeros((cin, cout)) if zero else _uniform(wkey, (cin, cout), cin)
        self.bias = jnp.zeros((cout,)) if zero else _uniform(bkey, (cout,), cin)

    def __call__(self, x: Float[Array, "... cin"]) -> Float[Array, "... cout"]:
        return x @ self.weight + self.bias


class GroupNorm(eqx.Module):
    """GroupNorm over (H, W, C/groups) with a learned per-channel affine."""

    groups: int = eqx.field(static=True)
    weight: Float[Array, " c"]
    bias: Float[Array, " c"]
    eps: float = eqx.field(static=True, default=1e-5)

    def __init__(self, groups: int, channels: int):
        self.groups = groups
        self.weight = jnp.ones((channels,))
        self.bias = jnp.zeros((channels,))

    def __call__(self, x: Float[Array, "h w c"]) -> Float[Array, "h w c"]:
        h, w, c = x.shape
        g = x.reshape(h, w, self.groups, c // self.groups)
        mean = g.mean(axis=(0, 1, 3), keepdims=True)
        var = jnp.square(g - mean).mean(axis=(0, 1, 3), keepdims=True)
        g = (g - mean) * jax.lax.rsqrt(var + self.eps)
        return g.reshape(h, w, c) * self.weight + self.bias


def num_groups(channels: int) -> int:
    """groups = min(channels / 4, 32) (docs/method.md)."""
    return max(1, min(channels // 4, 32))


def downsample2(x: Float[Array, "h w c"]) -> Float[Array, "h/2 w/2 c"]:
    """Bilinear x0.5 (half-pixel centres) == the mean of each 2x2 block; exact and periodic."""
    h, w, c = x.shape
    return x.reshape(h // 2, 2, w // 2, 2, c).mean(axis=(1, 3))


def upsample2(x: Float[Array, "h w c"]) -> Float[Array, "2*h 2*w c"]:
    """Bilinear x2 (half-pixel centres, weights 3/4 and 1/4) with periodic boundaries, so tiling is kept."""

    def up_axis(a, axis):
        prev = jnp.roll(a, 1, axis=axis)
        nxt = jnp.roll(a, -1, axis=axis)
        even = 0.75 * a + 0.25 * prev
        odd = 0.75 * a + 0.25 * nxt
        stacked = jnp.stack([even, odd], axis=axis + 1)
        shape = list(a.shape)
        shape[axis] *= 2
        return stacked.reshape(shape)

    return up_axis(up_axis(x, 0), 1)


def sinusoidal_embedding(t: Float[Array, ""], dim: int) -> Float[Array, " dim"]:
    """The Transformer's sinusoidal encoding of a scalar time: frequencies 10000^(-k/(dim/2-1)) radians per unit.

    Over a few time units only its two or three highest frequencies vary; the rest are nearly constant."""
    half = dim // 2
    freqs = jnp.exp(-math.log(10000.0) * jnp.arange(half) / max(half - 1, 1))
    angles = t * freqs
    return jnp.concatenate([jnp.sin(angles), jnp.cos(angles)])


OCTAVE_PERIODS = (16.0, 1.0)  # the longest and shortest period of :func:`octave_embedding`, in time units


def octave_embedding(t: Float[Array, ""], dim: int) -> Float[Array, " dim"]:
    """NeRF-style encoding of a scalar time: sin / cos(2^e pi t) for dim/2 exponents e evenly spaced so that the
    periods run from 16 time units (longer than any [t_I, t_E], so the code is unique) down to 1 (the scale of a
    time-lapse's fastest change), every frequency moving over the process."""
    half = dim // 2
    longest, shortest = OCTAVE_PERIODS
    exponents = jnp.linspace(math.log2(2.0 / longest), math.log2(2.0 / shortest), half)
    angles = t * math.pi * 2.0**exponents
    return jnp.concatenate([jnp.sin(angles), jnp.cos(angles)])


TIME_ENCODINGS = {"transformer": sinusoidal_embedding, "octaves": octave_embedding}
