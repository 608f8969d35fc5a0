"""Dynamics transfer (paper supplement): run a trained process on a new picture, without retraining.

Sample as usual up to t_S, replace the picture channels of the state (RGB: the image; svBRDF: the diffuse albedo)
with the target, integrate to t_E. Left as it is, the untouched latent channels would first pull the target back to
the exemplar, so the target is encoded channel-wise: normalised with its own per-channel mean and standard deviation
and de-normalised with those of the picture it replaces; every frame of the result is decoded by the reverse map, so
the process keeps the target's colours (a gold plate rusts as gold). The other svBRDF maps (specular, roughness,
height) and the free channels stay those of the sampled state.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
from jax.typing import ArrayLike
from jaxtyping import Array, Float

from .sample import LoadedRun, sample_latents

STD_FLOOR = 1e-3  # a flat picture (std 0) is encoded as the replaced picture's mean and decoded back to its own


@dataclasses.dataclass(frozen=True)
class Encoding:
    """Per-channel statistics of the target picture and of the picture it replaced at t_S."""

    target_mean: Float[np.ndarray, " 3"]
    target_std: Float[np.ndarray, " 3"]
    state_mean: Float[np.ndarray, " 3"]
    state_std: Float[np.ndarray, " 3"]

    @classmethod
    def between(cls, target: Float[Array, "h w 3"], state: Float[Array, "h w 3"]) -> Encoding:
        # in float64: a flat picture has exactly its own value as mean and a standard deviation of exactly 0
        stats = lambda x: (lambda v: (v.mean((0, 1)), v.std((0, 1))))(np.asarray(x, np.float64))
        return cls(*stats(target), *stats(state))

    def encode(self, x: Float[Array, "... 3"]) -> Float[Array, "... 3"]:
        scale = self.state_std / np.maximum(self.target_std, STD_FLOOR)
        return (x - self.target_mean.astype(np.float32)) * scale.astype(np.float32) + self.state_mean.astype(np.float32)

    def decode(self, y: Float[Array, "... 3"]) -> Float[Array, "... 3"]:
        scale = self.target_std / np.maximum(self.state_std, STD_FLOOR)
        return (y - self.state_mean.astype(np.float32)) * scale.astype(np.float32) + self.target_mean.astype(np.float32)

    def to_dict(self) -> dict[str, list[float]]:
        return {k: [round(float(v), 6) for v in getattr(self, k)] for k in self.__dataclass_fields__}


def transfer_latents(
    loaded: LoadedRun, picture: Float[ArrayLike, "s s 3"], times: np.ndarray, seed: int = 0
) -> tuple[Float[Array, "n s s c"], Encoding, int]:
    """States at ``times`` (all >= t_S) of the run's process started from ``picture`` (in the variant's picture
    space, e.g. ``variant.picture_of(image)``), decoded back to the picture's colours; the encoding; solver steps."""
    cfg, variant = loaded.config, loaded.variant
    if np.any(np.asarray(times) < cfg.t_start):
        raise ValueError(f"transfer starts at t_S = {cfg.t_start}: every time must be at or after it")
    picture = jnp.asarray(picture, jnp.float32)
    found: list[Encoding] = []

    def at_start(z):
        found.append(Encoding.between(picture, variant.picture(z)))
        return variant.with_picture(z, found[0].encode(picture))

    zs, steps = sample_latents(loaded, picture.shape[0], times, seed, at_start=at_start)
    encoding = found[0]
    decoded = jax.vmap(lambda z: variant.with_picture(z, encoding.decode(variant.picture(z))))(zs)
    return decoded, encoding, steps
