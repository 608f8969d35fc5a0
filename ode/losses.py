"""Texture distances between feature-map lists (docs/method.md, "Losses") and the out-of-range penalty."""

from __future__ import annotations

import jax
import jax.numpy as jnp
from jaxtyping import Array, Float, PRNGKeyArray

from .sorting import sort_last


def _flat(f: Float[Array, "h w c"]) -> Float[Array, "n c"]:
    return f.reshape(-1, f.shape[-1])


def _sorted_projections(f: Float[Array, "h w c"], dirs: Float[Array, "c c"]) -> Float[Array, "c n"]:
    """Each direction's projections of the layer's pixels, sorted."""
    return sort_last((_flat(f) @ dirs).T)


def _directions(key: PRNGKeyArray, c: int) -> Float[Array, "c c"]:
    """As many random unit directions as channels."""
    dirs = jax.random.normal(key, (c, c))
    return dirs / jnp.linalg.norm(dirs, axis=0, keepdims=True)


def _sorted_distance(px: Float[Array, "c n"], py: Float[Array, "c m"]) -> Float[Array, ""]:
    """Mean squared difference of sorted projections, the target's resampled (nearest) when counts differ."""
    n, m = px.shape[1], py.shape[1]
    if n != m:
        py = py[:, (jnp.arange(n) * m) // n]
    return jnp.mean(jnp.square(px - py))


def sliced_wasserstein_layer(
    x: Float[Array, "h w c"], y: Float[Array, "hh ww c"], key: PRNGKeyArray
) -> Float[Array, ""]:
    """SWD of one layer: as many random unit directions as channels, sorted projections, nearest resampling of the
    target's sorted values when pixel counts differ, mean squared difference."""
    dirs = _directions(key, x.shape[-1])
    return _sorted_distance(_sorted_projections(x, dirs), _sorted_projections(y, dirs))


def sliced_wasserstein(xs: list[Array], ys: list[Array], key: PRNGKeyArray) -> Float[Array, ""]:
    """Layers weighted equally."""
    keys = jax.random.split(key, len(xs))
    return sum(sliced_wasserstein_layer(x, y, k) for x, y, k in zip(xs, ys, keys)) / len(xs)


QUADRANT_MIN_SIZE = 8  # a layer smaller than this on a side is compared whole


def quadrants(f: Float[Array, "h w c"]) -> list[Float[Array, "h2 w2 c"]]:
    """The layer's four quadrants, or the layer itself where it is smaller than ``QUADRANT_MIN_SIZE``."""
    if min(f.shape[:2]) < QUADRANT_MIN_SIZE:
        return [f]
    h, w = f.shape[0] // 2, f.shape[1] // 2
    return [f[:h, :w], f[:h, w:], f[h:, :w], f[h:, w:]]


def sliced_wasserstein_quadrants(xs: list[Array], ys: list[Array], key: PRNGKeyArray) -> Float[Array, ""]:
    """The mean SWD of each quadrant of each synthesised layer against the target's whole layer (the same directions
    for the four), layers weighted equally. The whole-frame SWD sees only the frame's pooled distribution, so a
    layout whose parts differ (spots crowded into one half, a band across the other) costs it little; here each
    quadrant must have the target's statistics by itself."""
    keys = jax.random.split(key, len(xs))
    total = 0.0
    for x, y, k in zip(xs, ys, keys):
        dirs = _directions(k, x.shape[-1])
        py = _sorted_projections(y, dirs)
        parts = quadrants(x)
        total = total + sum(_sorted_distance(_sorted_projections(p, dirs), py) for p in parts) / len(parts)
    return total / len(xs)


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


LOSSES = {"swd": sliced_wasserstein, "gram": gram_loss, "swd_quadrants": sliced_wasserstein_quadrants}


def forward_differences(x: Float[Array, "h w k"]) -> Float[Array, "h w 2*k"]:
    """Each pixel's circular forward differences along both axes, every channel."""
    return jnp.concatenate([jnp.roll(x, -1, axis=1) - x, jnp.roll(x, -1, axis=0) - x], axis=-1)


def distil(
    z: Float[Array, "h w c"],
    target: Float[Array, "h w k"],
    gradient_weight: float = 0.0,
    key: PRNGKeyArray | None = None,
) -> Float[Array, ""]:
    """Mean squared difference of the state's first k channels (those with a meaning: the image, or the maps and the
    height) from a teacher's state for the same noise and time (ode.distil); the free channels stay the ODE's own.
    ``gradient_weight`` > 0 adds, at that weight, the SWD of the two states' forward differences (``key``: its
    directions): the distribution of their detail wherever it lies. A regression averages what it cannot place
    exactly, and so smooths; this term keeps the teacher's contrast without asking where."""
    shown = z[..., : target.shape[-1]]
    loss = jnp.mean(jnp.square(shown - target))
    if gradient_weight:
        loss = loss + gradient_weight * sliced_wasserstein_layer(
            forward_differences(shown), forward_differences(target), key
        )
    return loss


def range_penalty_l1(x: Array, lo: float = 0.0, hi: float = 1.0) -> Float[Array, ""]:
    """RGB: mean |x - clip(x, lo, hi)|."""
    return jnp.mean(jnp.abs(x - jnp.clip(x, lo, hi)))


def range_penalty_l2(x: Array, lo: float = 1e-6, hi: float = 1.0) -> Float[Array, ""]:
    """svBRDF maps: mean (m - clip(m, lo, hi))^2."""
    return jnp.mean(jnp.square(x - jnp.clip(x, lo, hi)))
