"""The svBRDF variant: projection, the init and local losses' geometry, training both phases, sample and relight."""

from __future__ import annotations

import dataclasses
import json

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from PIL import Image

from ndae import renderer
from ndae.ode.config import LOSS_WEIGHTS, PhaseConfig, preset, with_brdf
from ndae.ode.features import load_features
from ndae.ode.projection import SVBRDFVariant, make_variant, map_channels
from ndae.ode.unet import UNetConfig
from ndae.pipeline.cli import main


def _latent(size, diffuse, specular, au, av, height=0.0, brdf="anisotropic", free=9):
    """A spatially constant latent holding the given maps (values in [0, 1] stored as 2 v - 1)."""
    v = list(diffuse) + list(specular) + ([au, av] if brdf == "anisotropic" else [au])
    z = [2 * x - 1 for x in v] + [height] + [0.0] * free
    return jnp.broadcast_to(jnp.asarray(z, jnp.float32), (size, size, len(z)))


def _variant(full=16, crop=8, crops=3, brdf="anisotropic"):
    return SVBRDFVariant(load_features("random", quiet=True), full=full, crop=crop, crops=crops, brdf=brdf)


def test_projection_channel_layout_and_ranges():
    v = _variant()
    z = _latent(4, (0.1, 0.2, 0.3), (0.4, 0.5, 0.6), 0.7, 0.2, height=0.25)
    m = v.maps(z)
    np.testing.assert_allclose(m.diffuse[0, 0], [0.1, 0.2, 0.3], atol=1e-6)
    np.testing.assert_allclose(m.specular[0, 0], [0.4, 0.5, 0.6], atol=1e-6)
    np.testing.assert_allclose(m.roughness[0, 0], [0.7, 0.2], atol=1e-6)
    assert float(m.height[0, 0]) == pytest.approx(0.25)
    iso = _variant(brdf="isotropic")
    zi = _latent(4, (0.1, 0.2, 0.3), (0.4, 0.5, 0.6), 0.35, None, height=-0.5, brdf="isotropic")
    assert zi.shape[-1] == map_channels("isotropic") + 1 + 9 == 17
    mi = iso.maps(zi)
    np.testing.assert_allclose(mi.roughness[0, 0], [0.35, 0.35], atol=1e-6)
    assert float(mi.height[0, 0]) == pytest.approx(-0.5)
    # out of range: clipped for rendering, penalised through the raw values
    wild = z.at[..., 0].set(3.0).at[..., 6].set(-3.0)
    clipped = v.maps(wild)
    assert float(clipped.diffuse[0, 0, 0]) == 1.0
    assert float(clipped.roughness[0, 0, 0]) == pytest.approx(renderer.ALPHA_MIN)
    assert float(v._penalty(wild)) > float(v._penalty(z)) + 1.0


def test_init_loss_uses_each_pixels_true_directions():
    """Constant maps whose full-frame render is the target: every shuffled pixel matches, loss 0. The same maps
    against a target lit from elsewhere (or a different material) do not."""
    v = _variant(full=16, crop=8, crops=4)
    z = _latent(8, (0.5, 0.3, 0.2), (0.6, 0.5, 0.4), 0.25, 0.4)
    model = v.init_model(UNetConfig(channels=18, widths=(8, 16), attention=False), jax.random.PRNGKey(0))
    maps16 = v.maps(_latent(16, (0.5, 0.3, 0.2), (0.6, 0.5, 0.4), 0.25, 0.4))
    target = renderer.render(maps16, renderer.frame_points(16), (0.0, 0.0), 1.0, flat=True)
    assert float(v.loss("init", model, z, target, jax.random.PRNGKey(1))) < 1e-10
    moved = renderer.render(maps16, renderer.frame_points(16), (0.4, 0.0), 1.0, flat=True)
    assert float(v.loss("init", model, z, moved, jax.random.PRNGKey(1))) > 1e-4
    assert float(v.loss("init", model, z.at[..., 8].set(0.5), target, jax.random.PRNGKey(1))) == pytest.approx(
        0.25, rel=1e-4
    )


def test_local_loss_renders_crops_at_their_true_position():
    v = _variant(full=16, crop=8, crops=4)
    model = v.init_model(UNetConfig(channels=18, widths=(8, 16), attention=False), jax.random.PRNGKey(0))
    args = ((0.5, 0.3, 0.2), (0.6, 0.5, 0.4), 0.15, 0.45)
    target = renderer.render(v.maps(_latent(16, *args)), renderer.frame_points(16), (0.0, 0.0), 1.0)
    z = _latent(8, *args)
    assert float(v.loss("local", model, z, target, jax.random.PRNGKey(2))) < 1e-9
    # rendering the crop as if it were the whole frame (wrong directions) is measurably off
    whole = renderer.render(v.maps(z), renderer.frame_points(8), (0.0, 0.0), 1.0)
    assert not np.allclose(np.asarray(whole), np.asarray(target[4:12, 4:12]), atol=1e-3)
    other = renderer.render(v.maps(_latent(16, (0.2, 0.3, 0.5), *args[1:])), renderer.frame_points(16), (0.0, 0.0), 1.0)
    assert float(v.loss("local", model, z, other, jax.random.PRNGKey(2))) > 1e-4
    with pytest.raises(ValueError, match="no 'global' loss"):
        v.loss("global", model, z, target, jax.random.PRNGKey(2))


def test_relief_weight_adds_the_height_slope_energy_to_the_local_loss_only():
    v, key = _variant(full=16, crop=8, crops=2), jax.random.PRNGKey(3)
    relief = dataclasses.replace(v, relief_weight=0.5)
    model = v.init_model(UNetConfig(channels=18, widths=(8, 16), attention=False), jax.random.PRNGKey(0))
    target = jax.random.uniform(jax.random.PRNGKey(4), (16, 16, 3))
    z = _latent(8, (0.5, 0.3, 0.2), (0.6, 0.5, 0.4), 0.15, 0.45)
    ramp = z.at[..., 8].set(0.3 * jnp.arange(8.0))  # slope 0.3 along x; half that in the edge columns
    for latent, energy in ((z.at[..., 8].set(0.7), 0.0), (ramp, 0.09 * (6 + 2 * 0.25) / 8)):  # an offset is no relief
        plain, with_relief = (float(x.loss("local", model, latent, target, key)) for x in (v, relief))
        assert with_relief - plain == pytest.approx(0.5 * energy, abs=1e-5)
        assert float(relief.loss("init", model, latent, target, key)) == float(
            v.loss("init", model, latent, target, key)
        )


def test_palette_weight_adds_the_colour_distance_of_each_crop_to_the_local_loss_only():
    v, key = _variant(full=16, crop=16, crops=1), jax.random.PRNGKey(3)
    model = v.init_model(UNetConfig(channels=18, widths=(8, 16), attention=False), jax.random.PRNGKey(0))
    z = _latent(16, (0.5, 0.3, 0.2), (0.1, 0.1, 0.1), 0.3, 0.3)
    render = v.render(model, z)
    shuffled = jax.random.permutation(jax.random.PRNGKey(5), render.reshape(-1, 3)).reshape(render.shape)
    tinted = jnp.clip(render * jnp.array([1.0, 1.0, 0.3]), 0.0, 1.0)
    weighted = dataclasses.replace(v, palette_weight=2.0)
    for target, zero in ((shuffled, True), (tinted, False)):  # the whole frame is the one crop: no position drawn
        gap = float(weighted.loss("local", model, z, target, key)) - float(v.loss("local", model, z, target, key))
        assert gap == pytest.approx(0.0, abs=1e-6) if zero else gap > 1e-4
        assert float(weighted.loss("init", model, z, target, key)) == float(v.loss("init", model, z, target, key))


def test_highlight_weight_adds_the_renders_excess_over_its_crop_to_the_local_loss_only():
    v, key = _variant(full=16, crop=16, crops=1), jax.random.PRNGKey(3)
    model = v.init_model(UNetConfig(channels=18, widths=(8, 16), attention=False), jax.random.PRNGKey(0))
    z = _latent(16, (0.5, 0.3, 0.2), (0.1, 0.1, 0.1), 0.3, 0.3)
    render = v.render(model, z)
    dimmed = render * 0.8  # the render's brighter pixels exceed the dimmed target's brightest
    excess = float(jnp.mean(jnp.square(jnp.maximum(render.mean(-1) - dimmed.mean(-1).max(), 0.0))))
    assert excess > 1e-5
    weighted = dataclasses.replace(v, highlight_weight=3.0)
    for target, term in ((render, 0.0), (dimmed, 3.0 * excess)):  # the whole frame is the one crop
        gap = float(weighted.loss("local", model, z, target, key)) - float(v.loss("local", model, z, target, key))
        assert gap == pytest.approx(term, abs=1e-6)
        assert float(weighted.loss("init", model, z, target, key)) == float(v.loss("init", model, z, target, key))


def test_tint_weight_pulls_the_specular_albedo_to_grey_in_the_local_loss_only():
    v, key = _variant(full=16, crop=8, crops=2), jax.random.PRNGKey(3)
    tinted = dataclasses.replace(v, tint_weight=2.0)
    model = v.init_model(UNetConfig(channels=18, widths=(8, 16), attention=False), jax.random.PRNGKey(0))
    target = jax.random.uniform(jax.random.PRNGKey(4), (16, 16, 3))
    for specular, term in (((0.3, 0.3, 0.3), 0.0), ((0.1, 0.2, 0.6), 2.0 * (0.04 + 0.01 + 0.09) / 3)):
        z = _latent(8, (0.5, 0.3, 0.2), specular, 0.15, 0.45)
        gap = float(tinted.loss("local", model, z, target, key)) - float(v.loss("local", model, z, target, key))
        assert gap == pytest.approx(term, abs=1e-6)
        assert float(tinted.loss("init", model, z, target, key)) == float(v.loss("init", model, z, target, key))


def test_specular_weight_adds_the_specular_albedos_mean_to_the_local_loss_only():
    v, key = _variant(full=16, crop=8, crops=2), jax.random.PRNGKey(3)
    sparse = dataclasses.replace(v, specular_weight=0.5)
    model = v.init_model(UNetConfig(channels=18, widths=(8, 16), attention=False), jax.random.PRNGKey(0))
    target = jax.random.uniform(jax.random.PRNGKey(4), (16, 16, 3))
    for specular, term in (((0.0, 0.0, 0.0), 0.0), ((0.1, 0.2, 0.6), 0.5 * 0.3)):
        z = _latent(8, (0.5, 0.3, 0.2), specular, 0.15, 0.45)
        gap = float(sparse.loss("local", model, z, target, key)) - float(v.loss("local", model, z, target, key))
        assert gap == pytest.approx(term, abs=1e-6)
        assert float(sparse.loss("init", model, z, target, key)) == float(v.loss("init", model, z, target, key))


def test_roughness_min_is_the_floor_of_the_maps_roughness_everywhere_they_are_used():
    """Rendered, exported and relit maps hold no alpha below the floor; above it they are unchanged."""
    v = _variant(full=16, crop=16, crops=1)
    floored = dataclasses.replace(v, roughness_min=0.2)
    model = v.init_model(UNetConfig(channels=18, widths=(8, 16), attention=False), jax.random.PRNGKey(0))
    mirror, rough = (
        _latent(16, (0.5, 0.3, 0.2), (0.6, 0.6, 0.6), 0.0, 0.05),
        _latent(16, (0.5, 0.3, 0.2), (0.6,) * 3, 0.3, 0.5),
    )
    np.testing.assert_allclose(floored.maps(mirror).roughness[0, 0], [0.2, 0.2])
    np.testing.assert_allclose(v.maps(mirror).roughness[0, 0], [renderer.ALPHA_MIN, 0.05], rtol=1e-6)
    np.testing.assert_array_equal(floored.maps(rough).roughness, v.maps(rough).roughness)
    np.testing.assert_array_equal(floored.appearance(model, rough), v.appearance(model, rough))
    # a near-mirror's lobe is a glint at the frame's centre only; at the floor it spreads over the frame
    lit, spread = v.appearance(model, mirror), floored.appearance(model, mirror)
    assert float(jnp.abs(spread - lit)[:4].max()) > 0.01
    with pytest.raises(ValueError, match="field 'roughness_min' applies to --kind svbrdf only"):
        dataclasses.replace(preset("rgb", "quick"), roughness_min=0.1).check()
    for bad in (-0.1, 1.0):
        with pytest.raises(ValueError, match="field 'roughness_min' must be in"):
            dataclasses.replace(preset("svbrdf", "quick"), roughness_min=bad).check()


def test_vignetting_is_in_every_render_compared_with_the_exemplar():
    """The appearance and both losses see the maps through the camera's vignetting; a target recorded that way is
    matched exactly by the same maps with it and not without it."""
    v = _variant(full=16, crop=16, crops=1)
    seen = dataclasses.replace(v, vignetting=4.0)
    model = v.init_model(UNetConfig(channels=18, widths=(8, 16), attention=False), jax.random.PRNGKey(0))
    z = _latent(16, (0.5, 0.3, 0.2), (0.0, 0.0, 0.0), 0.3, 0.3)
    plain, target = v.appearance(model, z), seen.appearance(model, z)
    points = renderer.frame_points(16)
    np.testing.assert_allclose(target, plain * renderer.vignette(points, 4.0)[..., None] ** (1 / 2.2), rtol=1e-5)
    key = jax.random.PRNGKey(1)
    for phase in ("init", "local"):
        assert float(seen.loss(phase, model, z, target, key)) < 1e-6 < float(v.loss(phase, model, z, target, key))
    with pytest.raises(ValueError, match="field 'vignetting' applies to --kind svbrdf only"):
        dataclasses.replace(preset("rgb", "quick"), vignetting=4.0).check()
    with pytest.raises(ValueError, match="field 'vignetting' must not be negative"):
        dataclasses.replace(preset("svbrdf", "quick"), vignetting=-1.0).check()


def test_supersample_renders_each_pixels_footprint_in_the_appearance_and_the_crops():
    """With supersample 2 the appearance is the footprint render of the maps, and the local loss compares that
    render with the crop (a target recorded so is matched exactly, and not by pixel-centre renders); the init loss,
    at flat normals, is unchanged."""
    v = _variant(full=16, crop=16, crops=1)
    fine = dataclasses.replace(v, supersample=2)
    model = v.init_model(UNetConfig(channels=18, widths=(8, 16), attention=False), jax.random.PRNGKey(0))
    bumps = jnp.sin(jnp.arange(16.0) * 1.7)[:, None] * jnp.cos(jnp.arange(16.0) * 2.3)[None, :]
    z = _latent(16, (0.3, 0.2, 0.1), (0.5, 0.5, 0.5), 0.08, 0.12).at[..., 8].set(0.8 * bumps)
    target = fine.appearance(model, z)
    expected = renderer.render_footprint(v.maps(z), 16, 0, 0, (0.0, 0.0), 1.0, factor=2)
    np.testing.assert_allclose(target, expected, rtol=1e-6)
    assert float(jnp.abs(target - v.appearance(model, z)).mean()) > 0.01
    key = jax.random.PRNGKey(1)
    assert float(fine.loss("local", model, z, target, key)) < 1e-9 < float(v.loss("local", model, z, target, key))
    assert float(fine.loss("init", model, z, target, key)) == float(v.loss("init", model, z, target, key))
    with pytest.raises(ValueError, match="field 'supersample' applies to --kind svbrdf only; it must be 1"):
        dataclasses.replace(preset("rgb", "quick"), supersample=2).check()
    with pytest.raises(ValueError, match="field 'supersample' must be positive"):
        dataclasses.replace(preset("svbrdf", "quick"), supersample=0).check()


def test_the_flash_intensity_starts_where_the_config_says():
    """intensity_init = pi: a white diffuse albedo renders white at the pixel under the flash from the start."""
    cfg = dataclasses.replace(
        preset("svbrdf", "quick"), size=9, crop=9, phases=(PhaseConfig("local", 1, 1),), teacher_phases=()
    )
    unet = UNetConfig(channels=18, widths=(8, 16), attention=False)
    for start, centre in ((1.0, (1 / np.pi) ** (1 / 2.2)), (np.pi, 1.0)):
        v = make_variant(dataclasses.replace(cfg, intensity_init=start), None)
        model = v.init_model(unet, jax.random.PRNGKey(0))
        assert float(v.intensity(model)) == pytest.approx(start, rel=1e-6)
        image = v.appearance(model, _latent(9, (1.0, 1.0, 1.0), (0.0, 0.0, 0.0), 0.3, 0.3))
        np.testing.assert_allclose(image[4, 4], centre, rtol=1e-5)
    with pytest.raises(ValueError, match="field 'intensity_init' applies to --kind svbrdf only; it must be 1"):
        dataclasses.replace(preset("rgb", "quick"), intensity_init=2.0).check()
    with pytest.raises(ValueError, match="field 'intensity_init' must be positive"):
        dataclasses.replace(cfg, intensity_init=0.0).check()


def test_config_checks_and_isotropic_preset():
    cfg = preset("svbrdf", "paper")
    assert (cfg.size, cfg.crop, cfg.crops, cfg.unet.channels, cfg.t_warmup, cfg.t_end) == (256, 128, 36, 18, -2.0, 10.0)
    assert [(p.loss, p.iters, p.refresh, p.fresh_optimizer) for p in cfg.phases] == [
        ("init", 20000, 2, False),
        ("local", 40000, 6, True),
    ]
    iso = with_brdf(cfg, "isotropic")
    assert iso.unet.channels == 17 and iso.brdf == "isotropic"
    assert make_variant(iso, None).brdf == "isotropic"
    from ndae.ode.dynamics import make_dynamics

    # the seeded warm-up keeps the noise in the channels past the maps and the height
    assert make_dynamics(cfg).shown == 9 and make_dynamics(iso).shown == 8
    assert make_dynamics(preset("rgb", "quick")).shown == 3
    with pytest.raises(ValueError, match="crop size 300"):
        dataclasses.replace(cfg, crop=300).check()
    with pytest.raises(ValueError, match="svbrdf only"):
        with_brdf(preset("rgb", "quick"), "isotropic")
    assert "colour_weight" in LOSS_WEIGHTS and "specular_weight" in LOSS_WEIGHTS
    for name in LOSS_WEIGHTS:
        if name in ("colour_weight", "gradient_weight"):  # the RGB loss has these terms too
            dataclasses.replace(preset("rgb", "quick"), **{name: 1.0}).check()
            continue
        with pytest.raises(ValueError, match=f"field '{name}' applies to --kind svbrdf only"):
            dataclasses.replace(preset("rgb", "quick"), **{name: 1.0}).check()
    every = {n: 1.0 for n in LOSS_WEIGHTS}
    dataclasses.replace(cfg, **every).check()  # svBRDF takes all


def test_training_runs_both_phases_and_learns_the_intensity(svbrdf_run):
    from ndae.ode.sample import load_run

    log = [json.loads(line) for line in open(svbrdf_run / "log.jsonl")]
    assert [r["phase"] for r in log] == ["init"] * 6 + ["local"] * 6
    assert log[0]["lr"] == pytest.approx(1e-2) and log[6]["lr"] == pytest.approx(2e-3)
    assert [r["t0"] for r in log[:4]] == [-2.0, 0.0, -2.0, 0.0]  # R = 2 in the init phase
    assert all(np.isfinite(r["loss"]) for r in log)
    loaded = load_run(svbrdf_run)
    assert loaded.config.kind == "svbrdf" and loaded.iteration == 12
    assert abs(float(loaded.model.extra["log_intensity"])) > 1e-3  # trained with the network
    assert len(list((svbrdf_run / "previews").glob("*.png"))) == 2


def test_sample_writes_maps_and_centre_renders_and_relight_matches(svbrdf_run, tmp_path):
    out = tmp_path / "s"
    assert main(["sample", str(svbrdf_run), "--out", str(out), "--frames", "5", "--size", "16", "--seed", "3"]) == 0
    centre = sorted((out / "centre").glob("frame_*.png"))
    sheets = sorted((out / "maps").glob("frame_*.png"))
    assert len(centre) == len(sheets) == 5
    assert Image.open(centre[0]).size == (16, 16)
    assert Image.open(sheets[0]).size == (5 * 16 + 4 * 2, 16)
    info = json.loads((out / "sample.json").read_text())
    assert info["kind"] == "svbrdf" and info["light_intensity"] > 0 and len(info["times"]) == 5
    from ndae.export.media import read_video_frames, video_upscale

    up = video_upscale(16)
    for video, frames in (("centre.mp4", centre), ("maps.mp4", sheets)):  # the videos show the PNG frames
        decoded = read_video_frames(out / video).astype(np.float32)
        first = np.asarray(Image.open(frames[0]), np.float32).repeat(up, 0).repeat(up, 1)
        assert len(decoded) == 5 and decoded.shape[1:3] == first.shape[:2], video
        assert np.abs(decoded[0] - first).mean() < 4, video

    rel = tmp_path / "r"
    args = ["relight", str(svbrdf_run), "--out", str(rel), "--frames", "5", "--size", "16", "--seed", "3"]
    assert main(args + ["--light", "centre", "top", "left", "bottom-right", "0.3,0.2", "--rotating"]) == 0
    for name in ("centre", "top", "left", "bottom-right", "x+0.300_y+0.200", "rotating"):
        assert len(list((rel / name).glob("frame_*.png"))) == 5, name
    same = [np.asarray(Image.open(p)) for p in centre]
    again = [np.asarray(Image.open(rel / "centre" / p.name)) for p in centre]
    assert all(np.array_equal(a, b) for a, b in zip(same, again))  # the very maps `ndae sample` produced
    top = np.asarray(Image.open(rel / "top" / centre[-1].name), np.float32)
    assert np.abs(top - same[-1].astype(np.float32)).mean() > 0.5


def test_sampled_maps_stay_in_range(svbrdf_run):
    from ndae.ode.sample import load_run, render_frames, sample_maps

    loaded = load_run(svbrdf_run)
    maps, steps = sample_maps(loaded, 24 if loaded.config.unet.multiple <= 8 else 32, np.linspace(0, 10, 4), seed=0)
    assert maps.diffuse.shape == (4, 24, 24, 3) and maps.roughness.shape == (4, 24, 24, 2)
    for a in (maps.diffuse, maps.specular):
        assert a.min() >= 0.0 and a.max() <= 1.0
    assert maps.roughness.min() >= renderer.ALPHA_MIN and maps.roughness.max() <= 1.0
    np.testing.assert_allclose(np.linalg.norm(maps.normal(), axis=-1), 1.0, atol=1e-5)
    # relit renders integrate each pixel's footprint as the run's appearance does (supersample)
    fine = dataclasses.replace(loaded, variant=dataclasses.replace(loaded.variant, supersample=2))
    relit = render_frames(fine, maps, (0.3, -0.2))
    intensity = loaded.variant.intensity(loaded.model)
    expected = renderer.render_footprint(maps.frame(2), 24, 0, 0, (0.3, -0.2), intensity, factor=2)
    np.testing.assert_allclose(relit[2], expected, rtol=1e-5, atol=1e-6)
    assert not np.allclose(relit[2], render_frames(loaded, maps, (0.3, -0.2))[2], atol=1e-4)


def test_relight_errors(trained_run, svbrdf_run, tmp_path, capsys):
    run, _ = trained_run
    assert main(["relight", str(run), "--out", str(tmp_path / "x")]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("ndae: error:") and "svBRDF run" in err and "config.json" in err and "\n" not in err
    assert main(["relight", str(svbrdf_run), "--out", str(tmp_path / "y"), "--light", "upward"]) == 2
    assert "X,Y" in capsys.readouterr().err
    assert not (tmp_path / "y").exists()


def test_svbrdf_demo_small(tmp_path):
    out = tmp_path / "demo"
    assert main(["demo", "--kind", "svbrdf", "--out", str(out), "--iters", "4", "--size", "16"]) == 0
    summary = json.loads((out / "demo.json").read_text())
    assert summary["kind"] == "svbrdf" and summary["train_iterations"] == 4 and summary["light_intensity"] > 0
    assert len(list((out / "sample" / "centre").glob("*.png"))) == 100
    for light in ("top", "left", "bottom-right", "rotating"):
        assert len(list((out / "relit" / light).glob("*.png"))) == 100
    strip = Image.open(out / "strip.png")
    assert strip.size == (2 * 6 * 16, 2 * 5 * 16)  # rows: exemplar, centre, top, left, bottom-right
    from ndae.export.media import read_video_frames

    video = read_video_frames(out / "side_by_side.mp4")
    assert len(video) == 100 and video.shape[2] > video.shape[1]  # exemplar | centre render, side by side
    maps = np.asarray(Image.open(out / "maps_last_frame.png"))
    assert maps.shape == (2 * 16, 2 * (5 * 16 + 4 * 2), 3) and maps.std() > 1  # five map sheets, doubled


def _grown_crops_config():
    """A tiny svBRDF config whose last local phase trains on whole 16^2 frames (one crop) after 8^2 crops."""
    from conftest import tiny_svbrdf_config

    return tiny_svbrdf_config(
        phases=(
            PhaseConfig("init", 2, 1, lr=1e-2),
            PhaseConfig("local", 3, 3, fresh_optimizer=True, lr=2e-3),
            PhaseConfig("local", 4, 2, crop=16, crops=1),
        ),
        eval_every=3,
        checkpoint_every=3,
    )


def test_a_phase_can_grow_the_crops_and_a_run_resumes_inside_it(tmp_path):
    from conftest import COPPER

    from ndae.ode.memory import PROGRAM, train_bytes
    from ndae.ode.sample import load_run
    from ndae.ode.train import make_optimizer, state_template, train

    cfg = _grown_crops_config()
    cfg.check()
    assert [(cfg.at_phase(p).crop, cfg.at_phase(p).crops) for p in cfg.phases] == [(8, 2), (8, 2), (16, 1)]
    assert [cfg.locate(it) for it in (0, 1, 2, 4, 5, 8, 12)] == [(0, 0), (0, 1), (1, 0), (1, 2), (2, 0), (2, 3), (2, 7)]
    # the largest phase's, with the compiled code of a second crop setting
    assert train_bytes(cfg) == pytest.approx(train_bytes(dataclasses.replace(cfg, crop=16, crops=1)) + PROGRAM)
    assert train_bytes(cfg) > train_bytes(dataclasses.replace(cfg, phases=cfg.phases[:2]))
    straight = tmp_path / "straight"
    train(COPPER, straight, cfg, progress=False)
    a = load_run(straight)
    # a checkpoint holds the ODE state of the phase that wrote it: at the last phase's first iteration (5) still an
    # 8^2 crop's, from its second on the whole frame's
    variant, opt = make_variant(cfg, None), make_optimizer(cfg.lr)
    assert [state_template(variant, cfg, opt, it)["z"].shape[0] for it in (0, 5, 6, 9)] == [8, 8, 16, 16]
    split = tmp_path / "split"
    train(COPPER, split, cfg, progress=False, stop_after=7)  # stopped inside the last phase
    train(COPPER, split, cfg, progress=False, resume=True)
    b = load_run(split)
    assert a.iteration == b.iteration == 9
    for x, y in zip(jax.tree_util.tree_leaves(a.model), jax.tree_util.tree_leaves(b.model)):
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y))
    log = [json.loads(line) for line in (split / "log.jsonl").read_text().splitlines()]
    assert [r["iter"] for r in log] == list(range(9)) and all(np.isfinite(r["loss"]) for r in log)
    assert [p.crop for p in SVBRDFVariant.with_size(cfg, 32).phases] == [0, 0, 32]


def test_a_phase_crop_is_checked():
    from ndae.ode.config import ConfigError

    cfg = _grown_crops_config()
    too_big = dataclasses.replace(cfg, phases=(*cfg.phases[:2], dataclasses.replace(cfg.phases[2], crop=32)))
    with pytest.raises(ConfigError, match="crop size 32 must be .* at most the frame size 16"):
        too_big.check()
    rgb = preset("rgb", "quick")
    with pytest.raises(ConfigError, match="apply to --kind svbrdf only"):
        dataclasses.replace(rgb, phases=(dataclasses.replace(rgb.phases[0], crop=16),)).check()


def test_a_phase_can_set_its_own_loss_weights():
    from ndae.ode.config import ConfigError, TrainConfig

    base = _grown_crops_config()
    last = dataclasses.replace(
        base.phases[2], relief_weight=0.3, colour_weight=0.0, palette_weight=0.5, highlight_weight=2.0
    )
    cfg = TrainConfig.from_dict(dataclasses.replace(base, phases=(*base.phases[:2], last)).to_dict())  # JSON
    cfg.check()
    names = ("colour_weight", "palette_weight", "relief_weight", "highlight_weight")
    weights = [tuple(getattr(c, n) for n in names) for c in map(cfg.at_phase, cfg.phases)]
    assert weights == [(1.0, 0.0, 0.0, 0.0), (1.0, 0.0, 0.0, 0.0), (0.0, 0.5, 0.3, 2.0)]  # None: the config's
    variant = make_variant(cfg.at_phase(cfg.phases[2]), None)
    assert tuple(getattr(variant, n) for n in names) == (0.0, 0.5, 0.3, 2.0)
    negative = dataclasses.replace(cfg, phases=(*cfg.phases[:2], dataclasses.replace(last, relief_weight=-1.0)))
    with pytest.raises(ConfigError, match=r"field 'phases\[2\]\.relief_weight' must not be negative, got -1.0"):
        negative.check()
    rgb = preset("rgb", "quick")
    with pytest.raises(ConfigError, match="'relief_weight' applies to --kind svbrdf only"):
        dataclasses.replace(rgb, phases=(dataclasses.replace(rgb.phases[0], relief_weight=0.1),)).check()
    coloured = dataclasses.replace(rgb, phases=(rgb.phases[0], dataclasses.replace(rgb.phases[1], colour_weight=0.5)))
    coloured.check()  # the RGB loss has the mean-colour term, in one phase as in every one
    assert [make_variant(coloured.at_phase(p), None).colour_weight for p in coloured.phases] == [0.0, 0.5]


def test_iters_scale_every_phase_and_keep_each_one():
    from ndae.ode.config import ConfigError

    phases = (PhaseConfig("init", 120, 1), PhaseConfig("local", 2400, 6), PhaseConfig("local", 600, 6, crop=64))
    cfg = dataclasses.replace(preset("svbrdf", "long"), phases=phases)
    assert [p.iters for p in cfg.with_iters(cfg.iters).phases] == [p.iters for p in cfg.phases]
    assert [p.iters for p in cfg.with_iters(4).phases] == [1, 2, 1]  # rounding alone would leave the last one none
    assert [p.iters for p in cfg.with_iters(1560).phases] == [60, 1200, 300]
    with pytest.raises(ConfigError, match=r"iters must be at least the number of phases \(3\), got 2"):
        cfg.with_iters(2)
