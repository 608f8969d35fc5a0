"""The vector field: size, zero initial field, circular equivariance (tiling), and equality with a plain NCHW
reference, values and gradients."""

from __future__ import annotations

import dataclasses

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from ndae.ode.config import ConfigError, TrainConfig, preset
from ndae.ode.layers import Conv, conv_valid, downsample2, octave_embedding, sinusoidal_embedding, upsample2
from ndae.ode.unet import UNet, UNetConfig, count_parameters


def _randomise_head(model, scale=0.1, seed=3):
    """The zero-initialised head makes every output 0; give it weights so that tests see the whole network."""
    w = jax.random.normal(jax.random.PRNGKey(seed), model.head.weight.shape) * scale
    return eqx.tree_at(lambda m: m.head.weight, model, w)


def test_paper_rgb_parameter_count_within_5_percent():
    cfg = preset("rgb", "paper").unet
    n = count_parameters(UNet(cfg, key=jax.random.PRNGKey(0)))
    assert abs(n - 560_000) / 560_000 < 0.05, n


def test_zero_field_at_init():
    m = UNet(UNetConfig(12, (8, 16, 32), True), key=jax.random.PRNGKey(0))
    z = jax.random.normal(jax.random.PRNGKey(1), (16, 16, 12))
    out = m(jnp.float32(0.7), z)
    assert out.shape == z.shape
    assert float(jnp.abs(out).max()) == 0.0


def test_circular_equivariance_gives_seamless_tiling():
    """Rolling the input by a multiple of the network's 2^(levels-1) rolls the output: the field has no border, so
    outputs tile without a seam."""
    m = _randomise_head(UNet(UNetConfig(12, (8, 16, 32), True), key=jax.random.PRNGKey(0)))
    z = jax.random.normal(jax.random.PRNGKey(1), (32, 32, 12))
    a = m(jnp.float32(0.3), jnp.roll(z, (4, 12), axis=(0, 1)))
    b = jnp.roll(m(jnp.float32(0.3), z), (4, 12), axis=(0, 1))
    assert float(jnp.abs(b).max()) > 1e-3
    np.testing.assert_allclose(a, b, atol=2e-5)


def test_resamplers():
    x = jax.random.normal(jax.random.PRNGKey(0), (8, 8, 3))
    np.testing.assert_allclose(downsample2(x)[1, 2], x[2:4, 4:6].mean(axis=(0, 1)), atol=1e-6)
    up = upsample2(x)
    np.testing.assert_allclose(
        up[2 * 3, 2 * 4], 0.75 * 0.75 * x[3, 4] + 0.75 * 0.25 * (x[2, 4] + x[3, 3]) + 0.0625 * x[2, 3], atol=1e-5
    )
    np.testing.assert_allclose(
        up[0, 0], 0.5625 * x[0, 0] + 0.1875 * (x[-1, 0] + x[0, -1]) + 0.0625 * x[-1, -1], atol=1e-5
    )
    np.testing.assert_allclose(downsample2(upsample2(x)).mean(), x.mean(), atol=1e-5)


# ---- a straightforward channels-first (NCHW) reference of the same network, with the same parameters ----


def _ref_conv(x, conv):  # x: (C, H, W)
    k = conv.weight.shape[0]
    p = k // 2
    xp = jnp.pad(x, ((0, 0), (p, p), (p, p)), mode="wrap")
    w = jnp.transpose(conv.weight, (3, 2, 0, 1))  # HWIO -> OIHW
    y = jax.lax.conv_general_dilated(xp[None], w, (1, 1), "VALID", dimension_numbers=("NCHW", "OIHW", "NCHW"))[0]
    return y + conv.bias[:, None, None]


def _ref_gn(x, gn):
    c, h, w = x.shape
    g = x.reshape(gn.groups, c // gn.groups, h, w)
    g = (g - g.mean(axis=(1, 2, 3), keepdims=True)) / jnp.sqrt(g.var(axis=(1, 2, 3), keepdims=True) + gn.eps)
    return g.reshape(c, h, w) * gn.weight[:, None, None] + gn.bias[:, None, None]


def _ref_block(x, b, emb):
    x = _ref_gn(_ref_conv(x, b.conv), b.norm)
    ss = jax.nn.silu(emb) @ b.film.weight + b.film.bias
    scale, shift = jnp.split(ss, 2)
    x = x * (1 + scale[:, None, None]) + shift[:, None, None]
    return jax.nn.sigmoid(x) if b.sigmoid else x * jax.nn.sigmoid(x)


def _ref_attn(x, a):
    if not hasattr(a, "qkv"):
        return x
    c, h, w = x.shape
    flat = _ref_gn(x, a.norm).reshape(c, h * w).T
    qkv = (flat @ a.qkv.weight + a.qkv.bias).reshape(h * w, 3, a.heads, a.head_dim)
    out = []
    for head in range(a.heads):
        q = jax.nn.softmax(qkv[:, 0, head], axis=-1) * a.head_dim**-0.5
        k = jax.nn.softmax(qkv[:, 1, head], axis=0)
        v = qkv[:, 2, head]
        out.append(q @ (k.T @ v))
    y = jnp.concatenate(out, axis=-1) @ a.out.weight + a.out.bias
    return x + y.T.reshape(c, h, w)


def _ref_resize(x, factor):
    c, h, w = x.shape
    return jax.image.resize(
        jnp.pad(x, ((0, 0), (2, 2), (2, 2)), mode="wrap"),
        (c, int((h + 4) * factor), int((w + 4) * factor)),
        "bilinear",
        antialias=False,
    )[:, int(2 * factor) : int(2 * factor) + int(h * factor), int(2 * factor) : int(2 * factor) + int(w * factor)]


def _reference_embedding(t, dim, encoding):
    k = np.arange(dim // 2)
    if encoding == "transformer":
        freqs = 10000.0 ** (-k / (dim // 2 - 1))
    else:  # periods 16 ... 1 time units, evenly spaced in log
        freqs = 2 * np.pi / (16.0 * (1.0 / 16.0) ** (k / (dim // 2 - 1)))
    return jnp.asarray(np.concatenate([np.sin(float(t) * freqs), np.cos(float(t) * freqs)]), jnp.float32)


def _reference_unet(m, t, z_chw):
    emb = _reference_embedding(t, m.config.widths[0], m.config.time_encoding)
    emb = jax.nn.silu(emb @ m.time_mlp[0].weight + m.time_mlp[0].bias) @ m.time_mlp[1].weight + m.time_mlp[1].bias
    x0 = _ref_block(z_chw, m.stem, emb)
    x, skips = x0, []
    for b, a, d in zip(m.down_blocks, m.down_attn, m.down_convs):
        x = _ref_attn(_ref_block(x, b, emb), a)
        skips.append(x)
        x = _ref_conv(_ref_resize(x, 0.5), d)
    x = _ref_attn(_ref_block(x, m.mid_block, emb), m.mid_attn)
    for u, b, a in zip(m.up_convs, m.up_blocks, m.up_attn):
        x = _ref_conv(_ref_resize(x, 2.0), u)
        x = _ref_attn(_ref_block(jnp.concatenate([x, skips.pop()], axis=0), b, emb), a)
    x = _ref_block(jnp.concatenate([x, x0], axis=0), m.head_block, emb)
    return _ref_conv(x, m.head)


@pytest.mark.parametrize(("attention", "encoding"), [(True, "transformer"), (False, "transformer"), (True, "octaves")])
def test_matches_nchw_reference(attention, encoding):
    m = _randomise_head(UNet(UNetConfig(12, (8, 16, 32), attention, time_encoding=encoding), key=jax.random.PRNGKey(0)))
    z = jax.random.normal(jax.random.PRNGKey(1), (16, 16, 12))
    ours = m(jnp.float32(1.5), z)
    ref = _reference_unet(m, jnp.float32(1.5), jnp.transpose(z, (2, 0, 1)))
    np.testing.assert_allclose(ours, jnp.transpose(ref, (1, 2, 0)), atol=1e-4, rtol=1e-4)


def test_time_encodings_closed_forms():
    """Octaves: periods 16, 8, 4, 2, 1 for ten dimensions, so at t = 4 the angles are pi/2, pi, 2 pi, 4 pi, 8 pi; the
    Transformer's: frequencies 1, 1e-1, ... 1e-4 for ten."""
    np.testing.assert_allclose(octave_embedding(jnp.float32(4.0), 10), [1, 0, 0, 0, 0, 0, -1, 1, 1, 1], atol=1e-5)
    np.testing.assert_allclose(octave_embedding(jnp.float32(0.0), 16), [0] * 8 + [1] * 8, atol=1e-7)
    t = 2.0
    freqs = np.array([1.0, 1e-1, 1e-2, 1e-3, 1e-4])
    want = np.concatenate([np.sin(t * freqs), np.cos(t * freqs)])
    np.testing.assert_allclose(sinusoidal_embedding(jnp.float32(t), 10), want, atol=1e-6)
    # over a process from t = -1 to 5 every octave frequency moves; only two of the Transformer's eight turn a radian
    ts = jnp.linspace(-1.0, 5.0, 25)
    moved = lambda f: np.ptp(np.stack([f(t, 16)[:8] for t in ts]), axis=0) > 0.84  # noqa: E731  (sin 1)
    assert moved(octave_embedding).all()
    assert moved(sinusoidal_embedding).sum() == 2


def test_time_encoding_is_read_from_a_config_and_defaults_to_the_transformers():
    """A run's config.json written before the field existed loads with the encoding it was trained with; an unknown
    name is a one-line error naming the field."""
    d = preset("rgb", "quick").to_dict()
    assert d["unet"]["time_encoding"] == "transformer"
    del d["unet"]["time_encoding"]
    assert TrainConfig.from_dict(d).unet.time_encoding == "transformer"
    d["unet"]["time_encoding"] = "octaves"
    assert TrainConfig.from_dict(d).unet == dataclasses.replace(preset("rgb", "quick").unet, time_encoding="octaves")
    d["unet"]["time_encoding"] = "fourier"
    want = "^field 'unet.time_encoding' must be one of transformer, octaves, got 'fourier'$"
    with pytest.raises(ConfigError, match=want):
        TrainConfig.from_dict(d).check()


def test_gradients_match_nchw_reference():
    """The custom convolution backward (fast inside loops) gives the same parameter gradients as autodiff of the
    plain reference."""
    m = _randomise_head(UNet(UNetConfig(12, (8, 16), True), key=jax.random.PRNGKey(0)))
    z = jax.random.normal(jax.random.PRNGKey(1), (8, 8, 12))
    target = jax.random.normal(jax.random.PRNGKey(2), (8, 8, 12))

    def ours(m):
        return jnp.sum(m(jnp.float32(0.2), z) * target)

    def ref(m):
        return jnp.sum(
            jnp.transpose(_reference_unet(m, jnp.float32(0.2), jnp.transpose(z, (2, 0, 1))), (1, 2, 0)) * target
        )

    g1 = eqx.filter_grad(ours)(m)
    g2 = eqx.filter_grad(ref)(m)
    for a, b in zip(jax.tree_util.tree_leaves(g1), jax.tree_util.tree_leaves(g2)):
        np.testing.assert_allclose(a, b, atol=1e-4, rtol=1e-3)


@pytest.mark.parametrize("argnums", [(0, 1), 0, 1])  # both; input only (fixed feature weights); weight only
@pytest.mark.parametrize("k", [1, 3, 5])
def test_conv_custom_vjp_matches_autodiff(k, argnums):
    x = jax.random.normal(jax.random.PRNGKey(0), (9 + k, 7 + k, 5))
    w = jax.random.normal(jax.random.PRNGKey(1), (k, k, 5, 4))

    def plain(x, w):
        return jax.lax.conv_general_dilated(x[None], w, (1, 1), "VALID", dimension_numbers=("NHWC", "HWIO", "NHWC"))[0]

    g = jax.random.normal(jax.random.PRNGKey(2), plain(x, w).shape)
    ours = jax.jit(jax.grad(lambda x, w: jnp.sum(conv_valid(x, w) * g), argnums=argnums))(x, w)
    ref = jax.grad(lambda x, w: jnp.sum(plain(x, w) * g), argnums=argnums)(x, w)
    for a, b in zip(jax.tree_util.tree_leaves(ours), jax.tree_util.tree_leaves(ref)):
        np.testing.assert_allclose(a, b, atol=1e-4, rtol=1e-4)


def test_conv_is_circular():
    c = Conv(3, 4, 3, key=jax.random.PRNGKey(0))
    x = jax.random.normal(jax.random.PRNGKey(1), (6, 6, 3))
    np.testing.assert_allclose(c(jnp.roll(x, 2, axis=1)), jnp.roll(c(x), 2, axis=1), atol=1e-5)
