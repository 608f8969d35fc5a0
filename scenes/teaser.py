"""A teaser-style 3D scene (as in the paper's Fig. 1): objects made of the learned material, evolving over time, on
a ground plane under soft light, rendered with Mitsuba 3 one frame per time step.

The meshes are parametric surfaces built as ``trimesh.Trimesh`` objects with UVs (seam vertices duplicated, so the
UVs are continuous) and analytic normals, written as PLY by trimesh and read by Mitsuba's ``ply`` plugin. The maps
tile seamlessly, so UVs repeat an integer number of times around each object; one ``ndae`` BSDF is shared by all
objects and its textures are updated in place for every frame.
"""

from __future__ import annotations

import math
import tempfile
from pathlib import Path

import numpy as np

from ndae.renderer import SvbrdfMaps


def parametric_mesh(fn, nu: int, nv: int, repeat: tuple[int, int]):
    """A trimesh.Trimesh of the surface fn(u, v) -> (..., 3) over [0, 1]^2, with UVs (scaled by ``repeat``) and
    normals from the surface's partial derivatives (outward for a right-handed (u, v))."""
    import trimesh

    u, v = np.meshgrid(np.linspace(0, 1, nu + 1), np.linspace(0, 1, nv + 1), indexing="ij")
    p = fn(u, v)
    e = 1e-4
    du = (fn(u + e, v) - fn(u - e, v)) / (2 * e)
    dv = (fn(u, v + e) - fn(u, v - e)) / (2 * e)
    n = np.cross(du, dv)
    n /= np.maximum(np.linalg.norm(n, axis=-1, keepdims=True), 1e-12)
    idx = np.arange((nu + 1) * (nv + 1)).reshape(nu + 1, nv + 1)
    a, b, c, d = idx[:-1, :-1], idx[1:, :-1], idx[1:, 1:], idx[:-1, 1:]
    faces = np.concatenate([np.stack([a, b, c], -1).reshape(-1, 3), np.stack([a, c, d], -1).reshape(-1, 3)])
    uv = np.stack([u.ravel() * repeat[0], v.ravel() * repeat[1]], -1)
    return trimesh.Trimesh(
        p.reshape(-1, 3),
        faces,
        vertex_normals=n.reshape(-1, 3),
        process=False,
        visual=trimesh.visual.TextureVisuals(uv=uv),
    )


def _sphere(centre, r):
    def fn(u, v):
        th, ph = 2 * math.pi * u, math.pi * (1 - v)  # v = 0 at the bottom pole
        return np.stack([r * np.sin(ph) * np.cos(th), r * np.sin(ph) * np.sin(th), r * np.cos(ph)], -1) + centre

    return fn


def _torus(centre, big, small):
    def fn(u, v):
        th, ph = 2 * math.pi * u, 2 * math.pi * v
        ring = big + small * np.cos(ph)
        return np.stack([ring * np.cos(th), ring * np.sin(th), small * np.sin(ph)], -1) + centre

    return fn


def _vase(centre, height):
    def fn(u, v):
        th = 2 * math.pi * u
        r = 0.16 + 0.12 * np.sin(math.pi * (0.15 + 0.9 * v)) ** 2 + 0.04 * np.cos(3 * math.pi * v)
        return np.stack([r * np.cos(th), r * np.sin(th), height * v], -1) + centre

    return fn


def teaser_meshes() -> dict[str, object]:
    """Three objects standing on the plane z = 0: a sphere, a vase and a tilted-up torus (as trimesh meshes)."""
    return {
        "sphere": parametric_mesh(_sphere(np.array([-0.75, 0.1, 0.35]), 0.35), 96, 48, (4, 2)),
        "vase": parametric_mesh(_vase(np.array([0.05, 0.35, 0.0]), 0.8), 96, 48, (4, 3)),
        "torus": parametric_mesh(_torus(np.array([0.75, -0.1, 0.17]), 0.3, 0.17), 128, 48, (6, 2)),
    }


def path_traced_sensor(origin, target, up, fov: float, fov_axis: str, res: tuple[int, int], spp: int) -> dict:
    """A perspective camera with a Gaussian-filtered RGB film and independent sampling (the teaser's and the
    mesh scene's)."""
    import mitsuba as mi

    w, h = res
    return {
        "type": "perspective",
        "fov": fov,
        "fov_axis": fov_axis,
        "to_world": mi.ScalarTransform4f().look_at(origin=origin, target=target, up=up),
        "film": {"type": "hdrfilm", "width": w, "height": h, "rfilter": {"type": "gaussian"}, "pixel_format": "rgb"},
        "sampler": {"type": "independent", "sample_count": spp},
    }


def soft_lights(key_origin, up, key_size: float) -> dict:
    """A large warm area light at ``key_origin`` facing the origin, and a dim bluish sky."""
    import mitsuba as mi

    return {
        "key": {
            "type": "rectangle",
            "to_world": mi.ScalarTransform4f()
            .look_at(origin=key_origin, target=[0, 0, 0], up=up)
            .scale([key_size, key_size, 1.0]),
            "emitter": {"type": "area", "radiance": {"type": "rgb", "value": [6.0, 5.8, 5.5]}},
        },
        "sky": {"type": "constant", "radiance": {"type": "rgb", "value": [0.25, 0.27, 0.30]}},
    }


def teaser_scene(maps: SvbrdfMaps, res: tuple[int, int], spp: int, folder: Path) -> dict:
    """The scene dict: meshes (PLY files written to ``folder``), a ground plane, a large soft area light, a dim
    sky, a camera looking slightly down, the path tracer."""
    import mitsuba as mi

    from .flash import ndae_bsdf

    shapes = {}
    for name, mesh in teaser_meshes().items():
        path = folder / f"{name}.ply"
        mesh.export(path)
        shapes[name] = {"type": "ply", "filename": str(path), "bsdf": {"type": "ref", "id": "material"}}
    return {
        "type": "scene",
        "integrator": {"type": "path", "max_depth": 4},
        "sensor": path_traced_sensor([0.0, -4.2, 1.9], [0.0, 0.0, 0.32], [0, 0, 1], 32, "x", res, spp),
        "material": {**ndae_bsdf(maps, filter_type="bilinear"), "id": "material"},
        **shapes,
        "ground": {
            "type": "rectangle",
            "to_world": mi.ScalarTransform4f().scale([6.0, 6.0, 1.0]),
            "bsdf": {"type": "diffuse", "reflectance": {"type": "rgb", "value": [0.42, 0.40, 0.38]}},
        },
        **soft_lights([-2.0, -2.5, 4.0], [0, 0, 1], 1.6),
    }


class TeaserSequence:
    """The teaser scene built once; ``render(maps)`` updates the shared material's textures and renders."""

    def __init__(self, size: int, res: tuple[int, int], spp: int):
        import mitsuba as mi

        from .bsdf import register
        from .flash import blank_maps

        register()
        self._tmp = tempfile.TemporaryDirectory(prefix="ndae_teaser_")
        self.scene = mi.load_dict(teaser_scene(blank_maps(size, diffuse=0.5), res, spp, Path(self._tmp.name)))
        self.params = mi.traverse(self.scene)
        self.prefix = next(k for k in self.params.keys() if k.endswith("diffuse.data")).rsplit("diffuse.data", 1)[0]

    def render(self, maps: SvbrdfMaps, seed: int = 0) -> np.ndarray:
        import mitsuba as mi

        from .flash import set_textures

        set_textures(self.params, self.prefix, maps)
        self.params.update()
        return np.asarray(mi.render(self.scene, seed=seed), np.float32)[..., :3]


def srgb(x: np.ndarray) -> np.ndarray:
    """Linear -> display sRGB (the teaser is a path-traced image, not a flash photo: standard sRGB encoding)."""
    x = np.clip(x, 0.0, 1.0)
    return np.where(x <= 0.0031308, 12.92 * x, 1.055 * np.power(x, 1 / 2.4) - 0.055)
