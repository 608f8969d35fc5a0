"""Fuzz targets for ndae's readers, shared by the test suite (a small budget) and ``benchmarks/fuzz.py`` (a large one).

Each target draws an input with hypothesis (random bytes, truncations and byte flips of a real file, random JSON
mutations of a real document, generated frame folders) and asserts the reader either returns a valid result or
raises ndae's own error type: never another exception, never a hang past the deadline, never code execution.
"""

from __future__ import annotations

import contextlib
import dataclasses
import io
import json
import pickle
import tempfile
import time
import zipfile
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from PIL import Image

ROOT = Path(__file__).resolve().parents[1]
EXEMPLAR = ROOT / "pipeline" / "data" / "rusting_steel.webp"

# -- mutations shared by the byte and JSON targets --------------------------------------------------------------------

json_scalar = st.one_of(
    st.none(), st.booleans(), st.integers(-(2**40), 2**40), st.floats(allow_nan=True), st.text(max_size=12)
)
json_value = st.recursive(
    json_scalar,
    lambda kids: st.one_of(st.lists(kids, max_size=4), st.dictionaries(st.text(max_size=8), kids, max_size=4)),
    max_leaves=8,
)


@st.composite
def mutated_bytes(draw, original: bytes) -> bytes:
    """A truncation, byte flips, or random bytes."""
    kind = draw(st.sampled_from(["truncate", "flip", "random", "splice"]))
    if kind == "truncate":
        return original[: draw(st.integers(0, max(len(original) - 1, 0)))]
    if kind == "random":
        return draw(st.binary(max_size=2048))
    data = bytearray(original)
    if kind == "flip":
        for _ in range(draw(st.integers(1, 8))):
            i = draw(st.integers(0, len(data) - 1))
            data[i] ^= 1 << draw(st.integers(0, 7))
        return bytes(data)
    i = draw(st.integers(0, len(data)))
    return bytes(data[:i]) + draw(st.binary(max_size=64)) + bytes(data[i:])


def _paths(obj: Any, prefix: tuple = ()) -> list[tuple]:
    out = [prefix]
    if isinstance(obj, dict):
        for k, v in obj.items():
            out += _paths(v, prefix + (k,))
    elif isinstance(obj, list):
        for i, v in enumerate(obj):
            out += _paths(v, prefix + (i,))
    return out


@st.composite
def mutated_json(draw, original: Any) -> str:
    """A real document with 1-3 of: a value replaced by random JSON, a key deleted, a key added; or its text cut or
    with a character changed; NaN/Infinity allowed (Python writes them, JSON forbids them)."""
    doc = json.loads(json.dumps(original))
    if draw(st.integers(0, 4)) == 0:
        text = json.dumps(doc)
        i = draw(st.integers(0, len(text)))
        return text[:i] + (draw(st.text(max_size=3)) if draw(st.booleans()) else "")
    for _ in range(draw(st.integers(1, 3))):
        path = draw(st.sampled_from(_paths(doc)))
        if not path:
            if draw(st.integers(0, 5)) == 0:
                doc = draw(json_value)
            continue
        parent = doc
        for k in path[:-1]:
            parent = parent[k]
        action = draw(st.sampled_from(["replace", "delete", "add"]))
        if action == "replace":
            parent[path[-1]] = draw(json_value)
        elif action == "delete":
            del parent[path[-1]]
        elif isinstance(parent, dict):
            parent[draw(st.text(max_size=6))] = draw(json_value)
        if not isinstance(doc, (dict, list)):
            break
    return json.dumps(doc)


# -- the real documents the mutations start from --------------------------------------------------------------------


def real_config() -> dict:
    from ndae.ode.config import preset

    return {
        **preset("rgb", "quick").to_dict(),
        "exemplar": "/x/steel.webp",
        "ndae_version": "0.1.0",
        "exemplar_times": [0.0, 2.5, 5.0],
        "feature_net": {"features": "random-multiscale-v1"},
    }


def tiny_maps(size: int = 4):
    from ndae.renderer import SvbrdfMaps

    rng = np.random.default_rng(0)
    return SvbrdfMaps(*(rng.random((size, size, k), np.float32) for k in (3, 3, 2)), rng.random((size, size)))


def real_export(folder: Path) -> dict:
    from ndae.export.exr import frame_name, write_frame, write_manifest

    folder.mkdir(parents=True, exist_ok=True)
    for i in range(2):
        write_frame(folder / frame_name(i), tiny_maps())
    manifest = {
        "size": 4,
        "t_start": 0.0,
        "t_end": 10.0,
        "light_intensity": 2.0,
        "seed": 0,
        "frames": [{"file": frame_name(i), "time": float(i)} for i in range(2)],
    }
    write_manifest(folder, manifest)
    return json.loads((folder / "manifest.json").read_text())


def real_checkpoint() -> tuple[bytes, Any]:
    """A tiny RGB run's checkpoint bytes and the structure they are read into."""

    from ndae.ode.checkpoint import save_checkpoint
    from ndae.ode.config import PhaseConfig, preset
    from ndae.ode.features import random_multiscale
    from ndae.ode.projection import make_variant
    from ndae.ode.train import make_optimizer, state_template
    from ndae.ode.unet import UNetConfig

    cfg = dataclasses.replace(
        preset("rgb", "quick"),
        teacher_phases=(),
        size=8,
        unet=UNetConfig(channels=4, widths=(4, 8), attention=False),
        phases=(PhaseConfig("global", 2, 1),),
    )
    like = state_template(make_variant(cfg, random_multiscale(0)), cfg, make_optimizer(cfg.lr))
    with tempfile.TemporaryDirectory() as d:
        p = Path(d) / "checkpoint.ndae"
        save_checkpoint(p, {"iter": 2, "lr": 1e-3, "plateau_best": float("inf"), "plateau_iter": 0, "t0": -1.0}, like)
        return p.read_bytes(), like


TRIPWIRE_CALLS: list = []


def tripwire(*args):
    """A global no allowed pickle may reach: fuzzed pickles name it, and it must never run."""
    TRIPWIRE_CALLS.append(args)


def _pickle_global(module: str, name: str, args: tuple, opcode: str) -> bytes:
    """A pickle that looks up ``module.name`` with the given opcode and calls it with ``args``."""
    item = lambda v: pickle.dumps(v, protocol=2)[2:-1]  # one object's opcodes, without PROTO and STOP
    if opcode == "GLOBAL":
        return b"\x80\x02c" + f"{module}\n{name}\n".encode() + item(args) + b"R."
    if opcode == "STACK_GLOBAL":
        short = lambda t: b"\x8c" + bytes([len(t.encode())]) + t.encode()  # SHORT_BINUNICODE
        return b"\x80\x04" + short(module) + short(name) + b"\x93" + item(args) + b"R."
    return b"\x80\x02(" + b"".join(item(a) for a in args) + f"i{module}\n{name}\n".encode() + b"."  # INST


# -- the targets -----------------------------------------------------------------------------------------------------


@dataclasses.dataclass
class Fixtures:
    workdir: Path
    config: dict
    manifest_dir: Path
    manifest: dict
    checkpoint: bytes
    like: Any
    exr: bytes
    exemplar: bytes
    torch_zip: bytes


def make_fixtures(workdir: Path) -> Fixtures:
    import sys

    sys.path.insert(0, str(Path(__file__).parent))
    from torch_format import write_zip

    workdir.mkdir(parents=True, exist_ok=True)
    manifest = real_export(workdir / "export")
    ckpt, like = real_checkpoint()
    write_zip(workdir / "w.pth", {"a": np.arange(6, dtype=np.float32).reshape(2, 3), "b": np.ones(3, np.float32)})
    return Fixtures(
        workdir,
        real_config(),
        workdir / "export",
        manifest,
        ckpt,
        like,
        (workdir / "export" / "frame_0000.exr").read_bytes(),
        EXEMPLAR.read_bytes(),
        (workdir / "w.pth").read_bytes(),
    )


def _fresh(fx: Fixtures) -> Path:
    return Path(tempfile.mkdtemp(dir=fx.workdir))


@st.composite
def frame_folder(draw) -> list[tuple[str, Any]]:
    """Files of an exemplar folder: images of random modes, sizes and bit depths, maybe timestamps, maybe junk."""
    n = draw(st.integers(0, 4))
    w, h = draw(st.integers(1, 12)), draw(st.integers(1, 12))
    files = []
    for i in range(n):
        mode = draw(st.sampled_from(["L", "LA", "RGB", "RGBA", "P", "I;16", "I", "F", "1"]))
        ww, hh = (w, h) if draw(st.integers(0, 5)) else (draw(st.integers(1, 12)), draw(st.integers(1, 12)))
        seed = draw(st.integers(0, 2**16))
        files.append((f"f{i:02d}.{draw(st.sampled_from(['png', 'png', 'jpg', 'tif']))}", (mode, ww, hh, seed)))
    if draw(st.booleans()):
        stamps = draw(
            st.lists(
                st.one_of(st.floats(allow_nan=True, allow_infinity=True), st.integers(-5, 5), st.text(max_size=5)),
                max_size=6,
            )
        )
        files.append(("timestamps.txt", "\n".join(map(str, stamps))))
    if draw(st.integers(0, 4)) == 0:
        files.append(("notes.bin", draw(st.binary(max_size=32))))
    return files


def _write_image(path: Path, mode: str, w: int, h: int, seed: int) -> None:
    rng = np.random.default_rng(seed)
    if mode in ("I;16", "I"):
        img = Image.fromarray(rng.integers(0, 65535, (h, w)).astype(np.uint16 if mode == "I;16" else np.int32))
    elif mode == "F":
        img = Image.fromarray(rng.standard_normal((h, w)).astype(np.float32))
    else:
        img = Image.fromarray(rng.integers(0, 255, (h, w, 4)).astype(np.uint8), "RGBA").convert(mode)
    for target in (path, path.with_suffix(".tif")):  # a mode this format cannot hold: TIFF holds them all
        try:
            img.save(target)
            return
        except (OSError, KeyError, ValueError):
            target.unlink(missing_ok=True)


def target_exemplar(fx: Fixtures) -> Callable:
    from ndae.ode.exemplar import ExemplarError, load_exemplar

    @st.composite
    def case(draw):
        kind = draw(st.sampled_from(["file", "file", "folder"]))
        if kind == "file":
            suffix = draw(st.sampled_from([".webp", ".gif", ".png", ".jpg", ".mp4", ".exr", ".tif"]))
            return suffix, draw(mutated_bytes(fx.exemplar))
        return "folder", draw(frame_folder())

    def check(c) -> None:
        where = _fresh(fx)
        if c[0] == "folder":
            path = where / "frames"
            path.mkdir()
            for name, spec in c[1]:
                if isinstance(spec, tuple):
                    _write_image(path / name, *spec)
                else:
                    (path / name).write_bytes(spec if isinstance(spec, bytes) else spec.encode())
        else:
            path = where / f"exemplar{c[0]}"
            path.write_bytes(c[1])
        try:
            with contextlib.redirect_stderr(io.StringIO()):  # the small-frames warning, expected for most cases
                ex = load_exemplar(path, 8, 6, 0.0, 1.0)
        except ExemplarError as e:
            assert "\n" not in str(e) and str(e)
            return
        assert ex.frames.shape[1:] == (8, 8, 3) and 2 <= len(ex.frames) <= 6
        assert np.all(np.isfinite(ex.frames)) and ex.frames.min() >= 0 and ex.frames.max() <= 1
        assert np.all(np.diff(ex.times) > 0) and np.all(np.isfinite(ex.times))

    return case(), check


def target_config(fx: Fixtures) -> Callable:
    from ndae.ode.checkpoint import RunError, load_config

    def check(text: str) -> None:
        run = _fresh(fx)
        (run / "config.json").write_text(text)
        try:
            cfg, _ = load_config(run)
        except RunError as e:
            assert "\n" not in str(e)
            return
        assert cfg.size > 0 and cfg.iters > 0 and cfg.t_warmup < cfg.t_start < cfg.t_end
        json.dumps(cfg.to_dict(), allow_nan=False)  # what is loaded can be written back as valid JSON

    return mutated_json(fx.config), check


def target_manifest(fx: Fixtures) -> Callable:
    import shutil

    from ndae.export.exr import ExportError, read_manifest

    def check(text: str) -> None:
        folder = _fresh(fx)
        for p in fx.manifest_dir.glob("*.exr"):
            shutil.copy(p, folder / p.name)
        (folder / "manifest.json").write_text(text)
        try:
            m = read_manifest(folder)
        except ExportError as e:
            assert "\n" not in str(e)
            return
        assert m["frames"] and all((folder / f["file"]).is_file() for f in m["frames"]) and m["size"] > 0

    return mutated_json(fx.manifest), check


def target_checkpoint(fx: Fixtures) -> Callable:
    from ndae.ode.checkpoint import RunError, load_checkpoint

    def check(data: bytes) -> None:
        p = _fresh(fx) / "checkpoint.ndae"
        p.write_bytes(data)
        try:
            header, _ = load_checkpoint(p, fx.like)
        except RunError as e:
            assert "\n" not in str(e)
            return
        assert isinstance(header["iter"], int) and header["iter"] >= 0

    return mutated_bytes(fx.checkpoint), check


def target_exr(fx: Fixtures) -> Callable:
    from ndae.export.exr import ExportError, read_frame

    def check(data: bytes) -> None:
        p = _fresh(fx) / "frame_0000.exr"
        p.write_bytes(data)
        try:
            maps = read_frame(p)
        except ExportError as e:
            assert "\n" not in str(e)
            return
        assert maps.diffuse.ndim == 3 and maps.height.ndim == 2

    return mutated_bytes(fx.exr), check


def target_pickle(fx: Fixtures) -> Callable:
    """Damaged real torch files, and crafted pickles whose globals (one of them ``tripwire``) are called through
    GLOBAL, STACK_GLOBAL or INST: only the allowed globals may resolve, and nothing else may run."""
    from ndae.ode.torch_weights import load_state_dict

    names = [
        ("tests.fuzzing", "tripwire"),
        ("fuzzing", "tripwire"),
        ("os", "system"),
        ("builtins", "eval"),
        ("builtins", "getattr"),
        ("subprocess", "Popen"),
        ("collections", "OrderedDict"),
        ("torch._utils", "_rebuild_tensor_v2"),
        ("torch._utils", "_rebuild_parameter"),
        ("torch", "FloatStorage"),
    ]
    crafted = st.tuples(
        st.sampled_from(names),
        st.lists(json_scalar, max_size=4).map(tuple),
        st.sampled_from(["GLOBAL", "STACK_GLOBAL", "INST"]),
    ).map(lambda t: _pickle_global(t[0][0], t[0][1], t[1], t[2]))
    case = st.one_of(mutated_bytes(fx.torch_zip).map(lambda b: ("file", b)), crafted.map(lambda b: ("pickle", b)))

    def check(c) -> None:
        p = _fresh(fx) / "w.pth"
        if c[0] == "pickle":
            with zipfile.ZipFile(p, "w") as zf:
                zf.writestr("archive/data.pkl", c[1])
        else:
            p.write_bytes(c[1])
        try:
            sd = load_state_dict(p)
        except pickle.UnpicklingError as e:
            assert str(e)
        else:
            assert isinstance(sd, dict)
        assert not TRIPWIRE_CALLS, "a fuzzed pickle ran code"

    return case, check


TARGETS: dict[str, Callable[[Fixtures], tuple]] = {
    "exemplar": target_exemplar,
    "config": target_config,
    "manifest": target_manifest,
    "checkpoint": target_checkpoint,
    "exr": target_exr,
    "pickle": target_pickle,
}


def run_target(name: str, fx: Fixtures, examples: int, deadline_ms: int = 5000, seed: int | None = 0) -> dict:
    """Run one target for ``examples`` cases; returns the count tried and the seconds taken. A failing case raises
    (hypothesis shrinks it first and prints it)."""
    strategy, check = TARGETS[name](fx)
    count = [0]

    def counted(c):
        count[0] += 1
        check(c)

    test = settings(
        max_examples=examples,
        deadline=deadline_ms,
        database=None,
        derandomize=seed is not None,
        suppress_health_check=list(HealthCheck),
        print_blob=True,
    )(given(strategy)(counted))
    tic = time.perf_counter()
    test()
    return {"target": name, "cases": count[0], "seconds": round(time.perf_counter() - tic, 2)}
