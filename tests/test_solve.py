"""The adaptive Heun solve: accuracy, gradients, the step budget, and circular equivariance through time."""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from ndae.ode.solve import StiffODEError, check_solve, solve
from ndae.ode.unet import UNet, UNetConfig


def test_linear_ode_matches_closed_form():
    z0 = jnp.linspace(-1, 1, 12).reshape(2, 2, 3)
    z1, steps, ok = solve(lambda t, z: -z, z0, 0.0, 2.0)
    assert bool(ok) and int(steps) > 2
    np.testing.assert_allclose(z1, z0 * np.exp(-2.0), atol=3e-2)  # tolerance 1e-2 per step


def test_time_dependent_field_and_saveat():
    ts = jnp.array([0.0, 0.5, 1.0])
    zs, _, ok = solve(lambda t, z: jnp.ones_like(z) * 2 * t, jnp.zeros((1, 1, 1)), 0.0, 1.0, ts=ts)
    assert bool(ok)
    np.testing.assert_allclose(zs[:, 0, 0, 0], ts**2, atol=1e-5)  # Heun integrates a linear-in-t field exactly


def test_zero_field_is_identity_and_cheap():
    m = UNet(UNetConfig(12, (8, 16), False), key=jax.random.PRNGKey(0))
    z0 = jax.random.normal(jax.random.PRNGKey(1), (8, 8, 12))
    z1, steps, ok = solve(m, z0, -1.0, 5.0)
    assert bool(ok) and int(steps) <= 4  # the step size may grow 10x per step
    np.testing.assert_array_equal(z1, z0)


def test_stiff_field_exceeds_budget_with_clear_error():
    z0 = jnp.ones((2, 2, 1))
    z1, steps, ok = solve(lambda t, z: -1e5 * z + jnp.sin(1e4 * t), z0, 0.0, 1.0, max_steps=16)
    assert not bool(ok)
    with pytest.raises(StiffODEError, match="max_steps=16"):
        check_solve(ok, steps, 16, 0.0, 1.0)


def test_gradient_through_solver_matches_finite_differences():
    def f(a):
        z1, _, _ = solve(
            lambda t, z: -a * z + jnp.sin(t), jnp.ones((1, 1, 1)), 0.0, 1.0, rtol=1e-6, atol=1e-6, max_steps=4096
        )
        return z1.sum()

    a = 0.7
    g = jax.grad(f)(a)
    fd = (f(a + 1e-3) - f(a - 1e-3)) / 2e-3
    np.testing.assert_allclose(g, fd, rtol=1e-3)


def test_solve_commutes_with_rolls():
    m = UNet(UNetConfig(12, (8, 16), True), key=jax.random.PRNGKey(0))
    m = eqx.tree_at(lambda m: m.head.weight, m, jax.random.normal(jax.random.PRNGKey(3), m.head.weight.shape) * 0.3)
    z0 = jax.random.normal(jax.random.PRNGKey(1), (16, 16, 12))
    a, _, _ = solve(m, jnp.roll(z0, (2, 6), (0, 1)), -1.0, 1.0)
    b, _, _ = solve(m, z0, -1.0, 1.0)
    assert float(jnp.abs(b - z0).max()) > 1e-2
    np.testing.assert_allclose(a, jnp.roll(b, (2, 6), (0, 1)), atol=1e-4)


def test_kinetic_energy_closed_forms():
    """Constant velocity c: energy c^2 (t1 - t0). Linear decay dz/dt = -z: mean(z0^2) (1 - e^{-2T}) / 2."""
    from ndae.ode.solve import solve_kinetic

    z0 = jnp.asarray(np.random.default_rng(0).normal(size=(4, 4, 2)), jnp.float32)
    z1, e, _, ok = solve_kinetic(lambda t, z: jnp.full_like(z, 0.5), z0, 0.0, 2.0, rtol=1e-6, atol=1e-6)
    assert bool(ok) and float(e) == pytest.approx(0.25 * 2.0, rel=1e-4)
    np.testing.assert_allclose(z1, z0 + 1.0, atol=1e-4)
    z1, e, _, ok = solve_kinetic(lambda t, z: -z, z0, 0.0, 1.0, rtol=1e-6, atol=1e-6)
    assert float(e) == pytest.approx(float(jnp.mean(z0**2)) * (1 - np.exp(-2.0)) / 2, rel=1e-3)
    np.testing.assert_allclose(z1, z0 * np.exp(-1.0), rtol=1e-3, atol=1e-4)


def test_one_pass_warmups_closed_forms_and_the_solve_after_them():
    """FirstOrder(warmup="euler" | "direct" | "seeded"): z(t_S) in one network pass from the noise at t_I (the
    straight line between them inside the warm-up), the adaptive solve from t_S on. "seeded" keeps the noise in the
    hidden channels (from ``shown`` on)."""
    from ndae.ode.dynamics import FirstOrder

    def field(t, z):
        return -0.7 * z + 0.1 * t

    z0 = jnp.ones((2, 2, 3))
    ts = jnp.array([-1.0, -0.5, 0.0, 2.0])
    seeded = field(-1.0, z0).at[..., 1:].add(z0[..., 1:])  # channel 0 shown, 1-2 hidden
    cases = (("euler", z0 + 1.0 * field(-1.0, z0)), ("direct", field(-1.0, z0)), ("seeded", seeded))
    for warmup, first in cases:
        dyn = FirstOrder(warmup=warmup, t_start=0.0, shown=1)
        zs, steps, ok = jax.jit(lambda z, d=dyn: d.trajectory(field, z, -1.0, ts, 64))(z0)
        assert bool(ok) and int(steps) > 1  # 1 pass + the adaptive solve 0..2
        np.testing.assert_allclose(zs[0], z0, atol=1e-6)
        np.testing.assert_allclose(zs[1], 0.5 * (z0 + first), atol=1e-6)
        np.testing.assert_allclose(zs[2], first, atol=1e-6)
        after, _, _ = solve(field, first, 0.0, 2.0)
        np.testing.assert_allclose(zs[3], after, atol=1e-6)
        # Alg. 1's warm-up segment (t0 = t_I) is the one pass; a segment from t_S on is the solver's
        advance = jax.jit(dyn.advance, static_argnums=0)
        z1, _, energy, steps, ok = advance(field, z0, jnp.float32(-1.0), jnp.float32(0.0))
        np.testing.assert_allclose(z1, first, atol=1e-6)
        assert int(steps) == 1 and bool(ok) and float(energy) == 0.0
        z1, _, _, steps, _ = advance(field, first, jnp.float32(0.0), jnp.float32(2.0))
        np.testing.assert_allclose(z1, after, atol=1e-6)
        # a warm-up-only trajectory ends at t_S without a solve
        zs, steps, _ = dyn.trajectory(field, z0, -1.0, jnp.array([-1.0, 0.0]), 64)
        np.testing.assert_allclose(zs[1], first, atol=1e-6)
        assert int(steps) == 1
