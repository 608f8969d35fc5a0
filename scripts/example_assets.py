"""User-style assets to try `ndae render --scene` / `--mesh` with (and that make docs/user_scene.png):

    python scripts/example_assets.py DIR

writes ``DIR/vase.obj`` (a lathed vase with UVs, y up), ``DIR/sky.exr`` (an HDR sky: a blue gradient, a bright
sun, a dark ground) and ``DIR/scene.xml`` (a Mitsuba 3 scene: the vase with a ``roughplastic`` BSDF of id
``vase_material`` on a ground plane, lit by the sky; its own camera and path tracer).
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path

import numpy as np

from ndae.scenes.teaser import parametric_mesh  # noqa: E402

SCENE = """<scene version="3.0.0">
    <integrator type="path"><integer name="max_depth" value="5"/></integrator>
    <sensor type="perspective">
        <float name="fov" value="30"/>
        <transform name="to_world"><lookat origin="0, 1.1, 4.2" target="0, 0.05, 0" up="0, 1, 0"/></transform>
        <film type="hdrfilm"><integer name="width" value="320"/><integer name="height" value="320"/></film>
        <sampler type="independent"><integer name="sample_count" value="64"/></sampler>
    </sensor>
    <emitter type="envmap"><string name="filename" value="sky.exr"/></emitter>
    <bsdf type="roughplastic" id="vase_material"><rgb name="diffuse_reflectance" value="0.6, 0.3, 0.2"/></bsdf>
    <shape type="obj" id="vase">
        <string name="filename" value="vase.obj"/>
        <ref id="vase_material"/>
    </shape>
    <shape type="rectangle" id="ground">
        <transform name="to_world"><rotate x="1" angle="-90"/><scale value="5"/><translate y="-0.62"/></transform>
        <bsdf type="diffuse"><rgb name="reflectance" value="0.35, 0.34, 0.32"/></bsdf>
    </shape>
</scene>
"""


def vase():
    """A lathed vase around +y with UVs repeating 4 x 2 times (the maps tile)."""

    def fn(u, v):
        th = 2 * math.pi * u
        r = 0.28 + 0.22 * np.sin(math.pi * (0.1 + 0.85 * v)) ** 2 - 0.08 * np.sin(2 * math.pi * v)
        return np.stack([r * np.sin(th), 1.2 * v - 0.62, r * np.cos(th)], -1)

    return parametric_mesh(fn, 128, 64, (4, 2))


def sky(width: int = 256) -> np.ndarray:
    """A lat-long HDR sky (row 0 = up): a blue gradient, a sun, a dim ground."""
    h = width // 2
    theta = (np.arange(h) + 0.5) / h * math.pi  # from +y down
    phi = (np.arange(width) + 0.5) / width * 2 * math.pi
    th, ph = np.meshgrid(theta, phi, indexing="ij")
    d = np.stack([np.sin(th) * np.sin(ph), np.cos(th), np.sin(th) * np.cos(ph)], -1)
    up = np.clip(d[..., 1], 0, 1)[..., None]
    img = np.where(
        d[..., 1:2] > 0,
        0.5 * (1 - up) * np.array([0.9, 0.95, 1.0]) + up * np.array([0.25, 0.4, 0.8]),
        np.array([0.12, 0.11, 0.10]),
    )
    sun = np.array([-0.5, 0.6, 0.62])
    sun /= np.linalg.norm(sun)
    img = img + 400.0 * (d @ sun > math.cos(math.radians(3))).astype(np.float32)[..., None] * np.array(
        [1.0, 0.95, 0.85]
    )
    return img.astype(np.float32)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("out")
    a = p.parse_args()
    import mitsuba as mi

    from ndae.scenes.variants import pick_variant

    pick_variant("scalar_rgb")  # with a second Dr.Jit thread where it has one: mi.Bitmap.write needs it for the sky
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    vase().export(out / "vase.obj")
    mi.Bitmap(sky()).write(str(out / "sky.exr"))
    (out / "scene.xml").write_text(SCENE)
    print(f"wrote {out}/vase.obj, sky.exr, scene.xml")


if __name__ == "__main__":
    main()
