"""Texture distances and penalties: exact values on small cases, invariances, and sensitivity."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from ndae.ode.losses import (
    gram,
    gram_loss,
    highlight,
    mean_colour,
    palette,
    quadrants,
    range_penalty_l1,
    range_penalty_l2,
    sliced_wasserstein,
    sliced_wasserstein_layer,
    sliced_wasserstein_quadrants,
)


def test_swd_zero_for_same_distribution_and_permutation_invariant():
    key = jax.random.PRNGKey(0)
    x = jax.random.normal(key, (8, 8, 5))
    perm = jax.random.permutation(jax.random.PRNGKey(1), 64)
    xp = x.reshape(64, 5)[perm].reshape(8, 8, 5)
    assert float(sliced_wasserstein_layer(x, x, key)) == 0.0
    assert float(sliced_wasserstein_layer(x, xp, key)) < 1e-10


def test_swd_one_dimensional_closed_form():
    """1 channel: the only direction is +-1, so SWD = mean squared difference of sorted values."""
    x = jnp.array([3.0, 1.0, 2.0, 0.0]).reshape(2, 2, 1)
    y = jnp.array([10.0, 11.0, 12.0, 13.0]).reshape(2, 2, 1)
    np.testing.assert_allclose(sliced_wasserstein_layer(x, y, jax.random.PRNGKey(0)), 100.0, rtol=1e-6)


def test_swd_resamples_different_pixel_counts():
    x = jnp.arange(4.0).reshape(2, 2, 1)
    y = jnp.repeat(jnp.repeat(jnp.arange(4.0).reshape(2, 2), 2, 0), 2, 1)[..., None]  # 16 px, same distribution
    assert float(sliced_wasserstein_layer(x, jnp.sort(y.ravel()).reshape(4, 4, 1), jax.random.PRNGKey(0))) < 1e-10


def test_swd_grows_with_shift():
    x = jax.random.normal(jax.random.PRNGKey(0), (8, 8, 4))
    d1 = float(sliced_wasserstein([x], [x + 0.1], jax.random.PRNGKey(3)))
    d2 = float(sliced_wasserstein([x], [x + 1.0], jax.random.PRNGKey(3)))
    assert 0 < d1 < d2


def test_the_quadrant_swd_sees_a_layout_the_whole_frame_swd_does_not():
    """One channel, a frame half 0 and half 1 against a target with the same values mixed: the pooled distributions
    are equal (whole-frame SWD 0), while each quadrant is all 0 or all 1 against the target's half-and-half, so half
    of its sorted values are off by 1 (quadrant SWD 0.5)."""
    x = jnp.concatenate([jnp.zeros((4, 8, 1)), jnp.ones((4, 8, 1))], axis=0)
    y = (jnp.indices((8, 8)).sum(axis=0) % 2).astype(jnp.float32)[..., None]
    key = jax.random.PRNGKey(0)
    assert float(sliced_wasserstein([x], [y], key)) == 0.0
    np.testing.assert_allclose(sliced_wasserstein_quadrants([x], [y], key), 0.5, rtol=1e-6)
    # the same layout in every quadrant (the frame tiled from one 4x4 piece of the mix) passes both
    tiled = jnp.tile(y[:4, :4], (2, 2, 1))
    assert float(sliced_wasserstein_quadrants([tiled], [y], key)) == 0.0


def test_the_quadrant_swd_compares_small_layers_whole():
    """Layers under 8 pixels on a side are not split: there the quadrant SWD is the SWD."""
    xs = [jax.random.normal(jax.random.PRNGKey(i), (s, s, 4)) for i, s in enumerate((16, 4))]
    ys = [jax.random.normal(jax.random.PRNGKey(9 + i), x.shape) for i, x in enumerate(xs)]
    assert [q.shape for q in quadrants(xs[0])] == [(8, 8, 4)] * 4 and [q.shape for q in quadrants(xs[1])] == [(4, 4, 4)]
    key = jax.random.PRNGKey(3)
    k16, k4 = jax.random.split(key, 2)
    whole4 = float(sliced_wasserstein_layer(xs[1], ys[1], k4))
    split16 = np.mean([float(sliced_wasserstein_layer(q, ys[0], k16)) for q in quadrants(xs[0])])
    np.testing.assert_allclose(sliced_wasserstein_quadrants(xs, ys, key), (split16 + whole4) / 2, rtol=1e-5)


def test_gram_values():
    f = jnp.array([[1.0, 0.0], [0.0, 2.0]]).reshape(1, 2, 2)
    np.testing.assert_allclose(gram(f), [[0.5, 0.0], [0.0, 2.0]])
    assert float(gram_loss([f], [f])) == 0.0
    np.testing.assert_allclose(
        gram_loss([f], [2 * f]), np.mean(np.square(3 * np.array([[0.5, 0], [0, 2.0]]))), rtol=1e-6
    )


def test_penalties():
    x = jnp.array([-0.5, 0.2, 1.5, 1.0])
    np.testing.assert_allclose(range_penalty_l1(x), (0.5 + 0.5) / 4)
    np.testing.assert_allclose(range_penalty_l2(x), (0.5**2 + 0.5**2) / 4, rtol=1e-5)
    assert float(range_penalty_l1(jnp.array([0.0, 0.5, 1.0]))) == 0.0


def test_mean_colour_sees_only_the_mean():
    x = jax.random.uniform(jax.random.PRNGKey(0), (8, 8, 3))
    shuffled = jax.random.permutation(jax.random.PRNGKey(1), x.reshape(-1, 3)).reshape(4, 16, 3)
    np.testing.assert_allclose(mean_colour(x, shuffled), 0.0, atol=1e-10)  # any arrangement, any size
    np.testing.assert_allclose(mean_colour(x, x + jnp.array([0.1, -0.2, 0.0])), 0.05, rtol=1e-5)


def test_palette_sees_the_colours_and_not_their_arrangement():
    key = jax.random.PRNGKey(2)
    x = jax.random.uniform(jax.random.PRNGKey(0), (8, 8, 3))
    shuffled = jax.random.permutation(jax.random.PRNGKey(1), x.reshape(-1, 3)).reshape(8, 8, 3)
    np.testing.assert_allclose(palette(x, shuffled, key), 0.0, atol=1e-10)
    # black and white against grey: the same mean colour, none of the same colours
    black_white = jnp.concatenate([jnp.zeros((4, 8, 3)), jnp.ones((4, 8, 3))])
    grey = jnp.full((8, 8, 3), 0.5)
    assert float(mean_colour(black_white, grey)) == 0.0
    dirs = jax.random.normal(key, (3, 3))
    dirs = dirs / jnp.linalg.norm(dirs, axis=0, keepdims=True)  # the SWD's three unit directions
    np.testing.assert_allclose(palette(black_white, grey, key), jnp.mean(jnp.square(0.5 * dirs.sum(0))), rtol=1e-5)


def test_highlight_is_the_squared_excess_of_brightness_over_the_targets_brightest():
    y = jnp.concatenate([jnp.full((4, 8, 3), 0.2), jnp.full((4, 8, 3), 0.5)]).at[0, 0].set(jnp.array([0.3, 0.3, 1.2]))
    assert float(highlight(y, y)) == 0.0  # its brightest pixel: (0.3 + 0.3 + 1.2) / 3 = 0.6
    assert float(highlight(jnp.full((8, 8, 3), 0.55), y)) == 0.0
    assert float(highlight(jnp.full((8, 8, 3), 0.2).at[..., 2].set(0.9), y)) == 0.0  # a colour, not a glint
    glint = jnp.full((8, 8, 3), 0.3).at[3, 3].set(1.0)  # one white pixel, 0.4 brighter than the brightest
    assert float(highlight(glint, y)) == pytest.approx(0.16 / 64, rel=1e-5)


def test_the_rgb_loss_adds_the_mean_colour_term_at_its_weight():
    from ndae.ode.features import random_multiscale
    from ndae.ode.projection import Model, RGBVariant

    feats = random_multiscale(min_size=4)
    target = jax.random.uniform(jax.random.PRNGKey(0), (16, 16, 3), minval=0.2, maxval=0.8)
    z = jnp.concatenate([(target + jnp.array([0.1, -0.05, 0.0])) * 2.0 - 1.0, jnp.zeros((16, 16, 9))], axis=-1)
    key, model = jax.random.PRNGKey(1), Model(None, {})
    paper = RGBVariant(feats).loss("global", model, z, target, key)
    weighted = RGBVariant(feats, colour_weight=2.0).loss("global", model, z, target, key)
    np.testing.assert_allclose(weighted - paper, 2.0 * (0.1**2 + 0.05**2), rtol=1e-4)
