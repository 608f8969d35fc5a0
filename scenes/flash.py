"""The flat flash-lit sample in Mitsuba 3: the capture set-up of renderer/geometry.py as a scene.

A 50-degree pinhole at (0, 0, 1) looking at the plane z = 0, which it sees over [-tan 25deg, tan 25deg]^2 (a
``rectangle`` scaled to that extent, texture +u = world +x, +v = world +y), a point light at (x, y, 1) with the
learned intensity, the ``ndae`` BSDF with the maps as bitmap textures, and the ``direct`` integrator. Mitsuba's
bitmap row 0 is texture v = 0 (the bottom), ndae's row 0 is the top, so maps are flipped vertically on the way in.
"""

from __future__ import annotations

from typing import SupportsFloat

import numpy as np

from ndae import renderer
from ndae.renderer import SvbrdfMaps
from ndae.renderer.geometry import FOV_DEG, HALF_EXTENT

Light = tuple[SupportsFloat, SupportsFloat]  # a flash position (x, y) in the z = 1 plane


def texture(array: np.ndarray, filter_type: str = "nearest") -> dict:
    """A raw (linear, no sRGB decoding) repeating bitmap texture of an (S, S) or (S, S, 3) ndae map."""
    import mitsuba as mi

    a = np.ascontiguousarray(np.flipud(np.asarray(array, np.float32)))  # (S, S, 1) and (S, S) alike
    return {"type": "bitmap", "bitmap": mi.Bitmap(a), "raw": True, "filter_type": filter_type, "wrap_mode": "repeat"}


def plugin_textures(maps: SvbrdfMaps) -> dict[str, np.ndarray]:
    """One frame's maps as the ``ndae`` plugin's textures: diffuse, specular, alpha_u, alpha_v (S, S, 1), normal."""
    return {
        "diffuse": np.asarray(maps.diffuse, np.float32),
        "specular": np.asarray(maps.specular, np.float32),
        "alpha_u": np.asarray(maps.roughness[..., 0:1], np.float32),
        "alpha_v": np.asarray(maps.roughness[..., 1:2], np.float32),
        "normal": np.asarray(maps.normal(), np.float32),
    }


def ndae_bsdf(maps: SvbrdfMaps, filter_type: str = "nearest", uv_scale: float = 1.0) -> dict:
    """The ``ndae`` BSDF dict for one frame's maps."""
    import mitsuba as mi

    tex = {name: texture(a, filter_type) for name, a in plugin_textures(maps).items()}
    if uv_scale != 1.0:
        for t in tex.values():
            t["to_uv"] = mi.ScalarTransform4f().scale([uv_scale, uv_scale, 1.0])
    return {"type": "ndae", **tex}


def camera(res: int, spp: int) -> dict:
    """The capture camera. ``spp=0`` takes one sample exactly at each pixel centre (a stratified sampler without
    jitter), which is what renderer/ evaluates: a deterministic render for exact comparisons."""
    import mitsuba as mi

    sampler = (
        {"type": "stratified", "sample_count": 1, "jitter": False}
        if spp == 0
        else {"type": "independent", "sample_count": spp}
    )
    return {
        "type": "perspective",
        "fov": FOV_DEG,
        "fov_axis": "x",
        "to_world": mi.ScalarTransform4f().look_at(origin=[0, 0, 1], target=[0, 0, 0], up=[0, 1, 0]),
        "film": {"type": "hdrfilm", "width": res, "height": res, "rfilter": {"type": "box"}, "pixel_format": "rgb"},
        "sampler": sampler,
    }


def flash_scene(
    maps: SvbrdfMaps,
    light: Light,
    intensity: float,
    res: int | None = None,
    spp: int = 16,
) -> dict:
    """The flat sample under a flash at (x, y, 1); ``res`` defaults to the map size (one texel per pixel)."""
    import mitsuba as mi

    res = res or maps.size
    return {
        "type": "scene",
        "integrator": {"type": "direct"},
        "sensor": camera(res, spp),
        "sample": {
            "type": "rectangle",
            "to_world": mi.ScalarTransform4f().scale([HALF_EXTENT, HALF_EXTENT, 1.0]),
            "bsdf": ndae_bsdf(maps),
        },
        "flash": {
            "type": "point",
            "position": [float(light[0]), float(light[1]), 1.0],
            "intensity": {"type": "uniform", "value": float(intensity)},
        },
    }


def render_flash(maps, light, intensity, res=None, spp=16, seed=0) -> np.ndarray:
    """Linear RGB (res, res, 3) of the flat sample, rendered by Mitsuba in the current variant."""
    import mitsuba as mi

    from .bsdf import register

    register()
    scene = mi.load_dict(flash_scene(maps, light, intensity, res, spp))
    return np.asarray(mi.render(scene, seed=seed), np.float32)[..., :3]


def tonemap(x: np.ndarray) -> np.ndarray:
    """renderer/'s tone map, for Mitsuba's linear output (numpy in, numpy out)."""
    return np.asarray(renderer.tonemap(x))


def blank_maps(size: int, diffuse: float = 0.0) -> SvbrdfMaps:
    """Placeholder maps of the right shapes (flat), to build a scene whose textures :func:`set_textures` then
    replaces."""
    return SvbrdfMaps(
        np.full((size, size, 3), diffuse, np.float32),
        np.zeros((size, size, 3), np.float32),
        np.full((size, size, 2), 0.5, np.float32),
        np.zeros((size, size), np.float32),
    )


def set_textures(params, prefix: str, maps: SvbrdfMaps) -> None:
    """Write one frame's maps into the ``ndae`` BSDF's textures at ``prefix`` of a traversed scene (rows flipped:
    Mitsuba's v runs up); the caller calls ``params.update()``."""
    import mitsuba as mi

    for name, a in plugin_textures(maps).items():
        params[f"{prefix}{name}.data"] = mi.TensorXf(np.ascontiguousarray(np.flipud(a)))


class FlashSequence:
    """One Mitsuba scene of the flat sample reused for every frame and light: textures and the light position are
    updated in place (rebuilding the scene costs ~0.15 s per frame in llvm_ad_rgb, an update ~0.005 s)."""

    def __init__(self, size: int, intensity: float, res: int | None = None, spp: int = 16):
        import mitsuba as mi

        from .bsdf import register

        register()
        self.size = size
        self.scene = mi.load_dict(flash_scene(blank_maps(size), (0.0, 0.0), intensity, res, spp))
        self.params = mi.traverse(self.scene)

    def render(self, maps: SvbrdfMaps, light: Light, seed: int = 0) -> np.ndarray:
        """Linear RGB of one frame's maps under a flash at (x, y, 1)."""
        import mitsuba as mi

        if maps.size != self.size:
            raise ValueError(f"maps of size {maps.size} given to a {self.size}^2 flash scene")
        set_textures(self.params, "sample.bsdf.", maps)
        self.params["flash.position"] = mi.ScalarPoint3f(float(light[0]), float(light[1]), 1.0)
        self.params.update()
        return np.asarray(mi.render(self.scene, seed=seed), np.float32)[..., :3]
