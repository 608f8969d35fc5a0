"""`ndae export` (EXR + manifest), `ndae relight --renderer mitsuba` and `ndae render`, checked from the files."""

from __future__ import annotations

import json

import numpy as np
import pytest

from ndae.export.exr import CHANNELS, ExportError, read_frame, read_manifest
from ndae.pipeline.cli import main


def _read_exr_independently(path):
    import OpenEXR

    with OpenEXR.File(str(path), separate_channels=True) as f:
        return {k: np.asarray(v.pixels) for k, v in f.channels().items()}


@pytest.fixture(scope="module")
def exported(svbrdf_run, tmp_path_factory):
    out = tmp_path_factory.mktemp("export") / "exr"
    assert (
        main(
            [
                "export",
                str(svbrdf_run),
                "--out",
                str(out),
                "--frames",
                "4",
                "--size",
                "16",
                "--seed",
                "2",
                "--png",
                "16",
            ]
        )
        == 0
    )
    return out


def test_exr_channels_sizes_ranges_and_manifest(exported, svbrdf_run, tmp_path):
    from ndae.ode.sample import load_run, sample_maps

    m = json.loads((exported / "manifest.json").read_text())
    assert m["format_version"] == 1 and m["channels"] == list(CHANNELS) and m["size"] == 16
    assert m["brdf"]["anisotropy"] == "anisotropic" and m["light_intensity"] > 0 and m["camera"]["fov_deg"] == 50.0
    files = sorted(exported.glob("frame_*.exr"))
    assert [f.name for f in files] == [fr["file"] for fr in m["frames"]] and len(files) == 4
    ch = _read_exr_independently(files[-1])
    assert sorted(ch) == sorted(CHANNELS)
    assert all(a.shape == (16, 16) and a.dtype == np.float32 for a in ch.values())
    for c in ("diffuse.R", "specular.B"):
        assert 0.0 <= ch[c].min() and ch[c].max() <= 1.0
    assert ch["roughness.u"].min() >= 1e-3 - 1e-9 and ch["roughness.v"].max() <= 1.0
    n = np.stack([ch["normal.X"], ch["normal.Y"], ch["normal.Z"]], -1)
    np.testing.assert_allclose(np.linalg.norm(n, axis=-1), 1.0, atol=1e-5)
    # the manifest's times are those of `ndae sample` with the same options, and the maps are exactly its maps
    assert (
        main(["sample", str(svbrdf_run), "--out", str(tmp_path / "s"), "--frames", "4", "--size", "16", "--seed", "2"])
        == 0
    )
    times = json.loads((tmp_path / "s" / "sample.json").read_text())["times"]
    assert [fr["time"] for fr in m["frames"]] == pytest.approx(times)
    maps, _ = sample_maps(load_run(svbrdf_run), 16, np.asarray(times, np.float32), seed=2)
    back = read_frame(files[-1])
    for stored, sampled in zip(back, maps.frame(-1)):
        np.testing.assert_array_equal(stored, sampled)
    np.testing.assert_allclose(n, np.asarray(maps.frame(-1).normal()), atol=1e-6)  # the height's normal
    import png

    info = png.Reader(str(exported / "png" / "specular_0003.png")).read()[3]
    assert info["bitdepth"] == 16 and info["planes"] == 3
    assert len(list((exported / "png").glob("*_0000.png"))) == 6


def test_half_export_round_trips_within_half_precision(svbrdf_run, exported, tmp_path):
    out = tmp_path / "half"
    assert (
        main(["export", str(svbrdf_run), "--out", str(out), "--frames", "4", "--size", "16", "--seed", "2", "--half"])
        == 0
    )
    assert _read_exr_independently(out / "frame_0001.exr")["diffuse.G"].dtype == np.float16
    full, half = read_frame(exported / "frame_0001.exr"), read_frame(out / "frame_0001.exr")
    for h, f in zip(half, full):
        np.testing.assert_allclose(h, f, rtol=1e-3, atol=1e-3)
        assert h.dtype == np.float32


def test_export_errors(trained_run, exported, tmp_path, capsys):
    import shutil

    run, _ = trained_run
    assert main(["export", str(run), "--out", str(tmp_path / "x")]) == 2
    assert "svBRDF run" in capsys.readouterr().err
    broken = tmp_path / "broken"
    shutil.copytree(exported, broken)
    data = (broken / "frame_0002.exr").read_bytes()
    (broken / "frame_0002.exr").write_bytes(data[: len(data) // 3])
    with pytest.raises(ExportError, match="frame_0002.exr: unreadable or truncated"):
        read_frame(broken / "frame_0002.exr")
    (broken / "frame_0001.exr").unlink()
    with pytest.raises(ExportError, match="frame_0001.exr: missing EXR frame"):
        read_manifest(broken)
    assert main(["render", str(broken), "--scene", "flash", "--out", str(tmp_path / "r.mp4")]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("ndae: error:") and "frame_0001.exr" in err and "\n" not in err
    m = json.loads((exported / "manifest.json").read_text())
    newer = tmp_path / "newer"
    shutil.copytree(exported, newer)
    (newer / "manifest.json").write_text(json.dumps({**m, "format_version": 99}))
    with pytest.raises(ExportError, match="format version 99 is newer"):
        read_manifest(newer)
    assert main(["render", str(tmp_path), "--out", str(tmp_path / "r.mp4")]) == 2
    assert "neither an ndae export folder" in capsys.readouterr().err


@pytest.mark.parametrize("variant", ["llvm_ad_rgb", "scalar_rgb"])
def test_mitsuba_relight_matches_jax_relight(svbrdf_run, tmp_path, variant):
    from PIL import Image

    from ndae.scenes.variants import pick_variant

    try:
        pick_variant(variant)
    except ValueError as e:
        pytest.skip(str(e))
    common = ["--frames", "2", "--size", "16", "--seed", "1", "--light", "top", "left", "bottom-right", "0.2,0.3"]
    assert main(["relight", str(svbrdf_run), "--out", str(tmp_path / "j")] + common) == 0
    assert (
        main(
            [
                "relight",
                str(svbrdf_run),
                "--out",
                str(tmp_path / "m"),
                "--renderer",
                "mitsuba",
                "--variant",
                variant,
                "--spp",
                "16",
            ]
            + common
        )
        == 0
    )
    info = json.loads((tmp_path / "m" / "relight.json").read_text())
    assert info["variant"] == variant and (tmp_path / "m" / "exr" / "manifest.json").exists()
    for light in ("top", "left", "bottom-right", "x+0.200_y+0.300"):
        for i in range(2):
            a = np.asarray(Image.open(tmp_path / "m" / light / f"frame_{i:04d}.png"), np.float32)
            b = np.asarray(Image.open(tmp_path / "j" / light / f"frame_{i:04d}.png"), np.float32)
            rel = np.abs(a - b) / np.maximum(b, 8.0)
            # pixel-centre (JAX) vs 16 jittered samples over the pixel (Mitsuba): equal up to the pixel footprint,
            # which matters only at the near-mirror pixels of this barely trained run
            assert np.median(rel) < 0.01 and np.quantile(rel, 0.9) < 0.05 and np.mean(rel) < 0.1, (
                light,
                i,
                np.median(rel),
                np.quantile(rel, 0.9),
                np.mean(rel),
            )


def test_render_teaser_and_flash_scenes(exported, tmp_path):
    from ndae.export.media import read_video_frames

    out = tmp_path / "teaser.mp4"
    assert (
        main(
            [
                "render",
                str(exported),
                "--scene",
                "teaser",
                "--out",
                str(out),
                "--res",
                "48x32",
                "--spp",
                "4",
                "--frames",
                "3",
                "--variant",
                "llvm_ad_rgb",
            ]
        )
        == 0
    )
    frames = read_video_frames(out)
    assert frames.shape[0] == 3 and frames.shape[1:3] == (32, 48)
    assert out.with_suffix(".gif").exists() and (tmp_path / "teaser_triptych.png").exists()
    info = json.loads(out.with_suffix(".json").read_text())
    assert info["frames"] == 3 and info["times"][0] < info["times"][-1]
    flash = tmp_path / "flash.mp4"
    assert (
        main(
            [
                "render",
                str(exported),
                "--scene",
                "flash",
                "--out",
                str(flash),
                "--variant",
                "scalar_rgb",
                "--spp",
                "1",
                "--res",
                "8x8",
            ]
        )
        == 0
    )
    assert read_video_frames(flash).shape[0] == 4
    assert main(["render", str(exported), "--scene", "flash", "--out", str(tmp_path / "x.mp4"), "--res", "8x6"]) == 2


def test_a_retimed_runs_manifest_times_are_the_exemplars_clock(svbrdf_run, tmp_path):
    """A retimed run's export lists each frame at its time on the exemplar's clock (what `ndae render` schedules
    by) and at the run's own (``model_time``); a run not retimed writes no ``model_time``."""
    import dataclasses

    from ndae.export.outdir import OutputFolder
    from ndae.ode.sample import load_run, sample_maps
    from ndae.pipeline.svbrdf import write_maps

    loaded = load_run(svbrdf_run)
    cfg = loaded.config
    real = np.linspace(cfg.t_start, cfg.t_end, 5)
    model = real.copy()
    model[1:4] = cfg.t_start + (cfg.t_end - cfg.t_start) * np.array([0.1, 0.2, 0.6])
    retimed = dataclasses.replace(
        loaded, meta={**loaded.meta, "exemplar_clock": real.tolist(), "exemplar_times": model.tolist()}
    )
    times = np.asarray(model[[0, 2, 4]], np.float32)
    maps, _ = sample_maps(retimed, 16, times, seed=0)
    for run, name in ((retimed, "retimed"), (loaded, "own")):
        out = OutputFolder.open(tmp_path / name, "export")
        with out:
            write_maps(run, maps, times, 0, out, png=None, progress=False)
        frames = read_manifest(tmp_path / name)["frames"]
        if run is retimed:
            assert [fr["time"] for fr in frames] == pytest.approx(real[[0, 2, 4]], abs=1e-5)
            assert [fr["model_time"] for fr in frames] == pytest.approx(times, abs=1e-6)
        else:
            assert [fr["time"] for fr in frames] == pytest.approx(times, abs=1e-6)
            assert all("model_time" not in fr for fr in frames)
