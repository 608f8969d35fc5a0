"""`ndae view`: the folder it writes, its errors, and the page in a real headless Chromium (WebGL2 on SwiftShader):
pixels against renderer/, map views against the exported PNGs, time, tiling seams, a clear error for damaged
files, and a clean console."""

from __future__ import annotations

import json
import os
import re
import shutil
import signal
import subprocess
import sys
import urllib.request
from pathlib import Path

import jax.numpy as jnp
import numpy as np
import pytest
from PIL import Image

from ndae import renderer
from ndae.export.exr import frame_name, read_frame, read_manifest, write_frame, write_manifest
from ndae.pipeline.cli import main
from ndae.viewer import browser
from ndae.viewer.build import CHANNELS_PER_PIXEL, blob_name

WHY_NO_BROWSER = browser.unavailable()
needs_browser = pytest.mark.skipif(WHY_NO_BROWSER is not None, reason=f"BROWSER TESTS SKIPPED: {WHY_NO_BROWSER}")
LIGHTS = [(0.0, 0.0), (0.0, 0.6), (0.5, -0.5)]
SIGINT_DEFAULT = "import signal; signal.signal(signal.SIGINT, signal.default_int_handler)"


def designed_maps(size: int, t: float) -> renderer.SvbrdfMaps:
    """Strongly anisotropic, bumpy, periodic maps (a wrong roughness axis, normal sign or border rule shows)."""
    yy, xx = np.mgrid[0:size, 0:size].astype(np.float32) / size
    height = 1.5 * np.sin(2 * np.pi * (2 * xx + yy)) + 0.8 * np.cos(2 * np.pi * 3 * yy)
    diffuse = np.stack([0.25 + 0.3 * t + 0.1 * np.sin(2 * np.pi * xx), 0.2 + 0.0 * xx, 0.15 + 0.1 * yy], -1)
    specular = np.full((size, size, 3), 0.35, np.float32)
    roughness = np.stack([np.full_like(xx, 0.06), np.full_like(xx, 0.45 - 0.2 * t)], -1)
    return renderer.SvbrdfMaps(diffuse, specular, roughness, height).numpy()


def write_export(folder: Path, frames: list[renderer.SvbrdfMaps], intensity: float = 1.3) -> Path:
    folder.mkdir(parents=True)
    entries = []
    for i, m in enumerate(frames):
        write_frame(folder / frame_name(i), m)
        entries.append({"file": frame_name(i), "time": float(i), "height_range": [0.0, 1.0]})
    write_manifest(folder, {"size": frames[0].size, "frames": entries, "light_intensity": intensity})
    return folder


def reference(maps: renderer.SvbrdfMaps, light, intensity: float) -> np.ndarray:
    """renderer/'s render of the maps, quantised to 8 bits as the canvas is."""
    m = renderer.SvbrdfMaps(*(jnp.asarray(a) for a in maps))
    img = np.asarray(renderer.render(m, renderer.frame_points(maps.size), jnp.asarray(light), intensity))
    return np.round(np.clip(img, 0, 1) * 255) / 255


def relative_error(a: np.ndarray, ref: np.ndarray) -> np.ndarray:
    """Per channel |a - ref| / max(ref, 0.05): relative, with a floor where 8-bit steps alone exceed 2%."""
    return np.abs(a - ref) / np.maximum(ref, 0.05)


def parity(page, export: Path, frames) -> tuple[float, float]:
    """Worst (mean, 99th percentile) relative error of the page's renders against renderer/ over frames x LIGHTS."""
    manifest = read_manifest(export)
    worst = (0.0, 0.0)
    for i in frames:
        maps = read_frame(export / manifest["frames"][i]["file"])
        for light in LIGHTS:
            page.render(frame=i, light=list(light), map="render", tiles=1, exposure=0)
            err = relative_error(page.pixels(), reference(maps, light, manifest["light_intensity"]))
            worst = (max(worst[0], float(err.mean())), max(worst[1], float(np.percentile(err, 99))))
    return worst


@pytest.fixture(scope="module")
def run_export(svbrdf_run, tmp_path_factory):
    """A small run's export at 64^2 (2 frames, with 8-bit PNG maps) and its viewer folder."""
    root = tmp_path_factory.mktemp("view")
    assert (
        main(["export", str(svbrdf_run), "--out", str(root / "export"), "--size", "64", "--frames", "2", "--png", "8"])
        == 0
    )
    assert main(["view", str(root / "export"), "--out", str(root / "view")]) == 0
    return root / "export", root / "view"


@pytest.fixture(scope="module")
def designed(tmp_path_factory):
    root = tmp_path_factory.mktemp("designed")
    export = write_export(root / "export", [designed_maps(64, 0.0), designed_maps(64, 1.0)])
    assert main(["view", str(export), "--out", str(root / "view")]) == 0
    return export, root / "view"


@pytest.fixture(scope="module")
def chromium():
    if WHY_NO_BROWSER:
        pytest.skip(f"BROWSER TESTS SKIPPED: {WHY_NO_BROWSER}")
    with browser.session() as open_folder:
        yield open_folder


def test_view_folder_layout_and_blob(run_export):
    export, view = run_export
    manifest = read_manifest(export)
    v = json.loads((view / "view.json").read_text())
    assert v["format"] == "ndae-view" and v["kind"] == "svbrdf" and v["size"] == 64
    assert [f["file"] for f in v["frames"]] == [blob_name(0), blob_name(1)]
    assert v["light_intensity"] == manifest["light_intensity"]
    assert sorted(p.name for p in view.iterdir()) == ["index.html", "maps", "ndae-output.json", "view.js", "view.json"]
    # the blob is the EXR's maps in float16, planar by texture
    maps = read_frame(export / manifest["frames"][1]["file"])
    blob = np.frombuffer((view / blob_name(1)).read_bytes(), "<f2").astype(np.float32)
    assert blob.size == 64 * 64 * CHANNELS_PER_PIXEL
    a = blob[: 64 * 64 * 4].reshape(64, 64, 4)
    b = blob[64 * 64 * 4 : 64 * 64 * 8].reshape(64, 64, 4)
    c = blob[64 * 64 * 8 :].reshape(64, 64)
    np.testing.assert_allclose(a[..., :3], maps.diffuse, atol=1e-3)
    np.testing.assert_allclose(a[..., 3], maps.height, rtol=1e-3, atol=1e-4)
    np.testing.assert_allclose(b[..., :3], maps.specular, atol=1e-3)
    np.testing.assert_allclose(np.stack([b[..., 3], c], -1), maps.roughness, rtol=1e-3)
    # nothing in the page is fetched from outside the folder
    page = (view / "index.html").read_text() + (view / "view.js").read_text()
    assert not re.search(r"https?://", page)


def test_view_errors_are_one_line(run_export, tmp_path, capsys):
    export, _ = run_export
    (tmp_path / "random").mkdir()
    (tmp_path / "random" / "notes.txt").write_text("mine")
    damaged = tmp_path / "damaged"
    shutil.copytree(export, damaged)
    (damaged / frame_name(1)).write_bytes((damaged / frame_name(1)).read_bytes()[:200])
    missing = tmp_path / "missing"
    shutil.copytree(export, missing)
    (missing / frame_name(0)).unlink()
    cases = {
        "random": ("neither an ndae export folder", []),
        "damaged": ("unreadable or truncated EXR", []),
        "missing": ("missing EXR frame", []),
        "size": ("holds 64x64 maps", ["--size", "32"]),
    }
    for name, (expected, extra) in cases.items():
        source = export if name == "size" else tmp_path / name
        out = tmp_path / f"out_{name}"
        assert main(["view", str(source), "--out", str(out), *extra]) == 2
        err = capsys.readouterr().err
        assert expected in err and err.count("\n") == 1, (name, err)
        assert not out.exists()  # nothing written
    assert (tmp_path / "random" / "notes.txt").read_text() == "mine"
    with pytest.raises(SystemExit):
        main(["view", str(export), "--port", "70000"])
    assert "port number" in capsys.readouterr().err


def test_rgb_run_gets_a_frame_player(trained_run, tmp_path):
    run, _ = trained_run
    assert main(["view", str(run), "--out", str(tmp_path / "v"), "--frames", "3", "--size", "16"]) == 0
    assert main(["sample", str(run), "--out", str(tmp_path / "s"), "--frames", "3", "--size", "16"]) == 0
    v = json.loads((tmp_path / "v" / "view.json").read_text())
    assert v["kind"] == "rgb" and len(v["frames"]) == 3 and v["size"] == 16
    for i in range(3):  # the same frames as `ndae sample` with the same seed, size and frame count
        ours = np.asarray(Image.open(tmp_path / "v" / "frames" / f"frame_{i:04d}.png"))
        theirs = np.asarray(Image.open(tmp_path / "s" / "frames" / f"frame_{i:04d}.png"))
        np.testing.assert_array_equal(ours, theirs)


def test_serve_binds_loopback_and_stops_on_ctrl_c(designed):
    _, view = designed
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    proc = subprocess.Popen(
        # Ctrl-C's handler set explicitly: a suite run in the background (`cmd &`) inherits an ignored SIGINT
        [
            sys.executable,
            "-c",
            f"{SIGINT_DEFAULT}; from ndae.pipeline.cli import main; "
            f"raise SystemExit(main(['view', {str(view)!r}, '--serve']))",
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=env,
        cwd=Path(__file__).resolve().parents[1],
    )
    try:
        line = proc.stdout.readline()
        url = re.search(r"http://127\.0\.0\.1:(\d+)/index\.html", line)
        assert url, line
        with urllib.request.urlopen(url.group(0), timeout=10) as r:
            assert b"ndae view" in r.read()
        with urllib.request.urlopen(url.group(0).replace("index.html", "view.json"), timeout=10) as r:
            assert json.loads(r.read())["format"] == "ndae-view"
        proc.send_signal(signal.SIGINT)
        assert proc.wait(timeout=20) == 0
        assert "stopped" in proc.stderr.read()
    finally:
        proc.kill()


@needs_browser
def test_browser_matches_renderer_and_a_perturbed_shader_fails(chromium, run_export, designed, tmp_path):
    for export, view in (run_export, designed):
        page = chromium(view)
        mean, p99 = parity(page, export, frames=(0, 1))
        assert mean < 0.02 and p99 < 0.10, (export, mean, p99)
        assert page.problems() == []
    # the same check catches a wrong shader: swap the roughness axes, or flip the normal's y
    export, view = designed
    source = (view / "view.js").read_text()
    perturbations = {
        "uv swapped": ("vec2(b.a, texelFetch(uC, texelOf(rc), 0).r)", "vec2(texelFetch(uC, texelOf(rc), 0).r, b.a)"),
        "normal y flipped": ("return normalize(vec3(-dhdx, -dhdy, 1.0));", "return normalize(vec3(-dhdx, dhdy, 1.0));"),
    }
    for name, (old, new) in perturbations.items():
        assert source.count(old) == 1, name
        bad = tmp_path / name.replace(" ", "_")
        shutil.copytree(view, bad)
        (bad / "view.js").write_text(source.replace(old, new))
        mean, p99 = parity(chromium(bad), export, frames=(0, 1))
        assert mean >= 0.02 or p99 >= 0.10, (name, mean, p99)


@needs_browser
def test_map_views_show_the_exported_maps(chromium, run_export):
    export, view = run_export
    page = chromium(view)
    png = export / "png"
    for i in (0, 1):
        for shown, name in [
            ("diffuse", "diffuse"),
            ("specular", "specular"),
            ("roughness-u", "roughness_u"),
            ("roughness-v", "roughness_v"),
            ("normal", "normal"),
            ("height", "height"),
        ]:
            page.render(frame=i, map=shown, tiles=1)
            ours = np.round(page.pixels() * 255)
            theirs = np.asarray(Image.open(png / f"{name}_{i:04d}.png"), np.float32)
            theirs = np.repeat(theirs[..., None], 3, -1) if theirs.ndim == 2 else theirs
            assert np.abs(ours - theirs).max() <= 2, (i, shown, np.abs(ours - theirs).max())
    assert page.problems() == []


@needs_browser
def test_time_slider_changes_the_image_and_tiling_has_no_seam(chromium, designed):
    _, view = designed
    page = chromium(view)
    first = page.pixels()
    page.page.evaluate(
        "() => { const s = document.getElementById('time'); s.value = '1'; s.dispatchEvent(new Event('input')); }"
    )
    page.page.wait_for_function("() => window.ndaeView.state().shown === 1")
    last = page.pixels()
    assert np.abs(last - first).mean() > 0.02  # the diffuse albedo and v roughness change between the frames
    assert page.page.locator("#time-label").inner_text().startswith("t = 1.000")
    # 2 x 2 tiling: the tiled normal map is the height's circular central differences everywhere, the border too
    maps = designed_maps(64, 1.0)
    h = maps.height
    dx = (np.roll(h, -1, 1) - np.roll(h, 1, 1)) * 0.5
    dy = (np.roll(h, 1, 0) - np.roll(h, -1, 0)) * 0.5
    n = np.stack([-dx, -dy, np.ones_like(h)], -1)
    n /= np.linalg.norm(n, axis=-1, keepdims=True)
    page.render(frame=1, map="normal", tiles=2)
    tiled = np.round(page.pixels() * 255)
    assert tiled.shape == (128, 128, 3)
    expected = np.round(np.tile(n * 0.5 + 0.5, (2, 2, 1)) * 255)
    assert np.abs(tiled - expected).max() <= 2
    # the render across a tile border changes no more than between neighbours inside a tile
    page.render(frame=1, map="render", tiles=2)
    img = page.pixels()
    steps = np.abs(np.diff(img, axis=1)).mean(axis=(0, 2))
    assert steps[63] <= 2 * np.median(steps) + 1e-3
    rows = np.abs(np.diff(img, axis=0)).mean(axis=(1, 2))
    assert rows[63] <= 2 * np.median(rows) + 1e-3
    assert page.problems() == []


@needs_browser
def test_damaged_map_file_shows_an_error_in_the_page(chromium, designed, tmp_path):
    _, view = designed
    truncated = tmp_path / "truncated"
    shutil.copytree(view, truncated)
    (truncated / blob_name(1)).write_bytes((truncated / blob_name(1)).read_bytes()[:1000])
    text = chromium(truncated).error_text()
    assert "maps/frame_0001.bin" in text and "truncated" in text and "1000 bytes" in text
    missing = tmp_path / "missing"
    shutil.copytree(view, missing)
    (missing / blob_name(0)).unlink()
    page = chromium(missing, ready=False)
    text = page.error_text()
    assert "maps/frame_0000.bin" in text and "missing" in text and "404" in text


@needs_browser
def test_rgb_player_shows_the_sampled_frames_tiled(chromium, trained_run, tmp_path):
    run, _ = trained_run
    assert main(["view", str(run), "--out", str(tmp_path / "v"), "--frames", "3", "--size", "16"]) == 0
    page = chromium(tmp_path / "v")
    assert page.page.locator("#sphere-view").is_hidden() and page.page.locator("#map").is_hidden()
    for i in (0, 2):
        page.render(frame=i, tiles=2)
        png = np.asarray(Image.open(tmp_path / "v" / "frames" / f"frame_{i:04d}.png"), np.float32)
        np.testing.assert_array_equal(np.round(page.pixels() * 255), np.tile(png, (2, 2, 1)))
    assert page.problems() == []
