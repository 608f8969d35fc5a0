"""`ndae batch` against the same exemplars trained one after another in one process, and Ray's own overhead.

    python benchmarks/batch.py [EXEMPLAR ...] [--iters N] [--cpus-per-run C] [--out DIR] [--json]

Defaults: the three RGB exemplars of ../shared/data/exemplars plus the bundled rusting_steel copy under another
name (4 quick-preset runs), 300 iterations each, 1 CPU per run (on 2 cores: two runs at a time, each on one
thread, against one run at a time on both threads). Ray's overhead: ``ray.init`` of a local instance, the first
round trip of an empty task (a worker process starting) and a warm one.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

SHARED = ROOT.parent / "shared" / "data" / "exemplars"
DEFAULT = [SHARED / "rusting_steel.webp", SHARED / "melting_honey.webp", SHARED / "growing_sprouts.webp"]


def ray_overhead() -> dict:
    from ndae.pipeline.batch import start_ray

    tic = time.perf_counter()
    ray = start_ray("local")
    init = time.perf_counter() - tic
    noop = ray.remote(lambda: 0)
    tic = time.perf_counter()
    ray.get(noop.remote())
    cold = time.perf_counter() - tic
    tic = time.perf_counter()
    ray.get(noop.remote())
    warm = time.perf_counter() - tic
    ray.shutdown()
    return {"ray_init_s": round(init, 2), "first_task_s": round(cold, 2), "warm_task_s": round(warm, 3)}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("exemplars", nargs="*")
    p.add_argument("--iters", type=int, default=300)
    p.add_argument("--cpus-per-run", type=float, default=1.0)
    p.add_argument("--out", default="/tmp/ndae_batch_bench")
    p.add_argument("--json", action="store_true")
    a = p.parse_args()
    out = Path(a.out)
    shutil.rmtree(out, ignore_errors=True)
    src = out / "src"
    src.mkdir(parents=True)
    paths = [Path(e) for e in a.exemplars] or [*DEFAULT, ROOT / "pipeline" / "data" / "rusting_steel.webp"]
    exemplars = []
    for i, path in enumerate(paths):
        name = f"{i}_{path.stem}"
        shutil.copyfile(path, src / f"{name}{path.suffix}")
        exemplars.append({"name": name, "path": f"{name}{path.suffix}"})
    (src / "batch.json").write_text(json.dumps({"defaults": {"kind": "rgb", "iters": a.iters}, "exemplars": exemplars}))

    from ndae.ode.features import WeightsSource
    from ndae.pipeline.batch import Job, plan, run_batch, run_job

    weights = WeightsSource.from_environ(os.environ)

    jobs = plan(src / "batch.json", {})
    row = {"exemplars": len(jobs), "iters": a.iters, "cpus_per_run": a.cpus_per_run, **ray_overhead()}

    tic = time.perf_counter()
    results = run_batch(jobs, out / "batch", cpus=a.cpus_per_run, weights=weights)
    row["batch_s"] = round(time.perf_counter() - tic, 1)
    row["batch_task_s"] = [r.get("wall_s") for r in results]
    assert all(r["status"] == "done" for r in results), results

    tic = time.perf_counter()
    for job in jobs:
        r = run_job(Job(**{**job.__dict__}), str(out / "sequential"), export=False, evaluate=False, weights=weights)
        assert r["status"] == "done", r
    row["sequential_s"] = round(time.perf_counter() - tic, 1)
    row["speed_up"] = round(row["sequential_s"] / row["batch_s"], 2)
    if a.json:
        print(json.dumps(row, indent=2))
        return
    print(f"{len(jobs)} quick-preset RGB runs of {a.iters} iterations, {a.cpus_per_run:g} CPU per Ray task")
    print(f"  ndae batch (Ray, local):        {row['batch_s']:8.1f} s   (tasks: {row['batch_task_s']})")
    print(f"  one after another, one process: {row['sequential_s']:8.1f} s")
    print(f"  speed-up:                       {row['speed_up']:8.2f} x")
    print(
        f"  Ray itself: init {row['ray_init_s']} s, first empty task {row['first_task_s']} s (a worker starting), "
        f"warm empty task {row['warm_task_s']} s"
    )


if __name__ == "__main__":
    main()
