"""Synthetic dynamic materials with ground truth: procedural svBRDF maps defined over time t in [0, 1], tileable
and stationary at any size, rendered as a flash-lit exemplar (centre flash) and as relit sequences under the novel
flashes, with their true maps saved as an ndae export folder (EXR + manifest).

Processes (``MATERIALS``):
- ``rust``: rust spreading over painted metal in growing, merging spots: albedo darkens to rust brown, specular
  falls, roughness and height grow where the rust is.
- ``varnish``: drying varnish on wood: a glossy, sharp highlight (high specular, low roughness) turns matte
  (specular falls, roughness rises), the drying front following a slow noise field.
- ``patina``: brushed copper (anisotropic: alpha_u << alpha_v, a highlight stretched across the brushing) whose
  highlight fades as a blue-green diffuse patina grows in patches and the roughness becomes isotropic and high.

Layout written by :func:`write_dataset` (read by ``ndae train``, ``ndae evaluate --relit-gt`` and ``ndae render``):
``DIR/exemplar/frame_NNNN.png`` (centre flash), ``DIR/relit/{top,left,bottom-right}/frame_NNNN.png``,
``DIR/maps/`` (frame_NNNN.exr + manifest.json, the ``ndae export`` format), ``DIR/synth.json``.
"""

from __future__ import annotations

import json
from collections.abc import Callable

import numpy as np

from ndae.renderer import SvbrdfMaps
from ndae.renderer.geometry import LIGHTS, NOVEL_LIGHTS

NOVEL = {k: LIGHTS[k] for k in NOVEL_LIGHTS}
INTENSITY = 1.5


def tileable_noise(size: int, scale: float, seed: int) -> np.ndarray:
    """Periodic band-limited noise in [0, 1] (white noise low-passed in Fourier space; ``scale`` = feature size as
    a fraction of the tile), so that any size tiles seamlessly and looks the same."""
    rng = np.random.default_rng(seed)
    f = np.fft.fftfreq(size)
    k2 = f[:, None] ** 2 + f[None, :] ** 2
    spectrum = np.fft.fft2(rng.normal(size=(size, size))) * np.exp(-k2 * (np.pi * scale * size) ** 2 / 4)
    n = np.real(np.fft.ifft2(spectrum))
    return (n - n.min()) / max(n.max() - n.min(), 1e-12)


def _smoothstep(x):
    x = np.clip(x, 0.0, 1.0)
    return x * x * (3 - 2 * x)


def rust(size: int, t: float, seed: int = 0) -> SvbrdfMaps:
    spots = tileable_noise(size, 0.12, seed)
    grain = tileable_noise(size, 0.02, seed + 1)
    m = _smoothstep((spots + 0.15 * grain - (0.85 - 0.6 * t)) / 0.08)  # the threshold falls: spots appear, spread
    paint, rusty = np.array([0.22, 0.30, 0.42]), np.array([0.30, 0.11, 0.04]) * (0.8 + 0.4 * grain[..., None])
    diffuse = paint * (1 - m[..., None]) + rusty * m[..., None]
    specular = np.repeat(((1 - m) * 0.35 + m * 0.03)[..., None], 3, axis=-1)
    rough = (1 - m) * 0.12 + m * (0.55 + 0.25 * grain)
    height = m * (1.2 + 1.5 * grain) * (0.3 + 0.7 * t)
    return _pack(diffuse, specular, rough, rough, height)


def varnish(size: int, t: float, seed: int = 0) -> SvbrdfMaps:
    front = tileable_noise(size, 0.25, seed)
    x = np.arange(size) / size
    stripes = 0.5 + 0.5 * np.sin(2 * np.pi * (4 * x[None, :] + 0.6 * tileable_noise(size, 0.08, seed + 2)))
    dry = _smoothstep((t - 0.1 + 0.4 * (front - 0.5)) / 0.45)
    wood = np.array([0.35, 0.20, 0.09]) * (0.75 + 0.25 * stripes[..., None])
    specular = np.repeat((0.7 * (1 - dry) + 0.04 * dry)[..., None], 3, axis=-1)
    rough = 0.04 * (1 - dry) + 0.45 * dry
    return _pack(wood, specular, rough, rough, 0.4 * stripes * (0.5 + 0.5 * dry))


def patina(size: int, t: float, seed: int = 0) -> SvbrdfMaps:
    patches = tileable_noise(size, 0.1, seed)
    streaks = tileable_noise(size, 0.01, seed + 3)
    m = _smoothstep((patches - (0.9 - 0.75 * t)) / 0.1)
    copper_d, green = np.array([0.18, 0.07, 0.03]), np.array([0.22, 0.52, 0.42])
    diffuse = copper_d * (1 - m[..., None]) + green * m[..., None]
    specular = np.array([0.95, 0.62, 0.50]) * (1 - m[..., None]) + 0.03 * m[..., None]
    au = (1 - m) * (0.05 + 0.03 * streaks) + m * 0.7  # brushed: rough across (v), smooth along (u)
    av = (1 - m) * 0.35 + m * 0.7
    return _pack(diffuse, specular, au, av, 0.6 * m * patches)


def _pack(diffuse, specular, au, av, height) -> SvbrdfMaps:
    return SvbrdfMaps(
        np.clip(diffuse, 0, 1).astype(np.float32),
        np.clip(specular, 0, 1).astype(np.float32),
        np.clip(np.stack([au, av], -1), 1e-3, 1).astype(np.float32),
        height.astype(np.float32),
    )


MATERIALS: dict[str, tuple[Callable, str]] = {
    "rust": (rust, "rust spreading over painted metal: albedo darkens, roughness and height grow in spreading spots"),
    "varnish": (varnish, "drying varnish on wood: specular falls and roughness rises as a drying front passes"),
    "patina": (patina, "brushed copper: anisotropic highlights fade as a blue-green diffuse patina grows"),
}


def material_maps(name: str, size: int, times: np.ndarray, seed: int = 0) -> list[SvbrdfMaps]:
    """The true maps of a material at times in [0, 1], one frame each."""
    if name not in MATERIALS:
        raise ValueError(f"unknown synthetic material '{name}' (have: {', '.join(MATERIALS)})")
    return [MATERIALS[name][0](size, float(t), seed) for t in times]


def render_jax(maps: SvbrdfMaps, light, intensity: float) -> np.ndarray:
    """renderer/'s tone-mapped flash render of one frame's maps."""
    import jax.numpy as jnp

    from ndae import renderer

    m = renderer.SvbrdfMaps(*(jnp.asarray(a) for a in maps))
    return np.asarray(renderer.render(m, renderer.frame_points(maps.size), light, intensity))


def write_dataset(
    name: str, out, size: int = 64, frames: int = 50, seed: int = 0, use_mitsuba: bool = True, progress: bool = True
) -> dict:
    """Render and write a synthetic material (layout in the module docstring) into the output folder ``out`` (an
    :class:`export.outdir.OutputFolder`). Renders use Mitsuba (the ``ndae`` plugin, one sample at each pixel centre)
    where available, else renderer/; both agree to ~1e-6 (tests)."""
    from tqdm import tqdm

    from ndae.export.exr import CHANNELS, MANIFEST, frame_name, write_frame, write_manifest
    from ndae.export.media import write_png_sequence
    from ndae.renderer import describe

    from .flash import tonemap

    times = np.linspace(0.0, 1.0, frames)
    maps = material_maps(name, size, times, seed)
    renderer_name = "renderer/ (jax)"
    render = lambda m, light: render_jax(m, light, INTENSITY)
    if use_mitsuba:
        try:
            from .flash import FlashSequence
            from .variants import pick_variant

            variant = pick_variant(quiet=True)
            scene = FlashSequence(size, INTENSITY, spp=0)
            render = lambda m, light: tonemap(scene.render(m, light))
            renderer_name = f"mitsuba {variant} (ndae BSDF, pixel centres)"
        except ValueError:
            pass
    lights = {"centre": LIGHTS["centre"], **NOVEL}
    images = {k: [] for k in lights}
    for m in tqdm(maps, desc=f"synth {name}", unit="frame", disable=not progress, dynamic_ncols=True):
        for k, xy in lights.items():
            images[k].append(render(m, xy))
    write_png_sequence(np.stack(images["centre"]), out.sequence("exemplar", frames))
    for k in NOVEL:
        write_png_sequence(np.stack(images[k]), out.sequence(f"relit/{k}", frames))
    for i, m in enumerate(maps):
        write_frame(out.path(f"maps/{frame_name(i)}"), m)
    write_manifest(
        out.path(f"maps/{MANIFEST}").parent,
        {
            "source": f"synthetic:{name}",
            "seed": seed,
            "size": size,
            "t_start": 0.0,
            "t_end": 1.0,
            "frames": [{"file": frame_name(i), "time": float(t)} for i, t in enumerate(times)],
            "channels": list(CHANNELS),
            "pixel_type": "float32",
            "light_intensity": INTENSITY,
            **describe("anisotropic"),
        },
    )
    info = {
        "name": name,
        "description": MATERIALS[name][1],
        "size": size,
        "frames": frames,
        "seed": seed,
        "light_intensity": INTENSITY,
        "renderer": renderer_name,
        "lights": {k: list(v) for k, v in lights.items()},
        "exemplar": str(out.root / "exemplar"),
        "relit_gt": str(out.root / "relit"),
        "maps": str(out.root / "maps"),
    }
    out.path("synth.json").write_text(json.dumps({"format": "ndae-synth", **info}, indent=2) + "\n")
    return info
