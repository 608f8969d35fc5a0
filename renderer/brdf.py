"""The BRDF: Lambert(diffuse) + Cook-Torrance specular with anisotropic GGX D (alpha_u along the tangent, alpha_v
along the bitangent; the roughness maps are used directly as alpha), separable Smith-GGX G = G1(wi) G1(wo) and
Schlick's Fresnel with F0 = specular albedo, evaluated at the half-vector angle. Directions are in the local shading
frame (z = normal). The Mitsuba plugin (scenes/) evaluates exactly these functions."""

from __future__ import annotations

import jax.numpy as jnp
from jax.typing import ArrayLike
from jaxtyping import Array, Float

ALPHA_MIN = 1e-3  # roughness is clamped to [ALPHA_MIN, 1] where it is used (a zero alpha makes D a delta)


def ggx_ndf(h: Float[Array, "... 3"], au: ArrayLike, av: ArrayLike) -> Float[Array, ...]:
    """Anisotropic GGX distribution of unit half-vectors h; integrates to 1 projected on the normal."""
    x, y, z = h[..., 0] / au, h[..., 1] / av, h[..., 2]
    return jnp.where(z > 0, 1.0 / (jnp.pi * au * av * jnp.square(x * x + y * y + z * z)), 0.0)


def smith_g1(v: Float[Array, "... 3"], au: ArrayLike, av: ArrayLike) -> Float[Array, ...]:
    """Smith masking of direction v for anisotropic GGX: 1 / (1 + Lambda), Lambda = (sqrt(1 + a^2 tan^2) - 1) / 2."""
    z2 = jnp.maximum(jnp.square(v[..., 2]), 1e-12)
    a2t2 = (jnp.square(au * v[..., 0]) + jnp.square(av * v[..., 1])) / z2
    return 2.0 / (1.0 + jnp.sqrt(1.0 + a2t2))


def schlick_fresnel(f0: Float[Array, "... 3"], cos_d: Array) -> Float[Array, "... 3"]:
    return f0 + (1.0 - f0) * jnp.power(1.0 - jnp.clip(cos_d, 0.0, 1.0), 5.0)[..., None]


def cook_torrance(
    wi: Float[Array, "... 3"],
    wo: Float[Array, "... 3"],
    diffuse: Float[Array, "... 3"],
    specular: Float[Array, "... 3"],
    au: ArrayLike,
    av: ArrayLike,
) -> Float[Array, "... 3"]:
    """BRDF value f(wi, wo) (without the cosine), zero where either direction is below the surface."""
    au = jnp.clip(au, ALPHA_MIN, 1.0)
    av = jnp.clip(av, ALPHA_MIN, 1.0)
    cos_i, cos_o = wi[..., 2], wo[..., 2]
    above = (cos_i > 0) & (cos_o > 0)
    h = wi + wo
    h = h / jnp.maximum(jnp.linalg.norm(h, axis=-1, keepdims=True), 1e-12)
    d = ggx_ndf(h, au, av)
    g = smith_g1(wi, au, av) * smith_g1(wo, au, av)
    f = schlick_fresnel(specular, jnp.sum(wi * h, axis=-1))
    denom = 4.0 * jnp.maximum(cos_i, 1e-6) * jnp.maximum(cos_o, 1e-6)
    value = diffuse / jnp.pi + f * (d * g / denom)[..., None]
    return jnp.where(above[..., None], value, 0.0)
