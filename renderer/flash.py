"""Flash rendering of svBRDF maps (docs/method.md): pixel = f(wi, wo) cos_i I / d^2 for a point light of intensity I
at (x, y, 1), seen from the pinhole at (0, 0, 1), optionally times the camera's vignetting cos^k of the ray's angle;
then tone mapping clip(., 1e-6, 1)^(1/2.2).

``shade`` works on any batch of surface points (a frame, a crop at its true position, shuffled pixels), so one
function serves the centre render, novel flashes, the crop loss and the shuffled-pixel init loss."""

from __future__ import annotations

from typing import NamedTuple, SupportsFloat

import jax
import jax.numpy as jnp
import numpy as np
from jax.typing import ArrayLike
from jaxtyping import Array, Float

from .brdf import cook_torrance
from .geometry import CAMERA, LIGHT_Z, crop_points
from .normals import height_to_normal, shading_frame


class SvbrdfMaps(NamedTuple):
    """The svBRDF maps of one frame (h, w) or a stack of frames (n, h, w), as JAX or numpy arrays: diffuse and
    specular albedo (linear), GGX roughness (alpha_u, alpha_v) and height. The one type for maps from the projection
    to the EXR files and Mitsuba; the normal is not stored but derived from the height (:meth:`normal`)."""

    diffuse: Float[Array | np.ndarray, "*frames h w 3"]
    specular: Float[Array | np.ndarray, "*frames h w 3"]
    roughness: Float[Array | np.ndarray, "*frames h w 2"]
    height: Float[Array | np.ndarray, "*frames h w"]

    def normal(self) -> Float[Array, "*frames h w 3"]:
        return height_to_normal(self.height)

    @property
    def size(self) -> int:
        return int(self.height.shape[-1])

    def frame(self, i: int) -> SvbrdfMaps:
        """The maps of frame ``i`` of a stack."""
        return SvbrdfMaps(*(a[i] for a in self))

    def numpy(self) -> SvbrdfMaps:
        """The same maps as float32 numpy arrays."""
        return SvbrdfMaps(*(np.asarray(a, np.float32) for a in self))


def _unit(v):
    return v / jnp.linalg.norm(v, axis=-1, keepdims=True)


def shade(
    maps: SvbrdfMaps,
    normal: Float[Array, "... 3"],
    points: Float[Array, "... 2"],
    light: Float[Array, " 2"] | tuple[SupportsFloat, SupportsFloat],
    intensity: ArrayLike,
) -> Float[Array, "... 3"]:
    """Linear pixel values of the maps at surface points (x, y, 0) with the given unit normals."""
    p = jnp.concatenate([points, jnp.zeros_like(points[..., :1])], axis=-1)
    to_light = jnp.stack([light[0], light[1], jnp.asarray(LIGHT_Z, points.dtype)]) - p
    d2 = jnp.sum(jnp.square(to_light), axis=-1)
    wi, wo = _unit(to_light), _unit(jnp.asarray(CAMERA, points.dtype) - p)
    t, b = shading_frame(normal)

    def local(v):
        return jnp.stack([jnp.sum(v * t, -1), jnp.sum(v * b, -1), jnp.sum(v * normal, -1)], axis=-1)

    wi_l, wo_l = local(wi), local(wo)
    f = cook_torrance(wi_l, wo_l, maps.diffuse, maps.specular, maps.roughness[..., 0], maps.roughness[..., 1])
    return f * (jnp.maximum(wi_l[..., 2], 0.0) * intensity / d2)[..., None]


def tonemap(x: ArrayLike) -> Array:
    return jnp.power(jnp.clip(x, 1e-6, 1.0), 1.0 / 2.2)


def vignette(points: Float[Array, "... 2"], power: float) -> Float[Array, ...]:
    """The capture camera's fall-off cos^power of the angle between a point's ray and the optical axis (4: a thin
    lens's natural vignetting). It scales what the camera records, not the surface's radiance: 0 (the paper's) is 1
    everywhere."""
    if not power:
        return jnp.ones(points.shape[:-1], points.dtype)
    cos2 = CAMERA[2] ** 2 / (CAMERA[2] ** 2 + jnp.sum(jnp.square(points - jnp.asarray(CAMERA[:2])), axis=-1))
    return jnp.power(cos2, 0.5 * power)


def render(
    maps: SvbrdfMaps,
    points: Float[Array, "h w 2"],
    light: Float[Array, " 2"] | tuple[SupportsFloat, SupportsFloat],
    intensity: ArrayLike,
    flat: bool = False,
    vignetting: float = 0.0,
) -> Float[Array, "h w 3"]:
    """Tone-mapped flash render of (h, w) maps at the given pixel centres; ``flat`` ignores the height;
    ``vignetting``: the camera's fall-off power (:func:`vignette`)."""
    n = jnp.zeros_like(maps.diffuse).at[..., 2].set(1.0) if flat else maps.normal()
    linear = shade(maps, n, points, jnp.asarray(light, points.dtype), intensity)
    return tonemap(linear * vignette(points, vignetting)[..., None])


def _bilinear(a: Float[Array | np.ndarray, "s s *c"], factor: int) -> Float[Array, "ss ss *c"]:
    """``a`` interpolated at factor x factor points per texel (half-texel centres, edges held)."""
    shape = (a.shape[0] * factor, a.shape[1] * factor, *a.shape[2:])
    return jax.image.resize(a, shape, "linear", antialias=False)


def render_footprint(
    maps: SvbrdfMaps,
    full: int,
    row: Array | int,
    col: Array | int,
    light: Float[Array, " 2"] | tuple[SupportsFloat, SupportsFloat],
    intensity: ArrayLike,
    factor: int = 1,
    vignetting: float = 0.0,
) -> Float[Array, "s s 3"]:
    """Tone-mapped flash render of (s, s) maps seen as the window at (row, col) of a full x full frame, each pixel
    the mean linear value of factor x factor samples over its footprint: what a camera pixel integrates. The maps
    and the normals (not the height, whose bilinear interpolation is faceted) are interpolated bilinearly, as
    Mitsuba's bilinear textures are under many samples per pixel. ``factor`` 1 is :func:`render` at the pixel
    centres."""
    s = maps.size
    if factor == 1:
        return render(maps, crop_points(full, s, row, col), light, intensity, vignetting=vignetting)
    fine = SvbrdfMaps(*(_bilinear(a, factor) for a in maps))
    normal = _unit(_bilinear(maps.normal(), factor))
    points = crop_points(full * factor, s * factor, row * factor, col * factor)
    linear = shade(fine, normal, points, jnp.asarray(light, points.dtype), intensity)
    linear = linear * vignette(points, vignetting)[..., None]
    return tonemap(linear.reshape(s, factor, s, factor, 3).mean(axis=(1, 3)))
