"""The CPU fast paths (issue: performance) compute exactly what the straightforward code computes.

Each fast path has a plain reference here: the NumPy-callback sort against ``jnp.sort`` (values and gradients,
jitted and vmapped, ties included, and a large array on one core), and the whole SWD texture loss (VGG-19-shaped and
fallback features, which use the custom-VJP convolution) against the same loss written with ``jnp.sort`` and XLA's
own convolution and autodiff.
The convolution itself is compared with autodiff in test_unet.py.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from conftest import run_on_one_core

from ndae.ode import features as features_mod
from ndae.ode import losses as losses_mod
from ndae.ode.features import random_multiscale, vgg19_random
from ndae.ode.layers import _conv_valid
from ndae.ode.sorting import sort_last


@pytest.mark.parametrize("shape", [(7,), (3, 50), (2, 4, 33)])
def test_sort_matches_jnp_sort_values_and_gradients(shape):
    x = jax.random.normal(jax.random.PRNGKey(0), shape)
    g = jax.random.normal(jax.random.PRNGKey(1), shape)
    np.testing.assert_array_equal(sort_last(x), jnp.sort(x, axis=-1))
    np.testing.assert_array_equal(jax.jit(sort_last)(x), jnp.sort(x, axis=-1))
    ref = jax.grad(lambda x: jnp.sum(jnp.sort(x, axis=-1) * g))(x)
    ours = jax.jit(jax.grad(lambda x: jnp.sum(sort_last(x) * g)))(x)
    np.testing.assert_array_equal(ours, ref)
    # the gradient is a permutation of the cotangent: every entry of g appears exactly once
    np.testing.assert_array_equal(np.sort(np.ravel(ours)), np.sort(np.ravel(g)))


def test_sort_vmapped_and_second_input_unperturbed():
    xb = jax.random.normal(jax.random.PRNGKey(2), (5, 3, 40))
    yb = jax.random.normal(jax.random.PRNGKey(3), (5, 3, 40))
    f_ref = lambda x, y: jnp.sum(jnp.square(jnp.sort(x, axis=-1) - jnp.sort(y, axis=-1)))
    f_ours = lambda x, y: jnp.sum(jnp.square(sort_last(x) - sort_last(y)))
    np.testing.assert_allclose(jax.vmap(jax.grad(f_ours))(xb, yb), jax.vmap(jax.grad(f_ref))(xb, yb), rtol=1e-6)
    np.testing.assert_allclose(jax.jit(jax.vmap(f_ours))(xb, yb), jax.vmap(f_ref)(xb, yb), rtol=1e-6)


def test_sort_ties_give_a_valid_gradient():
    x = jnp.array([[1.0, 0.0, 1.0, 0.0, 2.0]])
    g = jnp.array([[1.0, 2.0, 3.0, 4.0, 5.0]])
    ours = np.asarray(jax.grad(lambda x: jnp.sum(sort_last(x) * g))(x))[0]
    # sorted = [0, 0, 1, 1, 2]: the two zeros share cotangents 1, 2; the ones 3, 4; the two gets 5
    assert sorted(ours[[1, 3]]) == [1.0, 2.0] and sorted(ours[[0, 2]]) == [3.0, 4.0] and ours[4] == 5.0


_ONE_CORE_SORT = """
import jax, jax.numpy as jnp
from ndae.ode.sorting import sort_last
x = jax.random.normal(jax.random.PRNGKey(0), (64, 65536))  # 16 MiB: pure_callback's operand copy went async
print(bool((jax.jit(lambda x: sort_last(2 * x))(x) == jnp.sort(2 * x, axis=-1)).all()))
print(bool((jax.jit(jax.vmap(sort_last))(x[None]) == jnp.sort(x, axis=-1)[None]).all()))
"""


def test_sort_of_a_large_array_finishes_on_one_core():
    """A process that may use one CPU sorts a 16 MiB array through the callback (pure_callback waited forever)."""
    assert run_on_one_core(_ONE_CORE_SORT).stdout.split() == ["True", "True"]


@pytest.fixture
def reference_paths(monkeypatch):
    """Switch the loss to the straightforward code: jnp.sort and XLA's own convolution (and its autodiff)."""

    def use():
        monkeypatch.setattr(losses_mod, "sort_last", lambda x: jnp.sort(x, axis=-1))
        monkeypatch.setattr(features_mod, "conv_valid", _conv_valid)

    return use


@pytest.mark.parametrize("net", ["vgg", "fallback"])
def test_texture_loss_and_gradient_match_reference(net, reference_paths):
    feats = vgg19_random(width_divisor=8) if net == "vgg" else random_multiscale(0)
    x = jax.random.uniform(jax.random.PRNGKey(0), (32, 32, 3))
    y = jax.random.uniform(jax.random.PRNGKey(1), (32, 32, 3))
    key = jax.random.PRNGKey(2)
    loss = lambda x: losses_mod.sliced_wasserstein(feats(x), feats(y), key)
    value, grad = jax.jit(jax.value_and_grad(loss))(x)
    reference_paths()
    ref_value, ref_grad = jax.value_and_grad(loss)(x)
    assert float(value) > 0
    np.testing.assert_allclose(value, ref_value, rtol=1e-5)
    np.testing.assert_allclose(grad, ref_grad, rtol=1e-3, atol=1e-6 * float(jnp.abs(ref_grad).max()))
