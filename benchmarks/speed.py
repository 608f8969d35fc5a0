"""Training and synthesis speed of the paper networks (RGB, svBRDF) on this machine.

Per size: median seconds of a refresh iteration (noise at t_I -> t_S) and a generation iteration (t_S -> t_S + 1),
per loss (RGB: global; svBRDF: init and local, at crop size with 2x frames and the paper's 36 crops), solver steps
and network evaluations (NFE), compile time (first call minus a later one), peak resident memory of a fresh process,
the operations XLA's cost analysis counts for the iteration (NFE x UNet forward+backward + the loss's value and
gradient) and how far the time is from this CPU's limit (those GFLOP at the rate of a 2048^3 matmul measured in the
same run); and whole-trajectory synthesis (t_I..t_E, 100 frames) with frames per second and NFE per frame.

Fields: ``fresh`` (the zero head of a new network: fewest steps), ``realistic`` (the head scaled so a trajectory
takes 15-20 steps), or a trained run's checkpoint with ``--run``. ``--naive`` adds training rows for the first field
computed the straightforward way (XLA's own convolution gradients and ``jnp.sort``), the
baseline this project's fast paths are measured against in the same run. The last table puts the fresh-field rows
next to measured figures for the authors' implementation on a machine like this one (2 cores), and its targets.
Each configuration runs in its own process so that peak memory is its own.

    python benchmarks/speed.py [--kind rgb|svbrdf] [--sizes 32 64 128] [--synth 128 256 512] [--run RUN]
                               [--fields fresh realistic] [--features vgg19-shape|fallback] [--naive] [--json]

Features: ``vgg19-shape`` (default) is VGG-19 with random weights of its shapes: what a pretrained VGG-19 costs
(the weights cannot be downloaded here; timing does not depend on them). ``fallback`` times the offline fallback.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import resource
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

REALISTIC_HEAD_SCALE = float(os.environ.get("NDAE_BENCH_HEAD_SCALE", "3.0"))  # 17 steps per -1..5 trajectory here


def _features(mode: str):
    from ndae.ode.features import load_features, vgg19_random

    return load_features("random") if mode == "fallback" else vgg19_random()


@contextlib.contextmanager
def _naive_paths():
    """The straightforward code the fast paths replace: XLA's own convolution autodiff and jnp.sort."""
    import jax.numpy as jnp

    from ndae import ode
    from ndae.ode import features, layers, losses  # noqa: F401 (the submodules are patched through ode)

    saved = ode.layers.conv_valid, ode.features.conv_valid, ode.losses.sort_last
    ode.layers.conv_valid = ode.features.conv_valid = ode.layers._conv_valid
    ode.losses.sort_last = lambda x: jnp.sort(x, axis=-1)
    try:
        yield
    finally:
        ode.layers.conv_valid, ode.features.conv_valid, ode.losses.sort_last = saved


def _model(kind: str, field: str, run: str | None, features: str = "vgg19-shape"):
    import equinox as eqx
    import jax

    from ndae.ode.config import preset
    from ndae.ode.projection import make_variant

    cfg = preset(kind, "paper")
    variant = make_variant(cfg, _features(features))
    if run:
        from ndae.ode.sample import load_run

        loaded = load_run(run, features=variant.features)
        return loaded.config, loaded.variant, loaded.model
    model = variant.init_model(cfg.unet, jax.random.PRNGKey(0))
    if field == "realistic":
        w = (
            jax.random.normal(jax.random.PRNGKey(1), model.field.head.weight.shape)
            * REALISTIC_HEAD_SCALE
            / cfg.unet.widths[0] ** 0.5
        )
        model = eqx.tree_at(lambda m: m.field.head.weight, model, w)
    return cfg, variant, model


def _timed(f, n=3):
    import jax

    t = time.perf_counter()
    out = jax.block_until_ready(f())
    first = time.perf_counter() - t
    times = []
    for _ in range(n):
        t = time.perf_counter()
        out = jax.block_until_ready(f())
        times.append(time.perf_counter() - t)
    times.sort()
    return first, times[len(times) // 2], out


def _gflop(fn, *args) -> float:
    """What XLA's cost analysis counts for one call of ``fn`` (loops' bodies once)."""
    import jax

    cost = jax.jit(fn).lower(*args).compile().cost_analysis()
    cost = cost[0] if isinstance(cost, (list, tuple)) else cost
    return float(cost.get("flops", 0.0)) / 1e9


def _matmul_gflops() -> float:
    """This CPU's practical limit: GFLOP/s of a 2048^3 float32 matmul (median of 5)."""
    import jax

    a = jax.random.normal(jax.random.PRNGKey(0), (2048, 2048))
    f = jax.jit(lambda a: a @ a)
    _, med, _ = _timed(lambda: f(a), n=5)
    return 2 * 2048**3 / med / 1e9


def _nfe(steps: int) -> int:
    return 2 * steps + 2  # Heun: 2 evaluations per (accepted or rejected) step, plus the initial step-size selection


def _iteration_gflop(variant, model, loss: str, z, target) -> tuple[float, float]:
    """(UNet forward+backward, loss value+gradient) GFLOP, counted as for the baseline: the straightforward code's
    operations
    (the fast paths do the same work in other ways), the loss with respect to the state and the model's own scalars,
    an svBRDF loss as one crop (or shuffle) times the number of crops."""
    import dataclasses

    import equinox as eqx
    import jax
    import jax.numpy as jnp

    params, static = eqx.partition(model, eqx.is_inexact_array)

    def field_vjp(p, z):
        out, vjp = jax.vjp(lambda p, z: eqx.combine(p, static)(jnp.float32(0.5), z), p, z)
        return vjp(out)

    crops = getattr(variant, "crops", 1)
    one = dataclasses.replace(variant, crops=1) if crops > 1 else variant
    loss_grad = jax.value_and_grad(
        lambda p, z: one.loss(loss, eqx.combine(p, static), z, target, jax.random.PRNGKey(3)), argnums=(0, 1)
    )
    with _naive_paths():
        return _gflop(field_vjp, params, z), crops * _gflop(loss_grad, params, z)


def one_train(kind: str, size: int, field: str, run: str | None, features: str) -> dict:
    import dataclasses

    import jax
    import jax.numpy as jnp

    from ndae.ode.dynamics import make_dynamics
    from ndae.ode.projection import make_variant
    from ndae.ode.train import make_optimizer, make_train_step, state_template

    cfg, variant, model = _model(kind, field, run, features)
    if kind == "svbrdf":  # ``size`` is the crop (ODE) size; frames are twice as large, as in the paper
        cfg = dataclasses.replace(cfg, size=2 * size, crop=size)
        variant = make_variant(cfg, variant.features)
    else:
        cfg = dataclasses.replace(cfg, size=size)
    opt = make_optimizer(cfg.lr)
    opt_state = state_template(variant, cfg, opt)["opt_state"]
    step = make_train_step(opt, cfg, make_dynamics(cfg))
    z = jax.random.normal(jax.random.PRNGKey(0), (size, size, cfg.unet.channels))
    target = jax.random.uniform(jax.random.PRNGKey(1), (cfg.size, cfg.size, 3))
    row = {"what": "train", "kind": kind, "size": size, "field": field}
    for loss in ("global",) if kind == "rgb" else ("init", "local"):
        unet_gflop, loss_gflop = _iteration_gflop(variant, model, loss, z, target)
        for name, (t0, t1) in {"refresh": (cfg.t_warmup, cfg.t_start), "generation": (0.0, 1.0)}.items():

            def call(loss=loss, t0=t0, t1=t1):
                key = jax.random.PRNGKey(2)
                return step(variant, loss, model, opt_state, z, jnp.float32(t0), jnp.float32(t1), target, key)

            first, med, out = _timed(call)
            key, steps = f"{loss}_{name}", int(out[4])
            row[f"{key}_s"], row[f"{key}_steps"], row[f"{key}_nfe"] = round(med, 4), steps, _nfe(steps)
            row[f"{key}_compile_s"] = round(first - med, 2)
            row[f"{key}_gflop"] = round(_nfe(steps) * unet_gflop + loss_gflop, 1)
        row[f"{loss}_unet_gflop"], row[f"{loss}_loss_gflop"] = round(unet_gflop, 2), round(loss_gflop, 2)
    row["peak_rss_gb"] = round(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1e6, 2)
    row["features"] = variant.features.info["features"]
    row["matmul_gflops"] = round(_matmul_gflops(), 1)
    return row


def one_synth(kind: str, size: int, field: str, run: str | None, features: str) -> dict:
    import jax
    import numpy as np

    from ndae.ode.dynamics import make_dynamics
    from ndae.ode.sample import _trajectory

    cfg, variant, model = _model(kind, field, run)
    times = jax.numpy.asarray(np.linspace(cfg.t_start, cfg.t_end, 100).astype(np.float32))
    z0 = jax.random.normal(jax.random.PRNGKey(0), (size, size, cfg.unet.channels))
    first, med, out = _timed(lambda: _trajectory(make_dynamics(cfg), model, z0, cfg.t_warmup, times, 8192), n=1)
    steps = int(out[1])
    return {
        "what": "synth",
        "kind": kind,
        "size": size,
        "field": field,
        "seconds": round(med, 3),
        "compile_s": round(first - med, 2),
        "steps": steps,
        "fps": round(100 / med, 1),
        "nfe_per_frame": round(_nfe(steps) / 100, 2),
        "peak_rss_gb": round(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1e6, 2),
    }


def _field(r) -> str:
    return r["field"] + (" (naive paths)" if r.get("naive") else "")


def _losses(r) -> list[str]:
    return ["global"] if r["kind"] == "rgb" else ["init", "local"]


def _train_cells(r):
    cells = [f"{r['kind']} {r['size']}^2", _field(r)]
    for loss in _losses(r):
        k = f"{loss}_refresh", f"{loss}_generation"
        floor = max(r[f"{x}_gflop"] / r["matmul_gflops"] for x in k)
        cells += [
            f"{loss}: {r[k[0] + '_s']} / {r[k[1] + '_s']}",
            f"{r[k[0] + '_steps']}/{r[k[0] + '_nfe']} / {r[k[1] + '_steps']}/{r[k[1] + '_nfe']}",
            f"{r[k[0] + '_gflop']} / {r[k[1] + '_gflop']}",
            f"{max(r[x + '_s'] for x in k) / floor:.1f}x",
        ]
    return cells + [r[f"{_losses(r)[0]}_refresh_compile_s"], r["peak_rss_gb"], r["features"]]


_TABLES = {
    "train": (
        "training iteration: median seconds of 3 after the first call (refresh / generation), solver steps/NFE, "
        "GFLOP counted by XLA, time / (GFLOP at this CPU's matmul rate)",
        "kind, ODE size | field | per loss: seconds | steps/NFE | GFLOP | x limit | compile s | peak RSS GB | features",
        _train_cells,
    ),
    "synth": (
        "whole trajectory t_I..t_E, 100 frames",
        "kind, size | field | seconds | steps | frames/s | NFE/frame | compile s | peak RSS GB",
        lambda r: [
            f"{r['kind']} {r['size']}^2",
            _field(r),
            r["seconds"],
            r["steps"],
            r["fps"],
            r["nfe_per_frame"],
            r["compile_s"],
            r["peak_rss_gb"],
        ],
    ),
}

# Measured figures for the authors' implementation on a machine like this one (2 cores, jax 0.10.2, VGG-19,
# fresh field, median after warm-up), and its targets: (what, kind, size, row key) -> (baseline, target).
BASELINE = {
    ("training iteration s", "rgb", 128, "global"): (27.7, 5.0),
    ("training iteration s", "rgb", 64, "global"): (8.5, None),
    ("training iteration s", "rgb", 32, "global"): (2.2, 0.4),
    ("training iteration s", "svbrdf", 128, "init"): (90.0, None),
    ("training iteration s", "svbrdf", 128, "local"): (135.0, 25.0),
    ("first call s", "rgb", 128, "global"): (72.0, 30.0),
    ("peak memory GB", "rgb", 128, "global"): (2.7, 2.7),
    ("peak memory GB", "svbrdf", 128, "local"): (5.6, 5.6),
    ("trajectory s", "rgb", 128, None): (7.8, 1.5),
    ("trajectory s", "rgb", 256, None): (33.0, None),
}


def compare(rows: list[dict]) -> list[dict]:
    """Fresh-field rows next to the authors' implementation's figures and the targets."""
    out = []
    for (what, kind, size, loss), (base, target) in BASELINE.items():
        for r in rows:
            if r["kind"] != kind or r["size"] != size or r["field"] != "fresh":
                continue
            if what == "trajectory s" and r["what"] == "synth":
                ours = r["seconds"]
            elif r["what"] == "train" and f"{loss}_refresh_s" in r:
                ours = {
                    "training iteration s": max(r[f"{loss}_refresh_s"], r[f"{loss}_generation_s"]),
                    "first call s": r[f"{loss}_refresh_compile_s"] + r[f"{loss}_refresh_s"],
                    "peak memory GB": r["peak_rss_gb"],
                }.get(what)
            else:
                continue
            out.append(
                {
                    "what": what,
                    "kind": kind,
                    "size": size,
                    "loss": loss,
                    "ours": ours,
                    "baseline": base,
                    "speed-up": round(base / ours, 1),
                    "target": target,
                    "met": None if target is None else ours <= target,
                    "features": r.get("features"),
                }
            )
    return out


def _subprocess(args: list[str]) -> dict:
    what, size, field, *extra = args
    out = subprocess.run(
        [sys.executable, __file__, "--one", what, size, field, *extra], capture_output=True, text=True, cwd=ROOT
    )
    if out.returncode:
        raise RuntimeError(out.stderr.strip().splitlines()[-1])
    return json.loads(out.stdout.strip().splitlines()[-1])


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--kind", choices=["rgb", "svbrdf"], default="rgb")
    p.add_argument("--sizes", type=int, nargs="*", default=[32, 64, 128])
    p.add_argument("--synth", type=int, nargs="*", default=[128, 256, 512])
    p.add_argument("--fields", nargs="*", default=["fresh", "realistic"])
    p.add_argument("--features", choices=["vgg19-shape", "fallback"], default="vgg19-shape")
    p.add_argument("--naive", action="store_true", help="also time the straightforward paths (the in-run baseline)")
    p.add_argument("--run", help="time a trained run's field instead of the synthetic ones")
    p.add_argument("--json", action="store_true")
    p.add_argument("--one", nargs=3, help=argparse.SUPPRESS)
    p.add_argument("--naive-one", action="store_true", help=argparse.SUPPRESS)
    a = p.parse_args()
    if a.one:
        what, size, field = a.one
        fn = one_train if what == "train" else one_synth
        with _naive_paths() if a.naive_one else contextlib.nullcontext():
            row = fn(a.kind, int(size), field, a.run, a.features)
        print(json.dumps({**row, "naive": a.naive_one}))
        return
    fields = ["run"] if a.run else a.fields
    extra = ["--kind", a.kind, "--features", a.features] + (["--run", a.run] if a.run else [])
    # naive rows for the first field only (the in-run baseline), and only for training: synthesis has no gradient
    modes = lambda f: [[]] + ([["--naive-one"]] if a.naive and f == fields[0] else [])  # noqa: E731
    rows = [_subprocess(["train", str(s), f, *extra, *m]) for f in fields for s in a.sizes for m in modes(f)]
    rows += [_subprocess(["synth", str(s), f, *extra]) for f in fields for s in a.synth]
    comparison = compare([r for r in rows if not r["naive"]])
    if a.json:
        print(
            json.dumps(
                {"machine": f"{os.cpu_count()} CPU cores", "rows": rows, "against_baseline": comparison}, indent=2
            )
        )
        return
    for what, (title, header, cells) in _TABLES.items():
        print(f"{title}\n{header}")
        for r in rows:
            if r["what"] == what:
                print(" | ".join(str(c) for c in cells(r)))
        print()
    print(
        "against the authors' implementation (2 cores, VGG-19; fresh field)\n"
        "what | kind, size | ours | baseline | speed-up | target | met"
    )
    for c in comparison:
        loss = f" {c['loss']}" if c["loss"] else ""
        print(
            f"{c['what']} | {c['kind']} {c['size']}^2{loss} | {c['ours']} | {c['baseline']} | {c['speed-up']}x | "
            f"{'-' if c['target'] is None else c['target']} | "
            f"{'-' if c['met'] is None else ('yes' if c['met'] else 'NO')}"
        )


if __name__ == "__main__":
    main()
