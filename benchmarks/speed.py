"""Training and synthesis speed of the paper networks (RGB, svBRDF) on this machine (issue: performance).

Per size: median seconds of a refresh iteration (noise at t_I -> t_S) and a generation iteration (t_S -> t_S + 1),
per loss (RGB: global; svBRDF: init and local, at crop size with 2x frames and the paper's 36 crops),
solver steps, compile time (first call), peak resident memory of a fresh process; and whole-trajectory synthesis
(t_I..t_E, 100 frames) with frames per second and network evaluations per frame. Two fields: ``fresh`` (the zero
head of a new network: fewest steps) and ``realistic`` (the head scaled so a trajectory takes 15-20 steps), or a
trained run's checkpoint with ``--run``. Each configuration runs in its own process so that peak memory is its own.

    python benchmarks/speed.py [--kind rgb|svbrdf] [--sizes 32 64 128] [--synth 128 256 512] [--run RUN]
                               [--features auto|vgg19-shape] [--json]

``--features vgg19-shape`` times the VGG-19 loss path with random weights of VGG-19's shapes (timing only: these
numbers say what a pretrained VGG-19 costs; the fallback features are much cheaper).
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

REALISTIC_HEAD_SCALE = float(os.environ.get("NDAE_BENCH_HEAD_SCALE", "3.0"))  # 17 steps per -1..5 trajectory here


def _features(mode: str):
    import jax.numpy as jnp
    import numpy as np

    from ode.features import _VGG19_CFG, FeatureNet, load_features

    if mode != "vgg19-shape":
        return load_features("auto", quiet=True)
    rng, weights, cin = np.random.default_rng(0), [], 3
    for c in (c for c in _VGG19_CFG if c != "P"):
        w = rng.normal(0, (2 / (9 * cin)) ** 0.5, (3, 3, cin, c)).astype(np.float32)
        weights.append((jnp.asarray(w), jnp.zeros((c,), jnp.float32)))
        cin = c
    return FeatureNet("vgg19", tuple(weights), {"features": "vgg19-shape (random weights, timing only)"})


def _model(kind: str, field: str, run: str | None, features: str = "auto"):
    import equinox as eqx
    import jax

    from ode.config import preset
    from ode.projection import make_variant

    cfg = preset(kind, "paper")
    variant = make_variant(cfg, _features(features))
    if run:
        from ode.sample import load_run

        loaded = load_run(run, features=variant.features)
        return loaded.config, loaded.variant, loaded.model
    model = variant.init_model(cfg.unet, jax.random.PRNGKey(0))
    if field == "realistic":
        w = jax.random.normal(jax.random.PRNGKey(1), model.field.head.weight.shape) * REALISTIC_HEAD_SCALE / cfg.unet.widths[0] ** 0.5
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


def one_train(kind: str, size: int, field: str, run: str | None, features: str) -> dict:
    import dataclasses

    import jax
    import jax.numpy as jnp

    from ode.projection import make_variant
    from ode.train import make_optimizer, make_train_step, state_template

    cfg, variant, model = _model(kind, field, run, features)
    if kind == "svbrdf":  # ``size`` is the crop (ODE) size; frames are twice as large, as in the paper
        cfg = dataclasses.replace(cfg, size=2 * size, crop=size)
        variant = make_variant(cfg, variant.features)
    else:
        cfg = dataclasses.replace(cfg, size=size)
    opt = make_optimizer(cfg.lr)
    opt_state = state_template(variant, cfg, opt)["opt_state"]
    step = make_train_step(opt, cfg)
    z = jax.random.normal(jax.random.PRNGKey(0), (size, size, cfg.unet.channels))
    target = jax.random.uniform(jax.random.PRNGKey(1), (cfg.size, cfg.size, 3))
    row = {"what": "train", "kind": kind, "size": size, "field": field}
    for loss in ("global",) if kind == "rgb" else ("init", "local"):
        for name, (t0, t1) in {"refresh": (cfg.t_warmup, cfg.t_start), "generation": (0.0, 1.0)}.items():
            first, med, out = _timed(lambda: step(variant, loss, model, opt_state, z, jnp.float32(t0), jnp.float32(t1),
                                                  target, jax.random.PRNGKey(2)))
            key = f"{loss}_{name}"
            row[f"{key}_s"], row[f"{key}_steps"], row[f"{key}_first_call_s"] = round(med, 4), int(out[4]), round(first, 2)
    row["peak_rss_gb"] = round(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1e6, 2)
    row["features"] = variant.features.info["features"]
    return row


def one_synth(kind: str, size: int, field: str, run: str | None, features: str) -> dict:
    import jax
    import numpy as np

    from ode.sample import _trajectory

    cfg, variant, model = _model(kind, field, run)
    times = jax.numpy.asarray(np.linspace(cfg.t_start, cfg.t_end, 100).astype(np.float32))
    z0 = jax.random.normal(jax.random.PRNGKey(0), (size, size, cfg.unet.channels))
    first, med, out = _timed(lambda: _trajectory(model, z0, cfg.t_warmup, cfg.t_end, times, cfg.rtol, cfg.atol, 8192), n=1)
    steps = int(out[1])
    nfe = 2 * steps + 2  # Heun: 2 evaluations per step, plus the initial step-size selection
    return {"what": "synth", "kind": kind, "size": size, "field": field, "seconds": round(med, 3), "first_call_s": round(first, 2),
            "steps": steps, "fps": round(100 / med, 1), "nfe_per_frame": round(nfe / 100, 2),
            "peak_rss_gb": round(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1e6, 2)}


def _train_cells(r):
    losses = ["global"] if r["kind"] == "rgb" else ["init", "local"]
    cells = [f"{r['kind']} {r['size']}^2", r["field"]]
    for loss in losses:
        cells += [f"{loss}: {r[f'{loss}_refresh_s']} ({r[f'{loss}_refresh_steps']}) / "
                  f"{r[f'{loss}_generation_s']} ({r[f'{loss}_generation_steps']})"]
    return cells + [r[f"{losses[0]}_refresh_first_call_s"], r["peak_rss_gb"], r["features"]]


_TABLES = {
    "train": ("training iteration (seconds, median of 3 after the first call; refresh / generation, solver steps)",
              "kind, ODE size | field | per loss: refresh s (steps) / generation s (steps) | first call s | peak RSS GB | features",
              _train_cells),
    "synth": ("whole trajectory t_I..t_E, 100 frames",
              "kind, size | field | seconds | steps | frames/s | NFE/frame | first call s | peak RSS GB",
              lambda r: [f"{r['kind']} {r['size']}^2", r["field"], r["seconds"], r["steps"], r["fps"], r["nfe_per_frame"],
                         r["first_call_s"], r["peak_rss_gb"]]),
}


def _subprocess(args: list[str]) -> dict:
    what, size, field, *extra = args
    out = subprocess.run([sys.executable, __file__, "--one", what, size, field, *extra], capture_output=True, text=True,
                         cwd=ROOT)
    if out.returncode:
        raise RuntimeError(out.stderr.strip().splitlines()[-1])
    return json.loads(out.stdout.strip().splitlines()[-1])


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--kind", choices=["rgb", "svbrdf"], default="rgb")
    p.add_argument("--sizes", type=int, nargs="*", default=[32, 64, 128])
    p.add_argument("--synth", type=int, nargs="*", default=[128, 256, 512])
    p.add_argument("--fields", nargs="*", default=["fresh", "realistic"])
    p.add_argument("--features", choices=["auto", "vgg19-shape"], default="auto")
    p.add_argument("--run", help="time a trained run's field instead of the synthetic ones")
    p.add_argument("--json", action="store_true")
    p.add_argument("--one", nargs=3, help=argparse.SUPPRESS)
    a = p.parse_args()
    if a.one:
        what, size, field = a.one
        fn = one_train if what == "train" else one_synth
        print(json.dumps(fn(a.kind, int(size), field, a.run, a.features)))
        return
    fields = ["run"] if a.run else a.fields
    extra = ["--kind", a.kind, "--features", a.features] + (["--run", a.run] if a.run else [])
    rows = [_subprocess(["train", str(s), f, *extra]) for f in fields for s in a.sizes]
    rows += [_subprocess(["synth", str(s), f, *extra]) for f in fields for s in a.synth]
    if a.json:
        print(json.dumps({"machine": f"{os.cpu_count()} CPU cores", "rows": rows}, indent=2))
        return
    for what, (title, header, cells) in _TABLES.items():
        print(f"{title}\n{header}")
        for r in rows:
            if r["what"] == what:
                print(" | ".join(str(c) for c in cells(r)))
        print()


if __name__ == "__main__":
    main()
