"""Mitsuba 3 cross-checks: the ``ndae`` BSDF plugin against renderer/, in both variants; its sampling under
Mitsuba's own chi-square test; and failures when a lobe or the pdf is perturbed."""

from __future__ import annotations

import numpy as np
import pytest

mi = pytest.importorskip("mitsuba")
import jax.numpy as jnp

from ndae import renderer
from ndae.scenes import bsdf as plugin
from ndae.scenes.flash import flash_scene, render_flash, texture
from ndae.scenes.variants import pick_variant

LIGHTS = [(0.0, 0.0), (0.0, 0.6), (-0.5, 0.0), (0.5, -0.5)]
INTENSITY = 1.3


def _variant_or_skip(v):
    try:
        return pick_variant(v)
    except ValueError as e:
        pytest.skip(str(e))


def _random_maps(size, seed=0):
    """Random anisotropic maps with a bumpy height field (normals from renderer/)."""
    rng = np.random.default_rng(seed)
    height = rng.normal(0, 0.3, (size, size)).astype(np.float32)
    return renderer.SvbrdfMaps(
        rng.uniform(0.05, 0.6, (size, size, 3)).astype(np.float32),
        rng.uniform(0.1, 0.9, (size, size, 3)).astype(np.float32),
        np.stack([rng.uniform(0.08, 0.3, (size, size)), rng.uniform(0.4, 0.8, (size, size))], -1).astype(np.float32),
        height,
    )


def _reference(maps, light, offsets=((0.5, 0.5),)):
    """renderer/'s linear render, averaged over sub-pixel positions (pixel centre by default)."""
    size = maps.size
    m = renderer.SvbrdfMaps(*(jnp.asarray(a) for a in maps))
    r, c = np.meshgrid(np.arange(size), np.arange(size), indexing="ij")
    out = 0.0
    for dy, dx in offsets:
        pts = renderer.pixel_points(
            size, jnp.asarray(r + dy - 0.5, jnp.float32), jnp.asarray(c + dx - 0.5, jnp.float32)
        )
        out = out + np.asarray(renderer.shade(m, m.normal(), pts, jnp.asarray(light, jnp.float32), INTENSITY))
    return out / len(offsets)


def _rel(a, b):
    return np.abs(a - b) / np.maximum(np.abs(b), 1e-3)


def test_plugin_clamps_roughness_as_the_renderer_does():
    """Below ALPHA_MIN (here 0: a delta lobe unclamped) the plugin and renderer/ evaluate the same clamped lobe."""
    _variant_or_skip("llvm_ad_rgb")
    rng = np.random.default_rng(1)
    wi = rng.normal(size=(64, 3))
    wi[:, 2] = np.abs(wi[:, 2]) + 0.05
    wi = (wi / np.linalg.norm(wi, axis=1, keepdims=True)).astype(np.float32)
    wo = (wi * [-1, -1, 1]).astype(np.float32)  # mirror directions: the specular peak, where the clamp matters
    params = {"diffuse": {"type": "rgb", "value": [0.2] * 3}, "specular": {"type": "rgb", "value": [0.5] * 3}}
    ours = _plugin_eval({**params, "alpha_u": 0.0, "alpha_v": 0.0}, wi, wo)
    kd, ks = jnp.full((64, 3), 0.2), jnp.full((64, 3), 0.5)
    ref = np.asarray(renderer.cook_torrance(jnp.asarray(wo), jnp.asarray(wi), kd, ks, 0.0, 0.0)) * wo[:, 2:3]
    assert np.all(np.isfinite(ours)) and ref.max() > 100  # a sharp but finite peak
    assert _rel(ours, ref).max() < 1e-3
    at_min = _plugin_eval({**params, "alpha_u": renderer.ALPHA_MIN, "alpha_v": renderer.ALPHA_MIN}, wi, wo)
    np.testing.assert_allclose(ours, at_min, rtol=1e-5)


@pytest.mark.parametrize("variant,size", [("llvm_ad_rgb", 32), ("scalar_rgb", 12)])
def test_flat_render_matches_renderer_at_pixel_centres(variant, size):
    """One sample exactly at each pixel centre (stratified, no jitter): no Monte Carlo noise, so the two renderers
    must agree to float precision (max relative error 1e-4) under every light."""
    _variant_or_skip(variant)
    maps = _random_maps(size)
    for light in LIGHTS:
        ours = render_flash(maps, light, INTENSITY, spp=0)
        ref = _reference(maps, light)
        assert ours.shape == ref.shape == (size, size, 3)
        assert _rel(ours, ref).max() < 1e-4, light
        assert ref.max() > 0.05  # not a black image


def test_flat_render_matches_renderer_within_monte_carlo_noise():
    """llvm, 64 jittered samples per pixel vs renderer/ averaged over an 8x8 sub-pixel grid: per-pixel error within
    5 standard errors of Mitsuba's mean (the standard error from the spread of the 64 sub-pixel values)."""
    _variant_or_skip("llvm_ad_rgb")
    size, spp = 16, 64
    maps = _random_maps(size, seed=1)
    grid = [((i + 0.5) / 8, (j + 0.5) / 8) for i in range(8) for j in range(8)]
    for light in LIGHTS[:2]:
        ours = render_flash(maps, light, INTENSITY, spp=spp, seed=3)
        per = np.stack([_reference(maps, light, [o]) for o in grid])
        ref, sem = per.mean(0), per.std(0) / np.sqrt(spp)
        assert np.all(np.abs(ours - ref) <= 5 * sem + 1e-4), light
        assert np.mean(_rel(ours, ref)) < 0.01


@pytest.mark.parametrize("variant,size", [("llvm_ad_rgb", 24), ("scalar_rgb", 8)])
def test_cross_check_fails_when_a_lobe_is_perturbed(variant, size):
    _variant_or_skip(variant)
    maps = _random_maps(size, seed=2)
    light = LIGHTS[2]
    ref = _reference(maps, light)
    swapped = maps._replace(roughness=maps.roughness[..., ::-1].copy())  # u and v exchanged
    assert _rel(render_flash(swapped, light, INTENSITY, spp=0), ref).max() > 0.05
    scene = flash_scene(maps, light, INTENSITY, spp=0)  # the normal map with the wrong y convention
    scene["sample"]["bsdf"]["normal"] = texture(np.asarray(maps.normal()) * np.array([1, -1, 1], np.float32))
    plugin.register()
    flipped = np.asarray(mi.render(mi.load_dict(scene)), np.float32)[..., :3]
    assert _rel(flipped, ref).max() > 0.05
    # (Fresnel is invisible here: camera and flash both at z = 1 keep the half-angle small; see the next test)


def _plugin_eval(params, wi, wo):
    """The plugin's eval() (BRDF x cos(wo)) for arrays of local directions, in the current variant."""
    plugin.register()
    bsdf = mi.load_dict({"type": "ndae", **params})
    ctx = mi.BSDFContext()
    if mi.variant().startswith("scalar"):
        out = []
        for a, b in zip(wi, wo):
            si = mi.SurfaceInteraction3f()
            si.wi = mi.Vector3f(*a)
            out.append(np.asarray(bsdf.eval(ctx, si, mi.Vector3f(*b))))
        return np.stack(out)
    si = dr_zeros_si(len(wi))
    si.wi = mi.Vector3f(*(wi[:, k] for k in range(3)))
    value = bsdf.eval(ctx, si, mi.Vector3f(*(wo[:, k] for k in range(3))))
    return np.asarray(value).T if np.asarray(value).shape[0] == 3 else np.asarray(value)


def dr_zeros_si(n):
    import drjit as dr

    return dr.zeros(mi.SurfaceInteraction3f, n)


@pytest.mark.parametrize("variant,n", [("llvm_ad_rgb", 400), ("scalar_rgb", 40)])
def test_plugin_brdf_matches_renderer_at_random_directions(variant, n, monkeypatch):
    """BRDF level, grazing directions included (where Schlick's term matters): plugin eval = renderer f * cos_light;
    removing Fresnel on the JAX side breaks the agreement."""
    _variant_or_skip(variant)
    rng = np.random.default_rng(4)

    def dirs():
        v = rng.normal(size=(n, 3))
        v[:, 2] = np.abs(v[:, 2]) + 0.02
        return (v / np.linalg.norm(v, axis=1, keepdims=True)).astype(np.float32)

    wi, wo = dirs(), dirs()
    kd, ks, au, av = [0.3, 0.2, 0.1], [0.5, 0.6, 0.7], 0.15, 0.45
    params = {
        "diffuse": {"type": "rgb", "value": kd},
        "specular": {"type": "rgb", "value": ks},
        "alpha_u": au,
        "alpha_v": av,
    }
    ours = _plugin_eval(params, wi, wo)

    def ref():
        f = renderer.cook_torrance(
            jnp.asarray(wo),
            jnp.asarray(wi),
            jnp.broadcast_to(jnp.asarray(kd), (n, 3)),
            jnp.broadcast_to(jnp.asarray(ks), (n, 3)),
            au,
            av,
        )
        return np.asarray(f) * wo[:, 2:3]

    assert _rel(ours, ref()).max() < 1e-3
    monkeypatch.setattr(renderer.brdf, "schlick_fresnel", lambda f0, cos: f0)
    assert _rel(ours, ref()).max() > 0.05


def _chi2(name, params, wi):
    """Mitsuba's chi-square test of a BSDF's sampling against its pdf. A failing test dumps ``chi2_data.py`` into
    the working directory: callers run it in a temporary one (``tmp_path`` + ``monkeypatch.chdir``)."""
    from mitsuba.chi2 import BSDFAdapter, ChiSquareTest, SphericalDomain

    wi = np.asarray(wi, float) / np.linalg.norm(wi)
    sample, pdf = BSDFAdapter(name, {"type": name, **params}, wi=mi.ScalarVector3f(*wi))
    test = ChiSquareTest(domain=SphericalDomain(), sample_func=sample, pdf_func=pdf, sample_dim=3)
    return test.run()


@pytest.mark.parametrize("alpha", [(0.2, 0.5), (0.5, 0.15), (0.35, 0.35)])
@pytest.mark.parametrize("wi", [(0, 0, 1), (0.5, 0.2, 0.84), (-0.7, 0.3, 0.45)])
def test_sampling_passes_mitsubas_chi2_test(alpha, wi):
    _variant_or_skip("llvm_ad_rgb")
    plugin.register()
    params = {
        "diffuse": {"type": "rgb", "value": [0.3, 0.25, 0.2]},
        "specular": {"type": "rgb", "value": [0.6, 0.6, 0.6]},
        "alpha_u": alpha[0],
        "alpha_v": alpha[1],
    }
    assert _chi2("ndae", params, wi)


def test_sampling_with_a_mapped_normal_passes_chi2():
    _variant_or_skip("llvm_ad_rgb")
    plugin.register()
    n = np.array([0.3, -0.2, 0.93]) / np.linalg.norm([0.3, -0.2, 0.93])
    params = {
        "diffuse": {"type": "rgb", "value": [0.4, 0.4, 0.4]},
        "specular": {"type": "rgb", "value": [0.5, 0.5, 0.5]},
        "alpha_u": 0.25,
        "alpha_v": 0.4,
        "normal": {"type": "rgb", "value": n.tolist()},
    }
    assert _chi2("ndae", params, (0.2, 0.1, 0.97))


def test_chi2_rejects_a_wrong_pdf(tmp_path, monkeypatch):
    _variant_or_skip("llvm_ad_rgb")
    monkeypatch.chdir(tmp_path)  # the failing test writes its dump here, not into the working tree
    import drjit as dr

    right = plugin.mixture_pdf

    def wrong(wi_m, wo_m, *params):  # the diffuse lobe's density without its cosine
        p = right(wi_m, wo_m, *params)
        return p + 0.5 * (dr.maximum(wo_m.z, 0.0) - dr.square(dr.maximum(wo_m.z, 0.0))) / dr.pi

    monkeypatch.setattr(plugin, "mixture_pdf", wrong)  # what the plugin's pdf() and sample() call
    params = {
        "diffuse": {"type": "rgb", "value": [0.5, 0.5, 0.5]},
        "specular": {"type": "rgb", "value": [0.2, 0.2, 0.2]},
        "alpha_u": 0.3,
        "alpha_v": 0.3,
    }
    assert not _chi2("ndae", params, (0, 0, 1))
    assert "pdf" in (tmp_path / "chi2_data.py").read_text()  # the dump landed in the temporary folder


def test_pick_variant_errors():
    with pytest.raises(ValueError, match="not available"):
        pick_variant("cuda_nonexistent_rgb")
