"""Flash-capture geometry: a pinhole camera at (0, 0, 1) with a 50-degree field of view looks down at the plane
z = 0, which it sees over [-tan 25deg, tan 25deg]^2; image row 0 is +y. A pixel is shaded at its centre,
x = ((col + 0.5) / W * 2 - 1) tan 25deg, so that a Mitsuba pinhole camera sees the same points. Flash lights are
point lights in the camera plane z = 1, given by their (x, y)."""

from __future__ import annotations

import math

import jax.numpy as jnp
from jaxtyping import Array, Float

FOV_DEG = 50.0
HALF_EXTENT = math.tan(math.radians(FOV_DEG / 2))  # half the side of the plane the camera sees at z = 0
CAMERA = (0.0, 0.0, 1.0)
LIGHT_Z = 1.0

# Flash positions (x, y) in the z = 1 plane: the capture flash next to the lens, and the paper's novel flashes.
LIGHTS: dict[str, tuple[float, float]] = {
    "centre": (0.0, 0.0),
    "top": (0.0, 0.6),
    "left": (-0.5, 0.0),
    "bottom-right": (0.5, -0.5),
}
NOVEL_LIGHTS = ("top", "left", "bottom-right")


def pixel_points(full: int, rows: Array, cols: Array) -> Float[Array, "... 2"]:
    """World (x, y) on z = 0 of the centres of pixels (rows, cols) of a full x full frame (any matching shapes)."""
    x = ((cols + 0.5) / full * 2.0 - 1.0) * HALF_EXTENT
    y = (1.0 - (rows + 0.5) / full * 2.0) * HALF_EXTENT
    return jnp.stack([x, y], axis=-1)


def frame_points(size: int) -> Float[Array, "s s 2"]:
    """Pixel centres of a whole size x size frame."""
    r, c = jnp.meshgrid(jnp.arange(size, dtype=jnp.float32), jnp.arange(size, dtype=jnp.float32), indexing="ij")
    return pixel_points(size, r, c)


def crop_points(full: int, crop: int, row: Array | int, col: Array | int) -> Float[Array, "c c 2"]:
    """Pixel centres of the crop x crop window at (row, col) of a full x full frame: a crop is rendered with the
    light and view directions of its true position (row and col may be traced)."""
    r, c = jnp.meshgrid(jnp.arange(crop, dtype=jnp.float32), jnp.arange(crop, dtype=jnp.float32), indexing="ij")
    return pixel_points(full, r + row, c + col)


def rotating_lights(n: int, radius: float = 0.8 * HALF_EXTENT) -> Float[Array, "n 2"]:
    """n flash positions on a circle in the z = 1 plane (radius 0.8 tan 25deg, docs/method.md), starting at +x."""
    a = jnp.arange(n) * (2 * math.pi / n)
    return jnp.stack([radius * jnp.cos(a), radius * jnp.sin(a)], axis=-1)


def parse_light(spec: str) -> tuple[str, tuple[float, float]]:
    """'top' / 'left' / 'bottom-right' / 'centre' or 'X,Y' -> (folder name, (x, y)); ValueError otherwise."""
    if spec in LIGHTS:
        return spec, LIGHTS[spec]
    try:
        x, y = (float(v) for v in spec.split(","))
        if not (math.isfinite(x) and math.isfinite(y)):
            raise ValueError
    except ValueError:
        raise ValueError(
            f"light '{spec}': use one of {', '.join(LIGHTS)} or X,Y (finite numbers: a position in the z = 1 plane)"
        ) from None
    return f"x{x:+.3f}_y{y:+.3f}", (x, y)
