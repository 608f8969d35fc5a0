"""Texture distances between feature-map lists (docs/method.md, "Losses") and the out-of-range penalty."""

from __future__ import annotations

import jax
import jax.numpy as jnp
from jaxtyping import Array, Float, PRNGKeyArray

from .sorting import sort_last


def _flat(f: Float[Array, "h w c"]) -> Float[Array, "n c"]:
    return f.reshape(-1, f.shape[-1])


def sliced_wasserstein_layer(
    x: Float[Array, "h w c"], y: Float[Array, "hh ww c"], key: PRNGKeyArray
) -> Float[Array, ""]:
    """SWD of one layer: as many random unit directions as channels, sorted projections, nearest resampling of the
    target's sorted values when pixel counts differ, mean squared difference."""
    fx, fy = _flat(x), _flat(y)
    c = fx.shape[-1]
    dirs = jax.random.normal(key, (c, c))
    dirs = dirs / jnp.linalg.norm(dirs, axis=0, keepdims=True)
    px = sort_last((fx @ dirs).T)  # (c, n): each direction's projections sorted
    py = sort_last((fy @ dirs).T)
    n, m = px.shape[1], py.shape[1]
    if n != m:
        py = py[:, (jnp.arange(n) * m) // n]
    return jnp.mean(jnp.square(px - py))


def sliced_wasserstein(xs: list[Array], ys: list[Array], key: PRNGKeyArray) -> Float[Array, ""]:
    """Layers weighted equally."""
    keys = jax.random.split(key, len(xs))
    return sum(sliced_wasserstein_layer(x, y, k) for x, y, k in zip(xs, ys, keys)) / len(xs)


def gram(f: Float[Array, "h w c"]) -> Float[Array, "c c"]:
    fl = _flat(f)
    return fl.T @ fl / fl.shape[0]


def gram_loss(xs: list[Array], ys: list[Array], key: PRNGKeyArray | None = None) -> Float[Array, ""]:
    """Mean squared difference of Gram matrices (normalised by pixel count), layers weighted equally."""
    del key
    return sum(jnp.mean(jnp.square(gram(x) - gram(y))) for x, y in zip(xs, ys)) / len(xs)


def mean_colour(x: Float[Array, "h w 3"], y: Float[Array, "hh ww 3"]) -> Float[Array, ""]:
    """Squared distance of the mean colours: the one statistic a texture distance over many feature layers lets
    drift (a flash render a few percent darker than its crop costs little next to the structure layers)."""
    return jnp.sum(jnp.square(x.mean(axis=(0, 1)) - y.mean(axis=(0, 1))))


def palette(x: Float[Array, "h w 3"], y: Float[Array, "hh ww 3"], key: PRNGKeyArray) -> Float[Array, ""]:
    """SWD of the pixels' colours alone: the joint colour distribution, which the texture distance weighs as one
    layer of many (a render can hold colours its crop has nowhere, e.g. tinted glints, at little cost there)."""
    return sliced_wasserstein_layer(x, y, key)


def highlight(x: Float[Array, "h w 3"], y: Float[Array, "hh ww 3"]) -> Float[Array, ""]:
    """Mean squared excess of each pixel's brightness (the mean of its channels) over the target's brightest: a
    render's glints brighter than anything in its photograph (a few percent of the pixels, little weight in a
    distribution distance, but in a quarter to a half of its 5x5 patches). Brightness, not each channel, so that
    the term holds back no colour."""
    return jnp.mean(jnp.square(jnp.maximum(x.mean(axis=-1) - y.mean(axis=-1).max(), 0.0)))


LOSSES = {"swd": sliced_wasserstein, "gram": gram_loss}


def distil(z: Float[Array, "h w c"], target: Float[Array, "h w k"]) -> Float[Array, ""]:
    """Mean squared difference of the state's first k channels (those with a meaning: the image, or the maps and the
    height) from a teacher's state for the same noise and time (ode.distil); the free channels stay the ODE's own."""
    return jnp.mean(jnp.square(z[..., : target.shape[-1]] - target))


def range_penalty_l1(x: Array, lo: float = 0.0, hi: float = 1.0) -> Float[Array, ""]:
    """RGB: mean |x - clip(x, lo, hi)|."""
    return jnp.mean(jnp.abs(x - jnp.clip(x, lo, hi)))


def range_penalty_l2(x: Array, lo: float = 1e-6, hi: float = 1.0) -> Float[Array, ""]:
    """svBRDF maps: mean (m - clip(m, lo, hi))^2."""
    return jnp.mean(jnp.square(x - jnp.clip(x, lo, hi)))
