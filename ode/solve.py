"""The ODE solve: adaptive Heun (2nd order, embedded Euler error), rtol = atol = 1e-2, exact gradients through the
solver's steps (diffrax's recursive checkpointing).

Inside jit a failed solve cannot raise; it returns ``ok = False`` and :func:`check_solve` turns that into a
:class:`StiffODEError` on the host, so a stiff field stops with a message instead of a hang or a NaN.

:func:`solve_kinetic` also integrates the field's kinetic energy, the integral over time of the mean squared
velocity (Finlay et al. 2020, "How to train your neural ODE"): as a training penalty it prefers straight,
constant-speed trajectories, which an adaptive solver crosses in few steps.
"""

from __future__ import annotations

from collections.abc import Callable

import diffrax
import jax.numpy as jnp
from jaxtyping import Array, Bool, Float, Int


class StiffODEError(RuntimeError):
    """The adaptive solver ran out of its step budget: the learned vector field has become stiff."""


def _diffeqsolve(term, y0, t0, t1, ts, rtol, atol, max_steps):
    return diffrax.diffeqsolve(
        diffrax.ODETerm(term),
        diffrax.Heun(),
        t0=jnp.asarray(t0, jnp.float32),
        t1=jnp.asarray(t1, jnp.float32),
        dt0=None,
        y0=y0,
        saveat=diffrax.SaveAt(t1=True) if ts is None else diffrax.SaveAt(ts=ts),
        stepsize_controller=diffrax.PIDController(rtol=rtol, atol=atol, pcoeff=0.0, icoeff=1.0, dcoeff=0.0),
        adjoint=diffrax.RecursiveCheckpointAdjoint(),
        max_steps=max_steps,
        throw=False,
    )


def solve(
    field: Callable[[Array, Array], Array],
    z0: Float[Array, "h w c"],
    t0: Float[Array, ""] | float,
    t1: Float[Array, ""] | float,
    *,
    ts: Float[Array, " n"] | None = None,
    rtol: float = 1e-2,
    atol: float = 1e-2,
    max_steps: int = 512,
) -> tuple[Float[Array, "... h w c"], Int[Array, ""], Bool[Array, ""]]:
    """Integrate dz/dt = field(t, z) from t0 to t1. Returns (z(t1), or z at every ``ts``; accepted+rejected steps; ok).

    Times are traced values: new times never recompile."""
    sol = _diffeqsolve(lambda t, y, args: field(t, y), z0, t0, t1, ts, rtol, atol, max_steps)
    ys = sol.ys[0] if ts is None else sol.ys
    return ys, sol.stats["num_steps"], sol.result == diffrax.RESULTS.successful


def solve_kinetic(
    field: Callable[[Array, Array], Array],
    z0: Float[Array, "h w c"],
    t0: Float[Array, ""] | float,
    t1: Float[Array, ""] | float,
    *,
    rtol: float = 1e-2,
    atol: float = 1e-2,
    max_steps: int = 512,
) -> tuple[Float[Array, "h w c"], Float[Array, ""], Int[Array, ""], Bool[Array, ""]]:
    """As :func:`solve` to t1, plus the kinetic energy: the integral from t0 to t1 of mean(field(t, z)^2)."""

    def term(t, y, args):
        v = field(t, y[0])
        return v, jnp.mean(jnp.square(v))

    sol = _diffeqsolve(term, (z0, jnp.zeros((), z0.dtype)), t0, t1, None, rtol, atol, max_steps)
    z1, energy = sol.ys
    return z1[0], energy[0], sol.stats["num_steps"], sol.result == diffrax.RESULTS.successful


def check_solve(ok, steps, max_steps: int, t0, t1) -> None:
    """Raise a clear error on the host when a solve did not finish."""
    if not bool(ok):
        raise StiffODEError(
            f"ODE solve from t={float(t0):.3f} to t={float(t1):.3f} stopped after {int(steps)} steps without "
            f"reaching t1 (step budget max_steps={max_steps}): the vector field is too stiff for "
            f"rtol/atol; lower the learning rate or resume from an earlier checkpoint"
        )
