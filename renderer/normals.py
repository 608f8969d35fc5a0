"""Height -> normal and the shading frame (docs/method.md): central differences with edge padding,
n = normalize(-dh/dx, -dh/dy, 1) with derivatives per pixel and +y pointing up the image (row 0 is +y);
tangent = world x orthogonalised against n, bitangent = n x tangent."""

from __future__ import annotations

import jax.numpy as jnp
from jax.typing import ArrayLike
from jaxtyping import Array, Float

Slope = Float[Array, "*frames h w"]


def height_slopes(height: Float[ArrayLike, "*frames h w"]) -> tuple[Slope, Slope]:
    """(dh/dx, dh/dy) per pixel: what tilts the normals."""
    height = jnp.asarray(height)
    p = jnp.pad(height, [(0, 0)] * (height.ndim - 2) + [(1, 1), (1, 1)], mode="edge")
    dhdx = (p[..., 1:-1, 2:] - p[..., 1:-1, :-2]) * 0.5
    dhdy = (p[..., :-2, 1:-1] - p[..., 2:, 1:-1]) * 0.5  # the row above is +y
    return dhdx, dhdy


def height_to_normal(height: Float[ArrayLike, "*frames h w"]) -> Float[Array, "*frames h w 3"]:
    """Unit normals of height maps (of one frame or a stack of frames)."""
    height = jnp.asarray(height)
    dhdx, dhdy = height_slopes(height)
    n = jnp.stack([-dhdx, -dhdy, jnp.ones_like(height)], axis=-1)
    return n / jnp.linalg.norm(n, axis=-1, keepdims=True)


def shading_frame(n: Float[Array, "... 3"]) -> tuple[Float[Array, "... 3"], Float[Array, "... 3"]]:
    """(tangent, bitangent) of unit normals n: the tangent follows world x (the u roughness axis)."""
    x = jnp.zeros_like(n).at[..., 0].set(1.0)
    t = x - n * n[..., :1]
    t = t / jnp.linalg.norm(t, axis=-1, keepdims=True)
    return t, jnp.cross(n, t)
