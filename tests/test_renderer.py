"""renderer/: closed forms, an independent numpy reference of the BRDF, conventions, and gradients."""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from ndae import renderer as r


def _maps(h, w, diffuse=0.5, specular=0.04, au=0.3, av=0.3, height=None):
    return r.SvbrdfMaps(
        jnp.full((h, w, 3), diffuse, jnp.float32),
        jnp.full((h, w, 3), specular, jnp.float32),
        jnp.stack([jnp.full((h, w), au), jnp.full((h, w), av)], -1).astype(jnp.float32),
        jnp.zeros((h, w), jnp.float32) if height is None else height,
    )


def _random_dirs(rng, n):
    v = rng.normal(size=(n, 3))
    v[:, 2] = np.abs(v[:, 2]) + 0.05
    return v / np.linalg.norm(v, axis=1, keepdims=True)


def _reference_brdf(wi, wo, kd, ks, au, av):
    """Straight from the formulas, in float64 numpy: kd/pi + D G F / (4 cos_i cos_o)."""
    h = wi + wo
    h /= np.linalg.norm(h, axis=-1, keepdims=True)
    hx, hy, hz = h[..., 0], h[..., 1], h[..., 2]
    d = 1.0 / (np.pi * au * av * ((hx / au) ** 2 + (hy / av) ** 2 + hz**2) ** 2)

    def g1(v):
        tan2 = ((au * v[..., 0]) ** 2 + (av * v[..., 1]) ** 2) / v[..., 2] ** 2
        return 1.0 / (1.0 + (-1.0 + np.sqrt(1.0 + tan2)) / 2.0)

    f = ks + (1 - ks) * (1 - np.sum(wi * h, -1, keepdims=True)) ** 5
    return kd / np.pi + f * (d * g1(wi) * g1(wo) / (4 * wi[..., 2] * wo[..., 2]))[..., None]


def test_brdf_matches_independent_reference():
    rng = np.random.default_rng(0)
    n = 500
    wi, wo = _random_dirs(rng, n), _random_dirs(rng, n)
    kd, ks = rng.uniform(0, 1, (n, 3)), rng.uniform(0, 1, (n, 3))
    au, av = rng.uniform(0.05, 1, n), rng.uniform(0.05, 1, n)
    ours = np.asarray(r.cook_torrance(*(jnp.asarray(a, jnp.float32) for a in (wi, wo, kd, ks, au, av))))
    ref = _reference_brdf(wi, wo, kd, ks, au, av)
    np.testing.assert_allclose(ours, ref, rtol=2e-4, atol=1e-6)
    # the roughness axes are not interchangeable: swapping them changes the value (u is the tangent = world x)
    swapped = np.asarray(r.cook_torrance(*(jnp.asarray(a, jnp.float32) for a in (wi, wo, kd, ks, av, au))))
    assert np.mean(np.abs(swapped - ref) > 1e-3) > 0.5


def test_below_surface_is_black():
    wi = jnp.array([[0.3, 0.0, -0.5], [0.3, 0.0, 0.9]])
    wo = jnp.array([[0.0, 0.0, 1.0], [0.2, 0.1, -0.1]])
    f = r.cook_torrance(wi, wo, jnp.ones((2, 3)), jnp.ones((2, 3)), jnp.full(2, 0.3), jnp.full(2, 0.3))
    assert np.all(np.asarray(f) == 0.0)


@pytest.mark.parametrize("au,av", [(0.3, 0.3), (0.1, 0.5), (0.6, 0.2), (0.05, 0.05)])
def test_ggx_projected_integrates_to_one(au, av):
    """int D(h) cos(theta_h) dw = 1 over the hemisphere (midpoint rule in theta, phi; dense near the peak)."""
    nt, nphi = 3000, 512
    # theta = atan(s) with s uniform in slope magnitude up to a large bound keeps the peak resolved
    u = (np.arange(nt) + 0.5) / nt
    theta = u * u * (np.pi / 2)  # quadratic spacing: dense near the normal
    dtheta = 2 * u / nt * (np.pi / 2)
    phi = (np.arange(nphi) + 0.5) / nphi * 2 * np.pi
    th, ph = np.meshgrid(theta, phi, indexing="ij")
    h = np.stack([np.sin(th) * np.cos(ph), np.sin(th) * np.sin(ph), np.cos(th)], -1)
    d = np.asarray(r.ggx_ndf(jnp.asarray(h, jnp.float32), au, av), np.float64)
    integral = np.sum(d * np.cos(th) * np.sin(th) * dtheta[:, None]) * (2 * np.pi / nphi)
    assert integral == pytest.approx(1.0, abs=5e-3)


def test_brdf_is_reciprocal():
    rng = np.random.default_rng(1)
    wi, wo = _random_dirs(rng, 300), _random_dirs(rng, 300)
    args = [jnp.asarray(rng.uniform(0, 1, (300, 3)), jnp.float32) for _ in range(2)]
    au, av = jnp.asarray(rng.uniform(0.05, 1, 300)), jnp.asarray(rng.uniform(0.05, 1, 300))
    a = r.cook_torrance(jnp.asarray(wi), jnp.asarray(wo), *args, au, av)
    b = r.cook_torrance(jnp.asarray(wo), jnp.asarray(wi), *args, au, av)
    np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=1e-5, atol=1e-7)


def test_equal_roughness_is_the_isotropic_model():
    """alpha_u = alpha_v: the classic isotropic GGX D and Smith G1, and invariance under rotation about the normal."""
    rng = np.random.default_rng(2)
    h = _random_dirs(rng, 200)
    a = 0.35
    cos = h[:, 2]
    tan2 = (1 - cos**2) / cos**2
    iso_d = a**2 / (np.pi * cos**4 * (a**2 + tan2) ** 2)
    np.testing.assert_allclose(np.asarray(r.ggx_ndf(jnp.asarray(h, jnp.float32), a, a)), iso_d, rtol=1e-4)
    iso_g1 = 2 / (1 + np.sqrt(1 + a**2 * tan2))
    np.testing.assert_allclose(np.asarray(r.smith_g1(jnp.asarray(h, jnp.float32), a, a)), iso_g1, rtol=1e-5)
    wi, wo = _random_dirs(rng, 200), _random_dirs(rng, 200)
    c, s = math.cos(1.1), math.sin(1.1)
    rot = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])
    ones = jnp.ones((200, 3)) * 0.5
    f = lambda x, y: np.asarray(
        r.cook_torrance(jnp.asarray(x, jnp.float32), jnp.asarray(y, jnp.float32), ones, ones, a, a)
    )
    np.testing.assert_allclose(f(wi @ rot.T, wo @ rot.T), f(wi, wo), rtol=1e-4)


def test_lambertian_pixel_under_colocated_light():
    """Specular 0 and the light at the camera: F = 0 exactly (h = wi), so a pixel is albedo/pi * cos_i * I / d^2;
    at the centre pixel of an odd-sized frame (directly under the light) that is albedo/pi * I / d^2 with d = 1."""
    size, albedo, intensity = 9, 0.6, 2.5
    img = r.shade(
        _maps(size, size, diffuse=albedo, specular=0.0),
        jnp.zeros((size, size, 3)).at[..., 2].set(1.0),
        r.frame_points(size),
        jnp.zeros(2),
        intensity,
    )
    p = np.asarray(r.frame_points(size))
    d2 = p[..., 0] ** 2 + p[..., 1] ** 2 + 1.0
    expected = albedo / np.pi * intensity * (1 / np.sqrt(d2)) / d2
    np.testing.assert_allclose(np.asarray(img)[..., 0], expected, rtol=1e-5)
    assert float(img[4, 4, 1]) == pytest.approx(albedo / np.pi * intensity, rel=1e-6)


def test_vignetting_scales_the_recorded_light_by_cos_k_of_the_ray_angle():
    """The camera's fall-off multiplies the linear pixel (before tone mapping): cos^4 of the angle between the
    pixel's ray and the optical axis at k = 4, none at k = 0, the surface's shading unchanged."""
    size, maps = 9, _maps(9, 9, diffuse=0.3, specular=0.0)
    p = np.asarray(r.frame_points(size))
    cos2 = 1.0 / (1.0 + p[..., 0] ** 2 + p[..., 1] ** 2)
    np.testing.assert_allclose(np.asarray(r.vignette(r.frame_points(size), 4.0)), cos2**2, rtol=1e-5)
    assert float(r.vignette(r.frame_points(size), 4.0)[4, 4]) == pytest.approx(1.0)
    np.testing.assert_array_equal(np.asarray(r.vignette(r.frame_points(size), 0.0)), 1.0)
    plain = np.asarray(r.render(maps, r.frame_points(size), (0.0, 0.0), 1.0))
    seen = np.asarray(r.render(maps, r.frame_points(size), (0.0, 0.0), 1.0, vignetting=4.0))
    np.testing.assert_array_equal(
        np.asarray(r.render(maps, r.frame_points(size), (0.0, 0.0), 1.0, vignetting=0.0)), plain
    )
    np.testing.assert_allclose(seen, plain * (cos2**2)[..., None] ** (1 / 2.2), rtol=1e-5)  # below the clip
    assert seen[0, 0, 0] < 0.8 * plain[0, 0, 0]  # the corner: about 25% darker


def test_footprint_render_averages_the_linear_samples_over_each_pixel():
    """Factor 1 is the pixel-centre render of the window; factor 2 of flat constant maps is, per pixel, the tone-
    mapped mean of the four sub-pixel shadings (only the directions vary), and a height ramp keeps its normals."""
    maps = _maps(4, 4, diffuse=0.4, specular=0.2, au=0.2, av=0.5)
    light = (0.1, -0.2)
    np.testing.assert_array_equal(
        np.asarray(r.render_footprint(maps, 16, 5, 9, light, 2.0)),
        np.asarray(r.render(maps, r.crop_points(16, 4, 5, 9), light, 2.0)),
    )
    flat = jnp.zeros((8, 8, 3)).at[..., 2].set(1.0)
    fine = r.shade(
        _maps(8, 8, diffuse=0.4, specular=0.2, au=0.2, av=0.5),
        flat,
        r.crop_points(32, 8, 10, 18),
        jnp.asarray(light),
        2.0,
    )
    expected = r.tonemap(np.asarray(fine).reshape(4, 2, 4, 2, 3).mean(axis=(1, 3)))
    got = r.render_footprint(maps, 16, 5, 9, light, 2.0, factor=2)
    np.testing.assert_allclose(np.asarray(got), np.asarray(expected), rtol=1e-5)
    assert not np.allclose(np.asarray(got), np.asarray(r.render_footprint(maps, 16, 5, 9, light, 2.0)), rtol=1e-4)
    ramp = jnp.tile(jnp.arange(6, dtype=jnp.float32) * 0.3, (6, 1))  # dh/dx = 0.3: one normal inside (edges: half)
    tilted = _maps(6, 6, height=ramp)
    np.testing.assert_allclose(
        np.asarray(r.render_footprint(tilted, 6, 0, 0, light, 2.0, factor=4))[:, 2:-2],
        np.asarray(
            r.tonemap(
                r.shade(
                    _maps(24, 24),
                    jnp.broadcast_to(r.height_to_normal(ramp)[2, 2], (24, 24, 3)),
                    r.frame_points(24),
                    jnp.asarray(light),
                    2.0,
                )
                .reshape(6, 4, 6, 4, 3)
                .mean(axis=(1, 3))
            )
        )[:, 2:-2],
        rtol=1e-5,
    )


def test_footprint_render_converges_where_the_pixel_centres_alias():
    """Ridges one texel apart (slopes 0.4, 0, -0.4, 0 across) under a narrow lobe: whether a pixel centre catches a
    highlight is chance (aliasing); the footprint render converges to the pixel's integral as samples grow."""
    height = jnp.tile(jnp.asarray([0.0, 0.4, 0.0, -0.4] * 4, jnp.float32), (16, 1))
    maps = _maps(16, 16, diffuse=0.1, specular=0.5, au=0.05, av=0.05, height=height)
    out = {f: np.asarray(r.render_footprint(maps, 16, 0, 0, (0.0, 0.0), 1.0, factor=f)) for f in (1, 4, 16)}
    assert np.abs(out[4] - out[16]).mean() < 0.25 * np.abs(out[1] - out[16]).mean()


def test_tonemap_is_clipped_gamma():
    x = jnp.array([-1.0, 0.0, 0.25, 1.0, 4.0])
    np.testing.assert_allclose(
        np.asarray(r.tonemap(x)), [1e-6 ** (1 / 2.2), 1e-6 ** (1 / 2.2), 0.25 ** (1 / 2.2), 1.0, 1.0], rtol=1e-5
    )


def test_pixel_centres_and_crops():
    p = np.asarray(r.frame_points(4))
    t = r.HALF_EXTENT
    np.testing.assert_allclose(p[0, 0], [-0.75 * t, 0.75 * t], rtol=1e-6)  # row 0 is +y, column 0 is -x
    np.testing.assert_allclose(p[3, 3], [0.75 * t, -0.75 * t], rtol=1e-6)
    full = np.asarray(r.frame_points(16))
    np.testing.assert_allclose(np.asarray(r.crop_points(16, 4, 5, 9)), full[5:9, 9:13], rtol=1e-6)
    assert r.HALF_EXTENT == pytest.approx(math.tan(math.radians(25)))
    lights = np.asarray(r.rotating_lights(8))
    np.testing.assert_allclose(np.linalg.norm(lights, axis=1), 0.8 * t, rtol=1e-6)
    assert r.parse_light("top") == ("top", (0.0, 0.6))
    assert r.parse_light("0.25,-0.5")[1] == (0.25, -0.5)
    with pytest.raises(ValueError, match="X,Y"):
        r.parse_light("upper")


def test_height_to_normal_orientation():
    """A height rising to the right tilts the normal to -x; rising towards the top row (+y) tilts it to -y."""
    cols = jnp.arange(8, dtype=jnp.float32)
    ramp_x = jnp.tile(0.5 * cols, (8, 1))
    n = np.asarray(r.height_to_normal(ramp_x))
    np.testing.assert_allclose(n[3, 3], np.array([-0.5, 0, 1]) / np.sqrt(1.25), rtol=1e-5)
    np.testing.assert_allclose(n[3, 0], np.array([-0.25, 0, 1]) / np.sqrt(1.0625), rtol=1e-5)  # edge padding
    ramp_up = jnp.tile((7 - cols)[:, None], (1, 8))  # higher at row 0 = +y
    assert np.all(np.asarray(r.height_to_normal(ramp_up))[2:-2, :, 1] < -0.5)
    t, b = r.shading_frame(jnp.asarray(n))
    np.testing.assert_allclose(np.sum(np.asarray(t) * n, -1), 0, atol=1e-6)
    np.testing.assert_allclose(np.asarray(b), np.cross(n, np.asarray(t)), atol=1e-6)
    assert np.all(np.asarray(t)[..., 0] > 0.8)  # the tangent follows world x


@pytest.mark.parametrize("light", ["left", "top", "bottom-right"])
def test_glossy_highlight_follows_the_light(light):
    """Mirror point of a camera and a light both at z = 1: halfway between their (x, y) positions."""
    size = 33
    m = _maps(size, size, diffuse=0.02, specular=0.9, au=0.08, av=0.08)
    xy = r.LIGHTS[light]
    flat = jnp.zeros((size, size, 3)).at[..., 2].set(1.0)
    img = np.asarray(r.shade(m, flat, r.frame_points(size), jnp.asarray(xy), 1.0)).mean(-1)  # linear: no clipping
    row, col = np.unravel_index(np.argmax(img), img.shape)
    p = np.asarray(r.frame_points(size))[row, col]
    np.testing.assert_allclose(p, np.array(xy) / 2, atol=2.5 * 2 * r.HALF_EXTENT / size)
    relit = np.asarray(r.render(m, r.frame_points(size), xy, 1.0)).mean(-1)
    centre = np.asarray(r.render(m, r.frame_points(size), (0.0, 0.0), 1.0)).mean(-1)
    assert np.abs(relit - centre).max() > 0.3


def test_render_gradients_match_finite_differences():
    rng = np.random.default_rng(3)
    size = 6
    base = r.SvbrdfMaps(
        jnp.asarray(rng.uniform(0.1, 0.9, (size, size, 3))),
        jnp.asarray(rng.uniform(0.05, 0.9, (size, size, 3))),
        jnp.asarray(rng.uniform(0.15, 0.8, (size, size, 2))),
        jnp.asarray(rng.normal(0, 0.3, (size, size))),
    )
    w = jnp.asarray(rng.normal(size=(size, size, 3)))

    def objective(maps, log_i):
        # linear (un-tonemapped) values keep the clip out of the way of the finite differences
        return jnp.sum(w * r.shade(maps, maps.normal(), r.frame_points(size), jnp.array([0.2, -0.1]), jnp.exp(log_i)))

    with jax.enable_x64(True):
        base64 = jax.tree_util.tree_map(lambda a: jnp.asarray(a, jnp.float64), base)
        grads, g_i = jax.grad(objective, argnums=(0, 1))(base64, jnp.float64(0.1))
        eps = 1e-6
        for field in range(4):
            leaf = np.asarray(base64[field])
            for idx in [tuple(rng.integers(0, s) for s in leaf.shape) for _ in range(3)]:
                bump = np.zeros_like(leaf)
                bump[idx] = eps
                plus = base64._replace(**{base64._fields[field]: jnp.asarray(leaf + bump)})
                minus = base64._replace(**{base64._fields[field]: jnp.asarray(leaf - bump)})
                fd = (objective(plus, 0.1) - objective(minus, 0.1)) / (2 * eps)
                assert float(grads[field][idx]) == pytest.approx(float(fd), rel=1e-4, abs=1e-8), (
                    base64._fields[field],
                    idx,
                )
        fd_i = (objective(base64, 0.1 + eps) - objective(base64, 0.1 - eps)) / (2 * eps)
        assert float(g_i) == pytest.approx(float(fd_i), rel=1e-6)
