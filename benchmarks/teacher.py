"""The zeroth-order model as the ODE's teacher (a prototype, not yet a training phase): fit a fresh field of an ODE
preset to a trained zeroth-order run's trajectory by per-pixel regression, then score the fitted ODE and the teacher
the way ``benchmarks/quality.py`` scores a run.

    python benchmarks/teacher.py DIRECT_RUN [--preset quick] [--iters 1200] [--lr 1e-3] [--size 32] [--times 10]
                                 [--save MODEL.eqx] [--json]

Each iteration draws one noise at ``--size``, solves the ODE's trajectory from it (the preset's warm-up and
solver) and compares its states with the teacher's for the same noise at t_S and at ``--times`` stratified random
times in [t_S, t_E] (one per stratum, so that no part of the process goes unsupervised): the mean squared error over
the latent channels with a meaning (svBRDF: the maps and the height; RGB: the image). Adam at ``--lr``; the flash
intensity (svBRDF) is the teacher's and is not fitted. Frames are sampled at the teacher's exemplar size with
sampling seed 1 (svBRDF: centre-flash renders), as in the quality table.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import sys
import time
from pathlib import Path

import equinox as eqx
import jax
import jax.numpy as jnp
import optax
from jaxtyping import Array, Float, PRNGKeyArray

sys.path.insert(0, str(Path(__file__).resolve().parent))
from quality import scores  # noqa: E402

from ndae.ode.config import TrainConfig, configured  # noqa: E402
from ndae.ode.dynamics import make_dynamics  # noqa: E402
from ndae.ode.exemplar import load_exemplar  # noqa: E402
from ndae.ode.features import WeightsSource, load_features  # noqa: E402
from ndae.ode.sample import LoadedRun, frame_times, load_run, sample_images  # noqa: E402
from ndae.pipeline.cli import _positive  # noqa: E402


def stratified_times(key: PRNGKeyArray, t_start: float, t_end: float, n: int) -> Float[Array, " n1"]:
    """t_S, then one uniform time in each of ``n`` equal strata of [t_S, t_end]: increasing, as the solver saves."""
    later = t_start + (t_end - t_start) * (jnp.arange(n) + jax.random.uniform(key, (n,))) / n
    return jnp.concatenate([jnp.full(1, t_start, later.dtype), later])


def fit(
    teacher: LoadedRun, cfg: TrainConfig, iters: int, lr: float, size: int, n_times: int, seed: int = 0
) -> tuple[eqx.Module, list]:
    """A fresh field of ``cfg`` (initialised from ``seed``; iterations draw from ``seed + 1``) fitted to
    ``teacher``'s trajectory; returns it (with the teacher's extra scalars) and the log (iteration, loss, solver
    steps, seconds)."""
    variant, dynamics = teacher.variant, make_dynamics(cfg)
    shown = variant.shown_channels(cfg)
    model = variant.init_model(cfg.unet, jax.random.PRNGKey(seed))
    model = eqx.tree_at(lambda m: m.extra, model, teacher.model.extra)
    trained = jax.tree_util.tree_map(eqx.is_inexact_array, model)
    trained = eqx.tree_at(lambda m: m.extra, trained, jax.tree_util.tree_map(lambda _: False, model.extra))
    params, static = eqx.partition(model, trained)  # the field only: the extra scalars stay the teacher's
    opt = optax.adam(lr)

    def loss(params, noise, ts):
        zs, steps, ok = dynamics.trajectory(eqx.combine(params, static), noise, cfg.t_warmup, ts, cfg.max_steps)
        target = jax.lax.stop_gradient(jax.vmap(lambda t: teacher.model(t, noise))(ts))
        return jnp.mean(jnp.square(zs[..., :shown] - target[..., :shown])), (steps, ok)

    @jax.jit
    def step(params, opt_state, key):
        nkey, tkey = jax.random.split(key)
        noise = variant.noise(nkey, size, cfg.unet.channels)
        ts = stratified_times(tkey, cfg.t_start, cfg.t_end, n_times)
        (value, (steps, ok)), grads = jax.value_and_grad(loss, has_aux=True)(params, noise, ts)
        updates, opt_state = opt.update(grads, opt_state, params)
        return optax.apply_updates(params, updates), opt_state, value, steps, ok

    opt_state, log, started, key = opt.init(params), [], time.perf_counter(), jax.random.PRNGKey(seed + 1)
    for i in range(iters):
        key, ikey = jax.random.split(key)
        params, opt_state, value, steps, ok = step(params, opt_state, ikey)
        if not bool(ok):
            raise RuntimeError(f"iteration {i}: the fitted field became too stiff ({int(steps)} solver steps)")
        log.append({"iter": i, "loss": float(value), "steps": int(steps), "s": round(time.perf_counter() - started, 1)})
    return eqx.combine(params, static), log


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("teacher", help="a trained zeroth-order run folder (e.g. ndae train --preset direct)")
    p.add_argument("--preset", default="quick", help="the ODE preset whose field, warm-up and solver are fitted")
    p.add_argument("--iters", type=_positive, default=1200)
    p.add_argument("--lr", type=float, default=1e-3)
    p.add_argument("--size", type=_positive, default=32, help="the noise's size while fitting (default 32)")
    p.add_argument("--times", type=_positive, default=10, help="stratified times per trajectory besides t_S")
    p.add_argument("--seed", type=int, default=0, help="the fitted field's initialisation (default 0)")
    p.add_argument("--save", help="write the fitted model here (equinox leaves)")
    p.add_argument("--json", action="store_true")
    a = p.parse_args()
    teacher = load_run(a.teacher)
    if teacher.config.order != 0:
        p.error(f"{a.teacher}: is an order-{teacher.config.order} run; the teacher must be zeroth-order (--order 0)")
    cfg = dataclasses.replace(configured(teacher.config.kind, a.preset), order=1)
    tic = time.perf_counter()
    model, log = fit(teacher, cfg, a.iters, a.lr, a.size, a.times, a.seed)
    fit_s = time.perf_counter() - tic
    if a.save:
        eqx.tree_serialise_leaves(a.save, model)
    student = dataclasses.replace(teacher, config=cfg, model=model)  # sampled as it was fitted
    features = load_features("auto", seed=0, quiet=True, weights=WeightsSource.from_environ(os.environ))
    t = teacher.config
    n = len(teacher.meta["exemplar_times"])
    exemplar = load_exemplar(teacher.meta["exemplar"], t.size, n, t.t_start, t.t_end).frames
    rows = []
    for name, run in (("teacher (zeroth order)", teacher), (f"ODE {a.preset} fitted to it", student)):
        frames, steps = sample_images(run, t.size, frame_times(t, n), seed=1)
        rows.append({"method": name, "solver_steps": steps, **scores(features, frames, exemplar)})
    rows[1].update(fit_s=round(fit_s, 1), final_loss=log[-1]["loss"], iters=a.iters)
    if a.json:
        print(json.dumps(rows, indent=2))
        return
    keys = ["time_order", "structure", "first_patch", "first_gradient_ratio", "change", "colour_path", "gram", "swd"]
    print(f"{Path(teacher.meta['exemplar']).stem}: fitted in {fit_s:.0f} s, final loss {log[-1]['loss']:.4g}")
    for r in rows:
        print(f"{r['method']:<28} " + " ".join(f"{k}={r[k]:.3g}" for k in keys) + f" steps={r['solver_steps']}")


if __name__ == "__main__":
    main()
