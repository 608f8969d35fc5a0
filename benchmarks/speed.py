"""Training and synthesis speed of the RGB paper network on this machine (issue: performance).

Per size: median seconds of a refresh iteration (noise at t_I -> t_S) and a generation iteration (t_S -> t_S + 1),
solver steps, compile time (first call), peak resident memory of a fresh process; and whole-trajectory synthesis
(t_I..t_E, 100 frames) with frames per second and network evaluations per frame. Two fields: ``fresh`` (the zero
head of a new network: fewest steps) and ``realistic`` (the head scaled so a trajectory takes 15-20 steps), or a
trained run's checkpoint with ``--run``. Each configuration runs in its own process so that peak memory is its own.

    python benchmarks/speed.py [--sizes 32 64 128] [--synth 128 256 512] [--run RUN] [--json]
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


def _model(field: str, run: str | None):
    import equinox as eqx
    import jax

    from ode.config import preset
    from ode.features import load_features
    from ode.projection import make_variant

    cfg = preset("rgb", "paper")
    variant = make_variant(cfg, load_features("auto", quiet=True))
    if run:
        from ode.sample import load_run

        loaded = load_run(run, features=variant.features)
        return cfg, variant, loaded.model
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


def one_train(size: int, field: str, run: str | None) -> dict:
    import dataclasses

    import jax
    import jax.numpy as jnp

    from ode.train import make_optimizer, make_train_step, state_template

    cfg, variant, model = _model(field, run)
    cfg = dataclasses.replace(cfg, size=size)
    opt = make_optimizer(cfg.lr)
    state = state_template(variant, cfg, opt)
    opt_state = state["opt_state"]
    step = make_train_step(opt, cfg)
    z = jax.random.normal(jax.random.PRNGKey(0), (size, size, cfg.unet.channels))
    target = jax.random.uniform(jax.random.PRNGKey(1), (size, size, 3))
    row = {"what": "train", "size": size, "field": field}
    for name, (t0, t1) in {"refresh": (cfg.t_warmup, cfg.t_start), "generation": (0.0, 1.0)}.items():
        first, med, out = _timed(lambda: step(variant, "global", model, opt_state, z, jnp.float32(t0), jnp.float32(t1), target, jax.random.PRNGKey(2)))
        row[f"{name}_s"] = round(med, 4)
        row[f"{name}_steps"] = int(out[4])
        row[f"{name}_first_call_s"] = round(first, 2)
    row["peak_rss_gb"] = round(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1e6, 2)
    row["features"] = variant.features.info["features"]
    return row


def one_synth(size: int, field: str, run: str | None) -> dict:
    import jax
    import numpy as np

    from ode.sample import _trajectory

    cfg, variant, model = _model(field, run)
    times = jax.numpy.asarray(np.linspace(cfg.t_start, cfg.t_end, 100).astype(np.float32))
    z0 = jax.random.normal(jax.random.PRNGKey(0), (size, size, cfg.unet.channels))
    first, med, out = _timed(lambda: _trajectory(model, z0, cfg.t_warmup, cfg.t_end, times, cfg.rtol, cfg.atol, 8192), n=1)
    steps = int(out[1])
    nfe = 2 * steps + 2  # Heun: 2 evaluations per step, plus the initial step-size selection
    return {"what": "synth", "size": size, "field": field, "seconds": round(med, 3), "first_call_s": round(first, 2),
            "steps": steps, "fps": round(100 / med, 1), "nfe_per_frame": round(nfe / 100, 2),
            "peak_rss_gb": round(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1e6, 2)}


_TABLES = {
    "train": ("training iteration, RGB paper network (seconds, median of 3 after the first call)",
              "size | field | refresh s (steps) | generation s (steps) | first call s | peak RSS GB | features",
              lambda r: [f"{r['size']}^2", r["field"], f"{r['refresh_s']} ({r['refresh_steps']})",
                         f"{r['generation_s']} ({r['generation_steps']})", r["refresh_first_call_s"], r["peak_rss_gb"],
                         r["features"]]),
    "synth": ("whole trajectory t_I..t_E, 100 frames",
              "size | field | seconds | steps | frames/s | NFE/frame | first call s | peak RSS GB",
              lambda r: [f"{r['size']}^2", r["field"], r["seconds"], r["steps"], r["fps"], r["nfe_per_frame"],
                         r["first_call_s"], r["peak_rss_gb"]]),
}


def _subprocess(args: list[str]) -> dict:
    out = subprocess.run([sys.executable, __file__, "--one", *args], capture_output=True, text=True, cwd=ROOT)
    if out.returncode:
        raise RuntimeError(out.stderr.strip().splitlines()[-1])
    return json.loads(out.stdout.strip().splitlines()[-1])


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--sizes", type=int, nargs="*", default=[32, 64, 128])
    p.add_argument("--synth", type=int, nargs="*", default=[128, 256, 512])
    p.add_argument("--fields", nargs="*", default=["fresh", "realistic"])
    p.add_argument("--run", help="time a trained run's field instead of the synthetic ones")
    p.add_argument("--json", action="store_true")
    p.add_argument("--one", nargs=3, help=argparse.SUPPRESS)
    a = p.parse_args()
    if a.one:
        kind, size, field = a.one
        fn = one_train if kind == "train" else one_synth
        print(json.dumps(fn(int(size), field, a.run)))
        return
    fields = ["run"] if a.run else a.fields
    extra = ["--run", a.run] if a.run else []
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
