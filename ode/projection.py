"""Projections from the latent state z to appearance, and the losses each variant trains with.

The paper's own abstraction: one ODE, one trainer, one sampler; a variant is only a projection plus its losses.
The trainer calls ``variant.loss(phase, model, z, target, key)``; the sampler calls ``variant.appearance``.
"""

from __future__ import annotations

import equinox as eqx
import jax
from jaxtyping import Array, Float, PRNGKeyArray

from .features import FeatureNet
from .losses import LOSSES, range_penalty_l1
from .unet import UNet, UNetConfig


class Model(eqx.Module):
    """Everything that is trained: the vector field, plus per-variant scalars (e.g. the flash's log-intensity)."""

    field: UNet
    extra: dict

    def __call__(self, t, z):
        return self.field(t, z)


class RGBVariant(eqx.Module):
    """C = 3 + 9 channels; image = first 3 channels mapped from [-1, 1] to [0, 1]; global texture loss."""

    features: FeatureNet
    distance: str = eqx.field(static=True, default="swd")
    penalty_weight: float = eqx.field(static=True, default=100.0)
    kind: str = eqx.field(static=True, default="rgb")
    image_channels: int = eqx.field(static=True, default=3)

    def init_model(self, unet: UNetConfig, key: PRNGKeyArray) -> Model:
        return Model(UNet(unet, key=key), {})

    def ode_size(self, cfg) -> int:
        """The spatial size the ODE is trained at: the exemplar's (svBRDF trains at crop size)."""
        return cfg.size

    def appearance(self, model: Model, z: Float[Array, "h w c"]) -> Float[Array, "h w 3"]:
        return z[..., :3] * 0.5 + 0.5

    def loss(self, phase: str, model: Model, z: Float[Array, "h w c"], target: Float[Array, "s s 3"], key) -> Float[Array, ""]:
        if phase != "global":
            raise ValueError(f"RGB variant has no '{phase}' loss")
        image = self.appearance(model, z)
        d = LOSSES[self.distance](self.features(image), self.features(target), key)
        return d + self.penalty_weight * range_penalty_l1(image)

    def noise(self, key: PRNGKeyArray, size: int, channels: int) -> Float[Array, "s s c"]:
        return jax.random.normal(key, (size, size, channels))


def make_variant(kind: str, features: FeatureNet, distance: str = "swd", penalty_weight: float = 100.0):
    if kind == "rgb":
        return RGBVariant(features, distance=distance, penalty_weight=penalty_weight)
    raise ValueError(f"unknown kind '{kind}' (this version trains: rgb)")

