"""svBRDF EXR sequences: one multi-channel EXR per frame plus a JSON manifest, written and read with OpenEXR.

Channels (float32, or half with ``half=True``): ``diffuse.R/G/B``, ``specular.R/G/B`` (linear albedo, [0, 1]),
``roughness.u/v`` (GGX alpha along texture +u / +v, [1e-3, 1]), ``height.Y`` (raw, in pixel units: the normal is
n = normalize(-dh/dx, -dh/dy, 1) with per-pixel central differences), ``normal.X/Y/Z`` (unit, tangent space:
+X = texture +u = image right, +Y = image up, +Z = out of the surface; written for other tools, computed from the
height: ndae itself always derives the normal from the height). Row 0 is the top of the image (+v).

Every failure is an :class:`ExportError` whose message is one line naming the file.
"""

from __future__ import annotations

import contextlib
import os
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from ndae.renderer import SvbrdfMaps

FORMAT = "ndae-svbrdf-exr"
FORMAT_VERSION = 1
MANIFEST = "manifest.json"
MITSUBA_FRAGMENT = "ndae_bsdf.xml"
LAYERS: dict[str, tuple[str, ...]] = {
    "diffuse": ("R", "G", "B"),
    "specular": ("R", "G", "B"),
    "roughness": ("u", "v"),
    "height": ("Y",),
    "normal": ("X", "Y", "Z"),
}
CHANNELS = tuple(f"{layer}.{c}" for layer, cs in LAYERS.items() for c in cs)


class ExportError(ValueError):
    """A bad export folder or file; the message is one line that names it."""


def frame_name(i: int) -> str:
    return f"frame_{i:04d}.exr"


def write_frame(path: str | Path, maps: SvbrdfMaps, half: bool = False) -> Path:
    """Write one frame's maps ((S, S) ones) as a ZIP-compressed scanline EXR with the ``LAYERS`` channels (the
    normal layer derived from the height, for tools that read normal maps)."""
    import OpenEXR

    dtype = np.float16 if half else np.float32
    layers = {**maps._asdict(), "normal": maps.normal()}
    channels = {}
    for layer, names in LAYERS.items():
        a = np.asarray(layers[layer], np.float32)
        a = a[..., None] if a.ndim == 2 else a
        if a.shape[-1] != len(names):
            raise ValueError(f"{layer}: expected {len(names)} channels, got shape {a.shape}")
        for k, c in enumerate(names):
            channels[f"{layer}.{c}"] = np.ascontiguousarray(a[..., k].astype(dtype))
    path = Path(path)
    tmp = path.with_name(f"{path.name}.{os.getpid()}.tmp")
    try:
        with OpenEXR.File({"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage}, channels) as f:
            f.write(str(tmp))
        tmp.replace(path)  # a reader never sees half a file
    except Exception as e:  # OpenEXR raises a bare RuntimeError for an unwritable folder or a full disk
        tmp.unlink(missing_ok=True)
        raise ExportError(
            f"{path}: cannot write the EXR ({str(e).splitlines()[0] if str(e) else type(e).__name__})"
        ) from None
    return path


def read_frame(path: str | Path) -> SvbrdfMaps:
    """One frame's maps as float32 numpy arrays. The normal layer is not read: ndae's normal is the height's."""
    import OpenEXR

    path = Path(path)
    if not path.is_file():
        raise ExportError(f"{path}: missing EXR frame")
    try:
        with native_output_captured() as said, OpenEXR.File(str(path), separate_channels=True) as f:
            found = {k: np.asarray(v.pixels) for k, v in f.channels().items()}
    except Exception as e:  # OpenEXR raises bare exceptions for truncated or corrupt files
        why = str(e).splitlines()[0] if str(e) else type(e).__name__
        raise ExportError(f"{path}: unreadable or truncated EXR ({why})") from None
    if said:  # the library complained but returned data: a damaged file, not a frame to use
        raise ExportError(f"{path}: unreadable or truncated EXR ({said[0][:120]})")
    missing = [c for c in CHANNELS if c not in found]
    if missing:
        raise ExportError(f"{path}: not an ndae svBRDF frame (missing channels {', '.join(missing[:4])})")
    layer = lambda name: np.stack([found[f"{name}.{c}"].astype(np.float32) for c in LAYERS[name]], axis=-1)
    return SvbrdfMaps(layer("diffuse"), layer("specular"), layer("roughness"), layer("height")[..., 0])


@contextlib.contextmanager
def native_output_captured():
    """Collect what OpenEXR prints (its C++ core on file descriptors 1 and 2, its binding through Python's
    sys.stdout) instead of letting it interleave with ndae's own one-line messages; yields the list of lines,
    filled on exit."""
    import ctypes
    import io
    import sys
    import tempfile

    lines: list[str] = []
    sys.stdout.flush()
    sys.stderr.flush()
    saved, py = [os.dup(1), os.dup(2)], (sys.stdout, sys.stderr)
    with tempfile.TemporaryFile() as sink:
        os.dup2(sink.fileno(), 1)
        os.dup2(sink.fileno(), 2)
        sys.stdout = sys.stderr = captured = io.StringIO()
        try:
            yield lines
        finally:
            ctypes.CDLL(None).fflush(None)  # C stdio buffers (std::cout shares them) go to the sink, not later
            sys.stdout, sys.stderr = py
            os.dup2(saved[0], 1)
            os.dup2(saved[1], 2)
            for fd in saved:
                os.close(fd)
            sink.seek(0)
            text = sink.read().decode(errors="replace") + captured.getvalue()
            lines.extend(l for l in (l.split(": ", 1)[-1].strip() for l in text.splitlines()) if l)


def write_manifest(folder: Path, manifest: dict[str, Any]) -> Path:
    from ndae.ode.checkpoint import write_json

    path = Path(folder) / MANIFEST
    write_json(path, {"format": FORMAT, "format_version": FORMAT_VERSION, **manifest})
    return path


def read_manifest(folder: str | Path) -> dict[str, Any]:
    """The manifest of an export folder, checked: format, version, and that every listed frame file exists."""
    folder = Path(folder)
    path = folder / MANIFEST
    if not path.is_file():
        raise ExportError(f"{path}: missing; not an ndae export folder (make one with `ndae export RUN --out DIR`)")
    from ndae.ode.checkpoint import loads_strict

    try:
        m = loads_strict(path.read_text())
    except (OSError, UnicodeDecodeError, ValueError) as e:
        raise ExportError(f"{path}: unreadable manifest ({str(e).splitlines()[0]})") from None
    if not isinstance(m, dict) or m.get("format") != FORMAT:
        raise ExportError(
            f"{path}: not an ndae svBRDF export manifest (format {m.get('format') if isinstance(m, dict) else None!r})"
        )
    version = m.get("format_version")
    if not isinstance(version, int) or isinstance(version, bool):
        raise ExportError(f"{path}: no valid 'format_version' (found {version!r}); not a manifest ndae wrote")
    if version > FORMAT_VERSION:
        raise ExportError(
            f"{path}: format version {version} is newer than this ndae reads ({FORMAT_VERSION}); upgrade ndae"
        )
    frames = m.get("frames")
    if not isinstance(frames, list) or not frames:
        raise ExportError(f"{path}: 'frames' must be a non-empty list")
    for i, fr in enumerate(frames):
        if not (
            isinstance(fr, dict)
            and isinstance(fr.get("file"), str)
            and fr["file"]
            and isinstance(fr.get("time"), (int, float))
            and not isinstance(fr.get("time"), bool)
        ):
            raise ExportError(f"{path}: frames[{i}] must have a 'file' name and a 'time' number")
        if not (folder / fr["file"]).is_file():
            raise ExportError(f"{folder / fr['file']}: missing EXR frame listed in {MANIFEST}")
    for key in ("size", "light_intensity"):
        v = m.get(key)
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not 0 < v < float("inf"):
            raise ExportError(f"{path}: '{key}' must be a positive number, got {v!r}")
    return m


def write_png_maps(path_of: Callable[[str], Path], index: int, maps: SvbrdfMaps, bits: int = 8) -> list[Path]:
    """PNG map set of one frame for tools that want those: ``{layer}_NNNN.png`` at ``path_of(name)`` (e.g. an
    output folder's claimed paths). Colours are the
    linear values quantised (no gamma: they are BRDF parameters), the normal is stored as n * 0.5 + 0.5,
    the height min-max normalised over the frame (its range is written in the manifest)."""
    from PIL import Image

    top = 255 if bits == 8 else 65535
    h = np.asarray(maps.height)
    layers = {
        "diffuse": maps.diffuse,
        "specular": maps.specular,
        "roughness_u": maps.roughness[..., 0],
        "roughness_v": maps.roughness[..., 1],
        "normal": np.asarray(maps.normal()) * 0.5 + 0.5,
        "height": (h - h.min()) / max(float(h.max() - h.min()), 1e-12),
    }
    paths = []
    for name, a in layers.items():
        q = np.round(np.clip(a, 0.0, 1.0) * top)
        p = path_of(f"{name}_{index:04d}.png")
        if bits == 8:
            Image.fromarray(q.astype(np.uint8)).save(p)
        else:  # Pillow cannot write 16-bit RGB PNGs; pypng can (and grey ones alike)
            import png

            q = q.astype(np.uint16)
            rows = q.reshape(q.shape[0], -1)
            with open(p, "wb") as fh:
                png.Writer(q.shape[1], q.shape[0], bitdepth=16, greyscale=q.ndim == 2).write(fh, rows.tolist())
        paths.append(p)
    return paths


def mitsuba_fragment(folder: Path, frames: int) -> str:
    """A Mitsuba 3 XML fragment with the ``ndae`` BSDF (id ``ndae``) of one frame of the export in ``folder``:
    parameters ``frame`` (0000 ... ) and ``ndae_maps`` (the folder, absolute: Mitsuba resolves an included file's
    relative names against the including scene's folder, not the fragment's)."""
    from xml.sax.saxutils import quoteattr

    return (
        '<scene version="3.0.0">\n'
        f"    <!-- ndae: the learnt material at one of the {frames} exported frames. Include this file in a scene,\n"
        '         give a shape <ref id="ndae"/>, and load with mi.load_file(scene, frame="0042") after\n'
        "         ndae.scenes.bsdf.register() (ndae's BSDF plugin); ndae_maps=... points at a moved export\n"
        "         folder. -->\n"
        f'    <default name="ndae_maps" value={quoteattr(str(Path(folder).resolve()))}/>\n'
        '    <default name="frame" value="0000"/>\n'
        '    <bsdf type="ndae" id="ndae">\n'
        '        <string name="maps" value="$ndae_maps/frame_$frame.exr"/>\n'
        "    </bsdf>\n"
        "</scene>\n"
    )
