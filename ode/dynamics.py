"""How the trained network becomes a trajectory: the order of the model.

``FirstOrder`` is the paper's model: the network is the vector field of dz/dt = f(t, z), and a state is carried from
t0 to t1 by the adaptive solver. ``ZerothOrder`` is the supplement's comparison: the same network maps the noise and a
time straight to the state at that time, z(t) = f(t, noise), with no integration.

Both share one contract, so the trainer and the sampler never ask which one they hold:

- ``advance(model, carry, t0, t1) -> (z1, carry1, steps, ok)``: the state to supervise at t1, and what the next
  iteration of Alg. 1 continues from (first order: z1 itself; zeroth order: the same noise, which is how the refresh
  mechanism carries over: one noise image is supervised at R stratified times before it is redrawn);
- ``trajectory(model, z0, t0, ts) -> (zs, steps, ok)``: the states at every time of ``ts`` from the initial noise.

``steps`` counts solver steps (0 for zeroth order; a one-pass warm-up counts as 1); ``ok`` is False when a solve ran
out of its budget.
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
    """dz/dt = f(t, z), integrated by adaptive Heun; ``kinetic > 0`` adds the kinetic-energy penalty's energy.

    ``warmup`` says how the state at t_S comes from the noise at t_I: ``"solve"`` integrates the field over
    [t_I, t_S] (the paper's); ``"euler"`` takes one explicit Euler step of it, z(t_S) = z(t_I) + (t_S - t_I) f(t_I,
    z(t_I)); ``"direct"`` takes the network's output at t_I as the state, z(t_S) = f(t_I, z(t_I)) (the zeroth-order
    model's first frame); ``"seeded"`` is ``"direct"`` with the noise kept in the hidden channels (those from
    ``shown`` on, which the appearance is not made of), z(t_S) = f(t_I, z(t_I)) + hidden(z(t_I)): the first frame
    is as clean, but the process starts from a state that still holds random seeds at every pixel, as the solved
    warm-up's does, instead of an almost uniform one whose growth favours frame-sized patterns. The one-pass
    warm-ups cost one network pass where the adaptive solver takes most of its steps learning to denoise; the
    process t >= t_S is the ODE in all of them. Their warm-up states are the straight line from the noise to
    z(t_S)."""

    rtol: float = eqx.field(static=True, default=1e-2)
    atol: float = eqx.field(static=True, default=1e-2)
    max_steps: int = eqx.field(static=True, default=512)
    kinetic: bool = eqx.field(static=True, default=False)
    warmup: str = eqx.field(static=True, default="solve")
    t_start: float = eqx.field(static=True, default=0.0)
    shown: int = eqx.field(static=True, default=3)
    order: int = eqx.field(static=True, default=1)
    has_warmup: ClassVar[bool] = True

    def _start(self, model, z0: Float[Array, "h w c"], t0) -> Float[Array, "h w c"]:
        """The state at t_S from the noise at t0 = t_I, in one network pass (``warmup`` "euler", "direct", "seeded")."""
        t0 = jnp.asarray(t0, jnp.float32)
        out = model(t0, z0)
        if self.warmup == "euler":
            return z0 + (self.t_start - t0) * out
        if self.warmup == "seeded":
            return out + jnp.where(jnp.arange(z0.shape[-1]) >= self.shown, z0, 0.0)
        return out

    def _solve(self, model, carry, t0, t1):
        kw = dict(rtol=self.rtol, atol=self.atol, max_steps=self.max_steps)
        if self.kinetic:
            z1, energy, steps, ok = solve_kinetic(model, carry, t0, t1, **kw)
        else:
            (z1, steps, ok), energy = solve(model, carry, t0, t1, **kw), jnp.zeros(())
        return z1, energy, steps.astype(jnp.int32), ok

    def advance(
        self, model, carry: Float[Array, "h w c"], t0, t1
    ) -> tuple[Float[Array, "h w c"], Float[Array, "h w c"], Float[Array, ""], Int[Array, ""], Bool[Array, ""]]:
        """(z1, next carry, kinetic energy of the segment (0 without the penalty, and for a one-pass warm-up),
        solver steps, ok)."""
        if self.warmup == "solve":
            z1, energy, steps, ok = self._solve(model, carry, t0, t1)
        else:
            # Alg. 1's warm-up segment is the one from t_I (to t_S); every other starts at or after t_S

            def start(c):
                return self._start(model, c, t0), jnp.zeros(()), jnp.int32(1), jnp.array(True)

            def process(c):
                return self._solve(model, c, t0, t1)

            z1, energy, steps, ok = jax.lax.cond(t0 < self.t_start, start, process, carry)
        return z1, jax.lax.stop_gradient(z1), energy, steps, ok

    def trajectory(
        self, model, z0: Float[Array, "h w c"], t0: float, ts: Float[Array, " n"], max_steps: int
    ) -> tuple[Float[Array, "n h w c"], Int[Array, ""], Bool[Array, ""]]:
        kw = dict(rtol=self.rtol, atol=self.atol, max_steps=max_steps)
        if self.warmup == "solve" or t0 >= self.t_start:
            return solve(model, z0, t0, ts[-1], ts=ts, **kw)
        z_start = self._start(model, z0, t0)
        after = jnp.maximum(ts, self.t_start)
        zs, steps, ok = solve(model, z_start, self.t_start, after[-1], ts=after, **kw)
        w = jnp.clip((ts - t0) / (self.t_start - t0), 0.0, 1.0)[:, None, None, None]
        warm = (1 - w) * z0 + w * z_start
        return jnp.where((ts < self.t_start)[:, None, None, None], warm, zs), steps + 1, ok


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
    from .projection import VARIANTS

    if cfg.order == 1:
        return FirstOrder(
            rtol=cfg.rtol,
            atol=cfg.atol,
            max_steps=cfg.max_steps,
            kinetic=cfg.kinetic > 0,
            warmup=cfg.warmup,
            t_start=cfg.t_start,
            shown=VARIANTS[cfg.kind].shown_channels(cfg),
        )
    if cfg.order == 0:
        return ZerothOrder()
    raise ValueError(f"unknown model order {cfg.order} (1: the ODE, 0: the direct map)")
