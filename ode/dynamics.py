"""How the trained network becomes a trajectory: the order of the model.

``FirstOrder`` is the paper's model: the network is the vector field of dz/dt = f(t, z), and a state is carried from
t0 to t1 by the adaptive solver. ``ZerothOrder`` is the supplement's comparison: the same network maps the noise and a
time straight to the state at that time, z(t) = f(t, noise), with no integration.

Both share one contract, so the trainer and the sampler never ask which one they hold:

- ``advance(model, carry, t0, t1) -> (z1, carry1, steps, ok)``: the state to supervise at t1, and what the next
  iteration of Alg. 1 continues from (first order: z1 itself; zeroth order: the same noise, which is how the refresh
  mechanism carries over: one noise image is supervised at R stratified times before it is redrawn);
- ``trajectory(model, z0, t0, ts) -> (zs, steps, ok)``: the states at every time of ``ts`` from the initial noise.

``steps`` counts solver steps (0 for zeroth order); ``ok`` is False when a solve ran out of its budget.
``has_warmup`` says whether a state exists before t_S (the warm-up from noise, which dynamics transfer replaces).
"""

from __future__ import annotations

from typing import ClassVar

import equinox as eqx
import jax
import jax.numpy as jnp
from jaxtyping import Array, Bool, Float, Int

from .solve import solve, solve_kinetic


class FirstOrder(eqx.Module):
    """dz/dt = f(t, z), integrated by adaptive Heun; ``kinetic > 0`` adds the kinetic-energy penalty's energy."""

    rtol: float = eqx.field(static=True, default=1e-2)
    atol: float = eqx.field(static=True, default=1e-2)
    max_steps: int = eqx.field(static=True, default=512)
    kinetic: bool = eqx.field(static=True, default=False)
    order: int = eqx.field(static=True, default=1)
    has_warmup: ClassVar[bool] = True

    def advance(
        self, model, carry: Float[Array, "h w c"], t0, t1
    ) -> tuple[Float[Array, "h w c"], Float[Array, "h w c"], Float[Array, ""], Int[Array, ""], Bool[Array, ""]]:
        """(z1, next carry, kinetic energy of the segment (0 without the penalty), solver steps, ok)."""
        kw = dict(rtol=self.rtol, atol=self.atol, max_steps=self.max_steps)
        if self.kinetic:
            z1, energy, steps, ok = solve_kinetic(model, carry, t0, t1, **kw)
        else:
            (z1, steps, ok), energy = solve(model, carry, t0, t1, **kw), jnp.zeros(())
        return z1, jax.lax.stop_gradient(z1), energy, steps, ok

    def trajectory(
        self, model, z0: Float[Array, "h w c"], t0, ts: Float[Array, " n"], max_steps: int
    ) -> tuple[Float[Array, "n h w c"], Int[Array, ""], Bool[Array, ""]]:
        return solve(model, z0, t0, ts[-1], ts=ts, rtol=self.rtol, atol=self.atol, max_steps=max_steps)


class ZerothOrder(eqx.Module):
    """z(t) = f(t, noise): the network's output at time t is the state itself (the supplement's "zeroth order")."""

    order: int = eqx.field(static=True, default=0)
    has_warmup: ClassVar[bool] = False

    def advance(self, model, carry: Float[Array, "h w c"], t0, t1):
        return model(t1, carry), carry, jnp.zeros(()), jnp.zeros((), jnp.int32), jnp.array(True)

    def trajectory(self, model, z0: Float[Array, "h w c"], t0, ts: Float[Array, " n"], max_steps: int):
        # one frame at a time: the network's activations for every frame at once would scale memory with the count
        zs = jax.lax.map(lambda t: model(t, z0), ts)
        return zs, jnp.zeros((), jnp.int32), jnp.array(True)


Dynamics = FirstOrder | ZerothOrder


def make_dynamics(cfg) -> Dynamics:
    """The model order a run config describes (``order``: 1 the paper's ODE, 0 the direct map)."""
    if cfg.order == 1:
        return FirstOrder(rtol=cfg.rtol, atol=cfg.atol, max_steps=cfg.max_steps, kinetic=cfg.kinetic > 0)
    if cfg.order == 0:
        return ZerothOrder()
    raise ValueError(f"unknown model order {cfg.order} (1: the ODE, 0: the direct map)")
