"""Write a viewer folder: the page (static/), ``view.json`` and the frames.

svBRDF maps travel as one little-endian float16 blob per frame (``maps/frame_NNNN.bin``), planar by texture:
``TEXTURES`` lists the channels of each (an RGBA16F, an RGBA16F and an R16F texture in the page). Half floats keep
the shading within 0.05% of float32 (albedo and roughness in [0, 1] to 11 bits; the height's differences, which set
the normals, to far below what moves a pixel), are what WebGL2 uploads without conversion, and cost 18 bytes per
texel: 1.2 MB per 256^2 frame, 118 MB for 100 frames. RGB frames are the sampled 8-bit PNGs.
"""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
from jaxtyping import Float

from ndae import renderer
from ndae.export.exr import ExportError
from ndae.renderer import SvbrdfMaps

FORMAT = "ndae-view"
FORMAT_VERSION = 1
MANIFEST = "view.json"
STATIC = Path(__file__).parent / "static"
ASSETS = ("index.html", "view.js")
TEXTURES: tuple[tuple[str, ...], ...] = (
    ("diffuse.R", "diffuse.G", "diffuse.B", "height.Y"),
    ("specular.R", "specular.G", "specular.B", "roughness.u"),
    ("roughness.v",),
)
CHANNELS_PER_PIXEL = sum(len(t) for t in TEXTURES)


def blob_name(i: int) -> str:
    return f"maps/frame_{i:04d}.bin"


def map_blob(maps: SvbrdfMaps) -> bytes:
    """One frame's maps as the float16 blob the page uploads."""
    plane = {
        **{f"diffuse.{c}": maps.diffuse[..., k] for k, c in enumerate("RGB")},
        **{f"specular.{c}": maps.specular[..., k] for k, c in enumerate("RGB")},
        **{f"roughness.{c}": maps.roughness[..., k] for k, c in enumerate("uv")},
        "height.Y": maps.height,
    }
    parts = [np.stack([plane[c] for c in channels], axis=-1).astype("<f2") for channels in TEXTURES]
    if not all(np.isfinite(p).all() for p in parts):
        raise ValueError("maps do not fit float16 (a value beyond 65504 or not finite)")
    return b"".join(p.tobytes() for p in parts)


def _copy_assets(out) -> None:
    for name in ASSETS:
        shutil.copyfile(STATIC / name, out.path(name))


def _camera() -> dict:
    g = renderer.geometry
    return {"fov_deg": g.FOV_DEG, "half_extent": g.HALF_EXTENT, "position": list(g.CAMERA), "light_z": g.LIGHT_Z}


def build_svbrdf(export: Path, manifest: dict, out, title: str, frames: int | None = None) -> dict:
    """The viewer of an export folder (``manifest`` read and checked by ``export.exr.read_manifest``), written into
    the output folder ``out``; ``frames`` picks that many frames evenly (default: all)."""
    from ndae.export.exr import read_frame
    from ndae.ode.checkpoint import write_json

    listed = manifest["frames"]
    picks = _picks(len(listed), frames)
    sources = [Path(export) / listed[i]["file"] for i in picks]

    def blob_of(src: Path) -> tuple[bytes, np.ndarray]:
        maps = read_frame(src)
        s = manifest["size"]
        if maps.height.shape != (s, s):
            raise ExportError(f"{src}: {maps.height.shape[1]}x{maps.height.shape[0]} maps, the manifest says {s}")
        try:
            return map_blob(maps), maps.height
        except ValueError as e:
            raise ExportError(f"{src}: {e}") from None

    for src in sources:  # every frame is checked before the first is written: a damaged export writes nothing
        blob_of(src)
    entries = []
    for k, (i, src) in enumerate(zip(picks, sources)):
        blob, h = blob_of(src)
        out.path(blob_name(k)).write_bytes(blob)
        entries.append(
            {"file": blob_name(k), "time": listed[i]["time"], "height_range": [float(h.min()), float(h.max())]}
        )
    view = {
        "format": FORMAT,
        "format_version": FORMAT_VERSION,
        "kind": "svbrdf",
        "title": title,
        "size": manifest["size"],
        "frames": entries,
        "light_intensity": manifest["light_intensity"],
        "brdf": manifest.get("brdf"),
        "camera": _camera(),
        "lights": {k: list(v) for k, v in renderer.LIGHTS.items()},
        "textures": [list(t) for t in TEXTURES],
        "channels_per_pixel": CHANNELS_PER_PIXEL,
        "pixel_type": "float16, little-endian, planar by texture, rows from the top",
        "tonemap": "clip(x * 2^exposure, 1e-6, 1) ** (1 / 2.2)",
    }
    _copy_assets(out)
    write_json(out.path(MANIFEST), view)
    return view


def build_rgb(images: Float[np.ndarray, "n s s 3"], times: np.ndarray, out, title: str) -> dict:
    """The frame player of an RGB sample: ``frames/frame_NNNN.png`` and the page."""
    from ndae.export.media import write_png_sequence
    from ndae.ode.checkpoint import write_json

    paths = write_png_sequence(images, out.sequence("frames", len(images)))
    view = {
        "format": FORMAT,
        "format_version": FORMAT_VERSION,
        "kind": "rgb",
        "title": title,
        "size": int(images.shape[1]),
        "frames": [
            {"file": p.relative_to(out.root).as_posix(), "time": round(float(t), 6)} for p, t in zip(paths, times)
        ],
    }
    _copy_assets(out)
    write_json(out.path(MANIFEST), view)
    return view


def _picks(n: int, frames: int | None) -> np.ndarray:
    if frames is None or frames >= n:
        return np.arange(n)
    return np.unique(np.linspace(0, n - 1, frames).round().astype(int))


def read_view(folder: str | Path) -> dict:
    """A viewer folder's ``view.json``, checked (format, version) enough to serve it."""
    from ndae.ode.checkpoint import loads_strict

    path = Path(folder) / MANIFEST
    try:
        view = loads_strict(path.read_text())
    except (OSError, UnicodeDecodeError, ValueError) as e:
        raise ExportError(f"{path}: unreadable viewer manifest ({str(e).splitlines()[0]})") from None
    if not isinstance(view, dict) or view.get("format") != FORMAT:
        raise ExportError(f"{path}: not an ndae viewer manifest")
    if not isinstance(view.get("format_version"), int) or view["format_version"] > FORMAT_VERSION:
        raise ExportError(f"{path}: viewer format version {view.get('format_version')!r} is not one this ndae reads")
    if not isinstance(view.get("frames"), list) or not isinstance(view.get("size"), int):
        raise ExportError(f"{path}: no frame list or size")
    return view
