"""The in-house analytic flash renderer: pure, differentiable JAX; no learning, no I/O (docs/method.md, "The flash
renderer").

- ``geometry``: the capture set-up (50-degree pinhole at z = 1 over the plane z = 0), pixel centres of a frame, of a
  crop at its true position, of shuffled pixels; named flash positions; the rotating light.
- ``normals``: height -> normal, the shading frame.
- ``brdf``: Lambert + Cook-Torrance (anisotropic GGX, separable Smith-GGX, Schlick Fresnel).
- ``flash``: maps + points + light -> pixel values, tone mapping.
- ``description``: the model in words and numbers, for the manifests of exported maps.
"""

from .brdf import ALPHA_MIN, cook_torrance, ggx_ndf, schlick_fresnel, smith_g1
from .description import describe
from .flash import SvbrdfMaps, render, render_footprint, shade, tonemap, vignette
from .geometry import (
    HALF_EXTENT,
    LIGHTS,
    NOVEL_LIGHTS,
    crop_points,
    frame_points,
    parse_light,
    pixel_points,
    rotating_lights,
)
from .normals import height_slopes, height_to_normal, shading_frame

__all__ = [
    "ALPHA_MIN",
    "HALF_EXTENT",
    "LIGHTS",
    "NOVEL_LIGHTS",
    "SvbrdfMaps",
    "cook_torrance",
    "describe",
    "crop_points",
    "frame_points",
    "ggx_ndf",
    "height_slopes",
    "height_to_normal",
    "parse_light",
    "pixel_points",
    "render",
    "render_footprint",
    "rotating_lights",
    "schlick_fresnel",
    "shade",
    "shading_frame",
    "smith_g1",
    "tonemap",
    "vignette",
]
