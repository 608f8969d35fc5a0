"""Realism and coherence of a frame sequence, in a feature space (VGG-19 or the documented fallback).

- Realism: Gram-matrix distance and sliced Wasserstein distance (ode.losses, the training losses) between each
  synthesised frame and the exemplar frame at the same time, averaged over frames. The SWD directions are drawn
  from a fixed seed so numbers are repeatable.
- Non-straightness: every frame mapped to one feature vector (the concatenation of each layer's flattened
  features, each layer scaled to unit RMS weight so that layers count equally), the trajectory's successive
  differences d_i, and the mean angle (radians) between consecutive differences, arccos(d_i . d_i+1 / |d_i||d_i+1|).
  0 = a straight line at any speed; pi/2 = no correlation between successive steps; it does not depend on how far
  the frames move, only on how their direction changes.
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Float

from ndae.ode.losses import gram_loss, sliced_wasserstein


# module-level and with the network as an argument, so that every call (each run, baseline and light of an
# evaluation) of one network and frame size shares one compilation
@eqx.filter_jit
def _gram_and_swd(features, x: Float[jax.Array, "h w 3"], y: Float[jax.Array, "hh ww 3"], key):
    fx, fy = features(x), features(y)
    return gram_loss(fx, fy), sliced_wasserstein(fx, fy, key)


@eqx.filter_jit
def _feature_vector(features, x: Float[jax.Array, "h w 3"]) -> Float[jax.Array, " d"]:
    return jnp.concatenate([f.reshape(-1) / jnp.sqrt(f.size) for f in features(x)])


def realism(
    features, frames: Float[np.ndarray, "n h w 3"], targets: Float[np.ndarray, "n hh ww 3"], seed: int = 0
) -> dict[str, float | list[float]]:
    """Mean (and per-frame) Gram and SWD between frames[i] and targets[i]."""
    if len(frames) != len(targets):
        raise ValueError(f"{len(frames)} frames but {len(targets)} target frames")

    keys = jax.random.split(jax.random.PRNGKey(seed), len(frames))
    g, s = zip(*(_gram_and_swd(features, jnp.asarray(x), jnp.asarray(y), k) for x, y, k in zip(frames, targets, keys)))
    g, s = np.asarray(g, np.float64), np.asarray(s, np.float64)
    return {"gram": float(g.mean()), "swd": float(s.mean()), "gram_per_frame": g.tolist(), "swd_per_frame": s.tolist()}


def by_time(per_frame: Float[np.ndarray, " n"] | list[float], parts: int = 10) -> list[float]:
    """A per-frame score's means over ``parts`` consecutive stretches of the frames (as equal as the count allows;
    one per frame when there are fewer): where in the process a sequence departs from its exemplar, which a mean
    over all frames hides."""
    v = np.asarray(per_frame, np.float64)
    if v.ndim != 1 or not len(v):
        raise ValueError(f"expected a non-empty list of per-frame scores, got shape {v.shape}")
    return [float(c.mean()) for c in np.array_split(v, min(parts, len(v)))]


def feature_trajectory(features, frames: Float[np.ndarray, "n h w 3"]) -> np.ndarray:
    """(N, D) feature vectors of the frames (layers weighted equally)."""

    return np.stack([np.asarray(_feature_vector(features, jnp.asarray(x)), np.float64) for x in frames])


def non_straightness(features, frames: Float[np.ndarray, "n h w 3"]) -> float:
    """Mean angle (radians) between consecutive displacement vectors of the feature trajectory."""
    if len(frames) < 3:
        raise ValueError(f"non-straightness needs at least 3 frames, got {len(frames)}")
    d = np.diff(feature_trajectory(features, frames), axis=0)
    norms = np.linalg.norm(d, axis=1)
    keep = norms > 1e-12  # a frame identical to the previous one has no direction; skip it
    d = d[keep] / norms[keep, None]
    if len(d) < 2:
        return 0.0
    cos = np.clip(np.sum(d[:-1] * d[1:], axis=1), -1.0, 1.0)
    return float(np.mean(np.arccos(cos)))
