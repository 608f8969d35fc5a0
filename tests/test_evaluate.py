"""metrics/, `ndae evaluate`, `ndae synth` and `ndae baseline framewise`."""

from __future__ import annotations

import json

import jax
import numpy as np
import pytest
from conftest import RUSTING_STEEL
from PIL import Image

from ndae.metrics import by_time, non_straightness, realism
from ndae.ode.host import cpu_name
from ndae.pipeline.cli import main


def identity(x):
    return [x]


def test_non_straightness_closed_forms():
    rng = np.random.default_rng(0)
    a, b = rng.uniform(size=(2, 8, 8, 3)).astype(np.float32)
    line = np.stack([a + (b - a) * s for s in np.linspace(0, 1, 7)])
    assert non_straightness(identity, line) == pytest.approx(0.0, abs=1e-3)
    zigzag = np.stack([a if i % 2 else b for i in range(7)])
    assert non_straightness(identity, zigzag) == pytest.approx(np.pi, abs=1e-3)
    walk = rng.normal(size=(200, 8, 8, 3)).astype(np.float32)
    assert non_straightness(identity, walk) == pytest.approx(2 * np.pi / 3, abs=0.1)  # iid frames: steps anti-correlate
    with pytest.raises(ValueError, match="at least 3"):
        non_straightness(identity, line[:2])


def test_by_time_closed_forms():
    assert by_time([1.0, 2.0, 3.0, 4.0, 5.0], parts=2) == [2.0, 4.5]  # consecutive stretches, the first one longer
    assert by_time([0.5, 0.25]) == [0.5, 0.25]  # fewer frames than parts: one part per frame
    assert by_time(np.arange(30.0)) == pytest.approx([3 * k + 1.0 for k in range(10)])
    with pytest.raises(ValueError, match="non-empty list of per-frame scores"):
        by_time([])


def test_realism_is_zero_for_identical_frames():
    rng = np.random.default_rng(1)
    x = rng.uniform(size=(3, 8, 8, 3)).astype(np.float32)
    r = realism(identity, x, x)
    assert r["gram"] == pytest.approx(0.0, abs=1e-9) and r["swd"] == pytest.approx(0.0, abs=1e-9)
    r2 = realism(identity, x, x[::-1].copy() * 0.5)
    assert r2["gram"] > 1e-4 and r2["swd"] > 1e-4 and len(r2["swd_per_frame"]) == 3


def _fake_framewise_run(folder, frames, times):
    from ndae.export.media import write_png_sequence

    write_png_sequence(frames, [folder / "frames" / f"frame_{i:04d}.png" for i in range(len(frames))])
    (folder / "config.json").write_text(
        json.dumps(
            {
                "kind": "framewise",
                "size": frames.shape[1],
                "frames": len(frames),
                "exemplar_times": [float(t) for t in times],
            }
        )
    )


def test_evaluate_penalises_a_sequence_shuffled_in_time(tmp_path, capsys):
    """The exemplar itself as a 'method' (in order) against the same frames shuffled in time: realism to the
    same-time frame and coherence both get worse."""
    from ndae.ode.exemplar import load_exemplar

    ex = load_exemplar(RUSTING_STEEL, 32, 30, 0.0, 1.0)
    order = np.random.default_rng(0).permutation(len(ex.frames))
    _fake_framewise_run(tmp_path / "ordered", ex.frames, ex.times)
    _fake_framewise_run(tmp_path / "shuffled", ex.frames[order], ex.times)
    out = tmp_path / "metrics.json"
    assert (
        main(
            [
                "evaluate",
                str(tmp_path / "ordered"),
                str(tmp_path / "shuffled"),
                "--exemplar",
                str(RUSTING_STEEL),
                "--out",
                str(out),
                "--features",
                "random",
            ]
        )
        == 0
    )
    m = json.loads(out.read_text())
    ordered, shuffled, exemplar = m["rows"]
    assert m["feature_net"]["features"] == "random-multiscale-v1" and m["seed"] == 0
    assert shuffled["gram"] > ordered["gram"] and shuffled["swd"] > ordered["swd"]
    assert shuffled["non_straightness"] > ordered["non_straightness"] + 0.2
    assert ordered["time_order"] >= 0.9 and shuffled["time_order"] < 0.75  # the quality figures (metrics.figures)
    assert ordered["first_frame_passes"] and ordered["colour_path"] < 0.2 and shuffled["colour_path"] > 0.5
    assert m["metrics"]["structure"].startswith("fraction of frames")
    assert exemplar["method"] == "exemplar" and exemplar["non_straightness"] > 0
    # over time: ten parts of three frames each, whose mean is the run's Gram; the ordered frames are the exemplar's
    assert len(shuffled["gram_by_time"]) == 10 and np.mean(shuffled["gram_by_time"]) == pytest.approx(shuffled["gram"])
    assert max(ordered["gram_by_time"]) < 1e-6 < min(shuffled["gram_by_time"])
    table = capsys.readouterr().out
    worst = int(np.argmax(shuffled["gram_by_time"])) + 1
    line = next(x for x in table.splitlines() if x.startswith("Gram over time, shuffled "))
    assert line.startswith("Gram over time, shuffled (10 equal parts of the frames, first to last): ")
    assert line.endswith(f"(highest: part {worst})")
    assert "non-straight." in table and "order" in table and "exemplar" in table and table.count("frame-wise") == 2


def test_synth_layout_and_ground_truth_consistency(tmp_path, capsys):
    from ndae.export.exr import read_frame, read_manifest
    from ndae.scenes.synthetic import INTENSITY, NOVEL, render_jax

    assert main(["synth", "--list"]) == 0
    listed = capsys.readouterr().out
    assert all(n in listed for n in ("rust", "varnish", "patina"))
    out = tmp_path / "rust"
    assert main(["synth", "rust", "--out", str(out), "--size", "16", "--frames", "6"]) == 0
    manifest = read_manifest(out / "maps")
    assert len(manifest["frames"]) == 6 and manifest["size"] == 16
    for i in (0, 5):
        maps = read_frame(out / "maps" / f"frame_{i:04d}.exr")
        png = np.asarray(Image.open(out / "exemplar" / f"frame_{i:04d}.png"), np.float32) / 255
        np.testing.assert_allclose(render_jax(maps, (0.0, 0.0), INTENSITY), png, atol=1 / 255 + 1e-4)
        for light, xy in NOVEL.items():
            png = np.asarray(Image.open(out / "relit" / light / f"frame_{i:04d}.png"), np.float32) / 255
            np.testing.assert_allclose(render_jax(maps, xy, INTENSITY), png, atol=1 / 255 + 1e-4)
    first, last = read_frame(out / "maps" / "frame_0000.exr"), read_frame(out / "maps" / "frame_0005.exr")
    assert last.roughness.mean() > first.roughness.mean() + 0.05  # rust roughens the surface
    assert last.diffuse[..., 2].mean() < first.diffuse[..., 2].mean() - 0.05  # and turns the blue paint brown
    assert main(["synth", "chrome", "--out", str(tmp_path / "x")]) == 2


@pytest.mark.parametrize("name", ["varnish", "patina"])
def test_synthetic_processes_change_the_right_way(name):
    from ndae.scenes.synthetic import material_maps

    a, b = material_maps(name, 32, np.array([0.0, 1.0]))
    assert b.specular.mean() < a.specular.mean() - 0.2  # highlights fade in both
    if name == "varnish":
        assert b.roughness.mean() > a.roughness.mean() + 0.2
    else:
        assert a.roughness[..., 0].mean() < 0.5 * a.roughness[..., 1].mean()  # brushed: anisotropic
        assert abs(b.roughness[..., 0].mean() - b.roughness[..., 1].mean()) < 0.05  # patina: isotropic
        assert b.diffuse[..., 1].mean() > a.diffuse[..., 1].mean() + 0.2  # green


def test_framewise_baseline_and_evaluating_it_with_an_ode_run(trained_run, tmp_path):
    run, gif = trained_run
    base = tmp_path / "framewise"
    assert (
        main(
            [
                "baseline",
                "framewise",
                str(gif),
                "--out",
                str(base),
                "--size",
                "16",
                "--frames",
                "4",
                "--iters",
                "30",
                "--features",
                "random",
            ]
        )
        == 0
    )
    cfg = json.loads((base / "config.json").read_text())
    assert cfg["kind"] == "framewise" and cfg["model"] == "rgb" and cfg["frames"] == 4
    assert len(list((base / "frames").glob("*.png"))) == 4 and not (base / "relit").exists()
    assert cfg["final_losses"][0] < 5.0
    assert cfg["libraries"]["jax"] == jax.__version__ and cfg["device"]["cpu"] == cpu_name()  # traceable numbers
    out = tmp_path / "m.json"
    assert (
        main(["evaluate", str(run), str(base), "--exemplar", str(gif), "--out", str(out), "--features", "random"]) == 0
    )
    rows = json.loads(out.read_text())["rows"]
    assert [r["kind"] for r in rows] == ["rgb", "framewise", "exemplar"]
    assert all(np.isfinite(r["non_straightness"]) for r in rows)


def test_framewise_baseline_takes_the_quick_presets_pca_features(spots_gif, tmp_path):
    """A baseline compared with a quick RGB run optimises the loss the run trained on (features from the exemplar's
    own patches), not the fixed random network the figures measure with."""
    base = tmp_path / "pca"
    args = ["baseline", "framewise", str(spots_gif), "--out", str(base), "--size", "16", "--frames", "2"]
    assert main([*args, "--iters", "5", "--features", "pca"]) == 0
    cfg = json.loads((base / "config.json").read_text())
    assert cfg["feature_net"]["features"] == "exemplar-pca-v1" and cfg["frames"] == 2


def test_svbrdf_framewise_baseline_fits_each_frames_maps_relights_them_and_is_evaluated(tmp_path):
    """The svBRDF frame-wise baseline optimises each frame's maps and flash intensity; its frames are the centre
    renders of the maps it writes, its relit frames their renders under the novel flashes, and `ndae evaluate`
    scores both against the ground truth."""
    from ndae.ode.exemplar import load_exemplar
    from ndae.renderer import SvbrdfMaps, render_footprint
    from ndae.renderer.geometry import LIGHTS, NOVEL_LIGHTS

    gt = tmp_path / "gt"
    assert main(["synth", "patina", "--out", str(gt), "--size", "16", "--frames", "3"]) == 0
    base = tmp_path / "fw"
    args = ["baseline", "framewise", str(gt / "exemplar"), "--kind", "svbrdf", "--out", str(base), "--size", "16"]
    assert main([*args, "--iters", "60", "--features", "random"]) == 0
    cfg = json.loads((base / "config.json").read_text())
    assert cfg["model"] == "svbrdf" and cfg["brdf"] == "anisotropic" and cfg["frames"] == 3
    maps = np.load(base / "maps.npz")
    assert {k: maps[k].shape for k in maps.files} == {
        "diffuse": (3, 16, 16, 3),
        "specular": (3, 16, 16, 3),
        "roughness": (3, 16, 16, 2),
        "height": (3, 16, 16),
    }
    ex = load_exemplar(gt / "exemplar", 16, 3, 0.0, 1.0).frames
    frames = np.stack([np.asarray(Image.open(p), np.float32) / 255 for p in sorted((base / "frames").glob("*.png"))])
    # each frame is fitted to its own exemplar frame: its mean colour is nearer to that frame's than to the others'
    means, ex_means = frames.mean(axis=(1, 2)), ex.mean(axis=(1, 2))
    dist = np.abs(means[:, None] - ex_means[None]).sum(-1)
    assert (dist.argmin(axis=1) == [0, 1, 2]).all() and dist.diagonal().max() < 0.05
    for light, folder in [("centre", base / "frames")] + [(n, base / "relit" / n) for n in NOVEL_LIGHTS]:
        i = 2
        m = SvbrdfMaps(
            *(jax.numpy.asarray(maps[k][i], np.float32) for k in ("diffuse", "specular", "roughness", "height"))
        )
        render = np.asarray(render_footprint(m, 16, 0, 0, LIGHTS[light], cfg["light_intensities"][i]))
        png = np.asarray(Image.open(folder / f"frame_{i:04d}.png"), np.float32) / 255
        assert np.abs(render - png).max() < 4 / 255, light  # float16 maps, 8-bit frames
    out = tmp_path / "m.json"
    args = ["evaluate", str(base), "--exemplar", str(gt / "exemplar"), "--relit-gt", str(gt / "relit")]
    assert main([*args, "--out", str(out), "--features", "random"]) == 0
    row = json.loads(out.read_text())["rows"][0]
    assert row["kind"] == "framewise" and row["method"] == "frame-wise svBRDF (per-frame maps)" and "variant" not in row
    assert set(row["novel_per_light"]) == set(NOVEL_LIGHTS) and row["gram_novel"] > 0 and np.isfinite(row["swd_novel"])


def test_framewise_progress_keeps_an_svbrdf_frames_state_and_intensity_and_clears_stale_temporaries(tmp_path):
    """The resume data of a baseline whose parameters are (state, log-intensity): what one writer saves, a resuming
    one reads back exactly, dropping what a kill mid-write left of its own files and nothing else."""
    import jax.numpy as jnp

    from ndae.export.outdir import OutputFolder
    from ndae.ode.framewise import _Progress

    settings = {"kind": "svbrdf", "frames": 3}
    init = (jnp.zeros((4, 4, 10)), jnp.float32(0.0))
    frames = [(jax.random.normal(jax.random.PRNGKey(i), (4, 4, 10)), jnp.float32(0.1 * i)) for i in range(2)]
    with OutputFolder.open(tmp_path / "fw", "baseline") as out:
        saving = _Progress(out, settings, init, resume=False)
        for i, x in enumerate(frames):
            saving.save(i, x, 0.5 + i, 1.0 + i)
    (tmp_path / "fw" / "progress" / "frame_0002.npz.4242.tmp").write_bytes(b"half")
    (tmp_path / "fw" / "progress" / "notes.txt.4242.tmp").write_text("not ours")
    with OutputFolder.open(tmp_path / "fw", "baseline") as out:
        done = _Progress(out, settings, init, resume=True).done()
    assert [(d[1], d[2]) for d in done] == [(0.5, 1.0), (1.5, 2.0)]
    for (state, li), (want_state, want_li) in zip((d[0] for d in done), frames):
        assert np.array_equal(state, want_state) and float(li) == float(want_li)
    assert sorted(p.name for p in (tmp_path / "fw" / "progress").glob("*.tmp")) == ["notes.txt.4242.tmp"]


def test_evaluate_svbrdf_with_relit_ground_truth(svbrdf_run, tmp_path):
    gt = tmp_path / "gt"
    assert main(["synth", "patina", "--out", str(gt), "--size", "16", "--frames", "5"]) == 0
    out = tmp_path / "m.json"
    args = ["evaluate", str(svbrdf_run), "--exemplar", str(gt / "exemplar"), "--relit-gt", str(gt / "relit")]
    args += ["--out", str(out), "--features", "random"]
    assert main(args) == 0
    row = json.loads(out.read_text())["rows"][0]
    assert row["kind"] == "svbrdf" and set(row["novel_per_light"]) == {"top", "left", "bottom-right"}
    assert np.isfinite(row["gram_novel"]) and row["swd_novel"] > 0
    import shutil

    shutil.rmtree(gt / "relit" / "left")
    assert main(args) == 2
