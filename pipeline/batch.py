"""``ndae batch``: many exemplars, one Ray task each (train, sample, optionally export and evaluate), resumable and
idempotent, with one summary in the shape of the paper's Tab. 1.

The plan (which exemplars, with which options, in what state) is plain Python; Ray only schedules
:func:`run_job`, which calls the same library functions as the single-exemplar commands. A task that dies is
retried by Ray and resumes from the run's last checkpoint; one exemplar's bad input fails that exemplar only.
"""

from __future__ import annotations

import dataclasses
import json
import os
import sys
import time
from pathlib import Path
from typing import Any

from ndae.ode.exemplar import ANIMATION_SUFFIXES, IMAGE_SUFFIXES, VIDEO_SUFFIXES
from ndae.ode.projection import VARIANTS

FORMAT = "ndae-batch"
FORMAT_VERSION = 1
SUMMARY = "summary.json"
RESULT = "result.json"  # per exemplar: what its last task reported
ATTEMPTS = "attempts.txt"  # per exemplar: how many tasks started on it
MANIFEST_KEYS = {"name", "path", "kind", "preset", "config", "size", "seed", "iters", "features", "brdf"}
TEST_EXIT_AFTER = "NDAE_BATCH_TEST_EXIT_AFTER"  # tests only: "NAME:K" makes NAME's first task exit after K iterations


class BatchError(ValueError):
    """A source folder or manifest that cannot be planned; one line naming it."""


@dataclasses.dataclass(frozen=True)
class Job:
    """One exemplar of a batch and the options it trains with."""

    name: str
    exemplar: str
    kind: str
    preset: str = "quick"
    size: int | None = None
    seed: int = 0
    iters: int | None = None
    features: str | None = None
    brdf: str | None = None
    config_file: str | None = None  # a full TrainConfig as JSON (e.g. a run's config.json) instead of the preset

    def config(self):
        """The run's config: the preset with this job's options, or the config file with its seed / iters."""
        from ndae.ode.config import TrainConfig, configured

        if self.config_file is None:
            return configured(
                self.kind,
                self.preset,
                size=self.size,
                seed=self.seed,
                features=self.features,
                brdf=self.brdf,
                iters=self.iters,
            )
        cfg = TrainConfig.from_dict(json.loads(Path(self.config_file).read_text()))
        if cfg.kind != self.kind:
            raise ValueError(f"{self.config_file}: a '{cfg.kind}' config for a '{self.kind}' exemplar")
        cfg = dataclasses.replace(cfg, seed=self.seed)
        return cfg.with_iters(self.iters) if self.iters else cfg


# -- planning


def plan(source: str | Path, defaults: dict[str, Any]) -> list[Job]:
    """The jobs of a source: a folder of exemplars (files and frame folders) or a JSON / TOML manifest. ``defaults``
    (kind, preset, size, seed, iters) apply where an exemplar does not say; kind "auto" is refused where the kind
    cannot be told (a folder does not say which exemplars are flash-lit)."""
    source = Path(source)
    if source.is_dir():
        entries = [{"name": p.stem, "path": str(p)} for p in _exemplars_in(source)]
        if not entries:
            raise BatchError(f"{source}: no exemplars (GIF, WebP, MP4, ... files or folders of frames)")
        where = source
    elif source.is_file() and source.suffix.lower() in (".json", ".toml"):
        entries, manifest_defaults = _read_manifest(source)
        defaults = {**defaults, **{k: v for k, v in manifest_defaults.items() if v is not None}}
        where = source
    else:
        raise BatchError(f"{source}: give a folder of exemplars or a manifest (.json or .toml)")
    jobs, names = [], set()
    for e in entries:
        merged = {**{k: v for k, v in defaults.items() if v is not None}, **e}
        name = str(merged.get("name") or Path(merged["path"]).stem)
        if name in names:
            raise BatchError(f"{where}: two exemplars named '{name}' (give one a \"name\")")
        names.add(name)
        kind = merged.get("kind", "auto")
        if kind == "auto":
            raise BatchError(
                f"{where}: '{name}': --kind auto cannot tell an RGB time-lapse from a flash-lit one; pass --kind "
                f'rgb|svbrdf, or give each exemplar a "kind" in a manifest'
            )
        if kind not in ("rgb", "svbrdf"):
            raise BatchError(f"{where}: '{name}': kind must be rgb or svbrdf, got {kind!r}")
        job = Job(
            name=name,
            exemplar=str(Path(merged["path"]).resolve()),
            kind=kind,
            preset=str(merged.get("preset", "quick")),
            size=merged.get("size"),
            seed=int(merged.get("seed", 0)),
            iters=merged.get("iters"),
            features=merged.get("features"),
            brdf=merged.get("brdf"),
            config_file=str(Path(merged["config"]).resolve()) if merged.get("config") else None,
        )
        try:
            job.config().check()
        except (OSError, ValueError) as e:
            raise BatchError(f"{where}: '{name}': {str(e).splitlines()[0]}") from None
        jobs.append(job)
    return jobs


def _exemplars_in(folder: Path) -> list[Path]:
    suffixes = VIDEO_SUFFIXES | ANIMATION_SUFFIXES
    found = []
    for p in sorted(folder.iterdir()):
        if p.name.startswith("."):
            continue
        if p.is_file() and p.suffix.lower() in suffixes:
            found.append(p)
        elif p.is_dir() and any(q.suffix.lower() in IMAGE_SUFFIXES for q in p.iterdir() if q.is_file()):
            found.append(p)
    return found


def _read_manifest(path: Path) -> tuple[list[dict], dict]:
    """``{"defaults": {...}, "exemplars": [{"path": ..., ...}, ...]}`` (TOML: ``[defaults]`` and
    ``[[exemplars]]``); relative paths are relative to the manifest."""
    try:
        text = path.read_text()
        if path.suffix.lower() == ".toml":
            import tomllib

            data = tomllib.loads(text)
        else:
            data = json.loads(text)
    except (OSError, UnicodeDecodeError, ValueError) as e:
        raise BatchError(f"{path}: unreadable manifest ({str(e).splitlines()[0]})") from None
    if not isinstance(data, dict) or not isinstance(data.get("exemplars"), list) or not data["exemplars"]:
        raise BatchError(f'{path}: a manifest lists its exemplars under "exemplars" (a non-empty list)')
    defaults = data.get("defaults", {})
    if not isinstance(defaults, dict) or set(defaults) - (MANIFEST_KEYS - {"name", "path"}):
        raise BatchError(f'{path}: "defaults" may set {", ".join(sorted(MANIFEST_KEYS - {"name", "path"}))}')
    if isinstance(defaults.get("config"), str):
        defaults = {**defaults, "config": str(path.parent / defaults["config"])}
    entries = []
    for i, e in enumerate(data["exemplars"]):
        if not isinstance(e, dict) or not isinstance(e.get("path"), str):
            raise BatchError(f'{path}: exemplars[{i}] needs a "path"')
        unknown = set(e) - MANIFEST_KEYS
        if unknown:
            raise BatchError(f"{path}: exemplars[{i}]: unknown option(s) {', '.join(sorted(unknown))}")
        for key in ("size", "seed", "iters"):
            v = e.get(key, defaults.get(key))
            if v is not None and (isinstance(v, bool) or not isinstance(v, int) or v < (0 if key == "seed" else 1)):
                raise BatchError(f"{path}: exemplars[{i}]: '{key}' must be a positive integer, got {v!r}")
        entries.append({**e, "path": str(path.parent / e["path"])})
        if isinstance(e.get("config"), str):
            entries[-1]["config"] = str(path.parent / e["config"])
    return entries, defaults


def state(job: Job, root: Path, export: bool, evaluate: bool) -> str:
    """ "new", "resume" (a checkpoint short of the end), "finish" (trained; outputs missing) or "done"."""
    from ndae.ode.checkpoint import CHECKPOINT, CONFIG, checkpoint_iteration, read_config

    folder = root / job.name
    run = folder / "run"
    if not (run / CONFIG).is_file() or not (run / CHECKPOINT).is_file():
        return "new"
    try:
        total = sum(p["iters"] for p in read_config(run)["phases"])
        done = checkpoint_iteration(run / CHECKPOINT) or 0
    except (ValueError, KeyError, TypeError, OSError):
        return "resume"  # train's own checks say what is wrong, in the task
    if done < total:
        return "resume"
    wanted = [done for _, done in _steps(job, folder, export, evaluate).values()] + [folder / RESULT]
    return "done" if all(p.is_file() for p in wanted) else "finish"


def _steps(job: Job, folder: Path, export: bool, evaluate: bool) -> dict[str, tuple[Path, Path]]:
    """The output steps a job asks for: (what the step writes, the file that says it is done)."""
    steps = {"sample": (folder / "sample", folder / "sample" / "sample.json")}
    if export and VARIANTS[job.kind].has_maps:
        steps["export"] = (folder / "export", folder / "export" / "manifest.json")
    if evaluate:
        steps["evaluate"] = (folder / "metrics.json", folder / "metrics.json")
    return steps


# -- one task


def run_job(job: Job, root: str, export: bool, evaluate: bool, weights=None) -> dict:
    """Train (or resume), sample, export, evaluate one exemplar into ``root/<name>/``; what a Ray task runs.
    ``weights``: where VGG-19 is looked for (an ``ode.features.WeightsSource``, read by the driver). Expected
    failures come back as ``status: failed`` with their one-line message."""
    from ndae.export.exr import ExportError
    from ndae.ode.checkpoint import RunError, write_json
    from ndae.ode.exemplar import ExemplarError
    from ndae.ode.features import WeightsError
    from ndae.ode.solve import StiffODEError
    from ndae.ode.train import NaNLossError, train

    folder = Path(root) / job.name
    folder.mkdir(parents=True, exist_ok=True)
    attempts = _count_attempt(folder)
    tic = time.perf_counter()
    run = folder / "run"
    result: dict[str, Any] = {"name": job.name, "kind": job.kind, "exemplar": job.exemplar, "attempts": attempts}
    try:
        cfg = job.config()
        resume = (run / "config.json").exists()
        exit_after = _test_exit_after(job.name)
        if exit_after and attempts == 1:  # tests: die like a killed worker, once
            train(job.exemplar, run, cfg, resume=resume, progress=False, stop_after=exit_after, weights=weights)
            os._exit(3)
        res = train(job.exemplar, run, cfg, resume=resume, progress=False, weights=weights)
        result["iterations"] = res["iters_done"]
        result.update(_outputs(job, folder, export, evaluate, weights))
        result["status"] = "done"
    except (ExemplarError, ExportError, RunError, StiffODEError, NaNLossError, WeightsError, ValueError, OSError) as e:
        first = str(e).splitlines()[0] if str(e) else type(e).__name__
        result.update(status="failed", error=first)
    result["wall_s"] = round(time.perf_counter() - tic, 1)
    write_json(folder / RESULT, result)
    return result


def _count_attempt(folder: Path) -> int:
    path = folder / ATTEMPTS
    try:
        n = int(path.read_text().strip() or 0) + 1
    except (OSError, ValueError):
        n = 1
    path.write_text(f"{n}\n")
    return n


def _test_exit_after(name: str) -> int | None:
    spec = os.environ.get(TEST_EXIT_AFTER, "")
    target, _, k = spec.rpartition(":")
    return int(k) if target == name and k.isdigit() else None


def _quiet(fn, *args):
    """Run a command function with its printing kept out of the batch's output."""
    import contextlib
    import io

    with contextlib.redirect_stdout(io.StringIO()):
        return fn(*args)


def _outputs(job: Job, folder: Path, export: bool, evaluate: bool, weights) -> dict:
    """Sample (and export, evaluate) a trained run with the single-exemplar commands' library functions, skipping
    steps done before."""
    from ndae.export.outdir import OutputFolder, check_output_file
    from ndae.ode.checkpoint import write_json

    from .commands import sample_run, sample_setup
    from .evaluation import evaluate_runs
    from .svbrdf import export_maps

    run = str(folder / "run")

    def sample(target):
        loaded, size, times = sample_setup(run)
        with OutputFolder.open(target, "sample") as o:
            sample_run(loaded, size, times, 0, o, 20.0)

    def export_(target):
        loaded, size, times = sample_setup(run)
        with OutputFolder.open(target, "export") as o:
            export_maps(loaded, size, times, 0, o, progress=False)

    def evaluate_(target):
        target = check_output_file(target, "ndae-metrics")
        write_json(target, evaluate_runs([run], job.exemplar, weights=weights))

    commands = {"sample": sample, "export": export_, "evaluate": evaluate_}
    out: dict[str, Any] = {"run": run}
    for step, (target, done) in _steps(job, folder, export, evaluate).items():
        if not done.is_file():
            _quiet(commands[step], target)
        out[step] = str(target)
    if evaluate:
        rows = json.loads((folder / "metrics.json").read_text())["rows"]
        out["metrics"] = {k: v for k, v in rows[0].items() if isinstance(v, (int, float)) and not isinstance(v, bool)}
        out["exemplar_non_straightness"] = rows[-1].get("non_straightness")
    return out


# -- on Ray


def worker_env(cpus: float, gpus: float) -> dict[str, str]:
    """Environment of a task's worker: XLA on one thread for one CPU (no flag sizes XLA's CPU pool to N > 1, so
    larger requests are a reservation and XLA uses the node's cores), after the caller's own XLA_FLAGS; the CPU
    backend only without a GPU."""
    env = {"OMP_NUM_THREADS": str(max(1, int(cpus)))}
    if cpus <= 1:
        one = "--xla_cpu_multi_thread_eigen=false intra_op_parallelism_threads=1"
        env["XLA_FLAGS"] = f"{os.environ.get('XLA_FLAGS', '')} {one}".strip()
    if not gpus:
        env["JAX_PLATFORMS"] = "cpu"
    if os.environ.get(TEST_EXIT_AFTER):
        env[TEST_EXIT_AFTER] = os.environ[TEST_EXIT_AFTER]
    return {k: v for k, v in env.items() if v}


def usable_cpus() -> int:
    """The CPUs this process may run on (its affinity: a container's, a SLURM slot's, ``taskset``'s), not the
    machine's count, so a local Ray instance runs no more tasks at once than there are CPUs to run them."""
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1


def start_ray(address: str):
    """Ray itself: a local instance sized to the CPUs this process may use (no dashboard), or an existing
    cluster."""
    try:
        import ray
    except ImportError:
        raise BatchError("ndae batch needs Ray: pip install 'ndae[cluster]'") from None
    import warnings

    kwargs: dict[str, Any] = {"include_dashboard": False, "log_to_driver": False, "logging_level": "ERROR"}
    with warnings.catch_warnings():
        # Ray starts its processes with fork + exec, which JAX's at-fork warning cannot tell from a bare fork
        warnings.filterwarnings("ignore", message="os.fork\\(\\) was called", category=RuntimeWarning)
        if address == "local":
            ray.init(num_cpus=usable_cpus(), **kwargs)
        else:
            try:
                ray.init(address=address, **kwargs)
            except (ConnectionError, RuntimeError, ValueError) as e:
                raise BatchError(
                    f"--address {address}: cannot join the Ray cluster ({str(e).splitlines()[0]})"
                ) from None
    return ray


def check_task_fits(ray, cpus: float, gpus: float) -> None:
    """Refuse a task no node can hold: Ray queues it as infeasible and the batch would wait forever."""
    nodes = [n["Resources"] for n in ray.nodes() if n.get("Alive")]
    if any(r.get("CPU", 0) >= cpus and r.get("GPU", 0) >= gpus for r in nodes):
        return
    most_cpus, most_gpus = (max((r.get(k, 0) for r in nodes), default=0) for k in ("CPU", "GPU"))
    raise BatchError(
        f"--cpus-per-run {cpus:g} --gpus-per-run {gpus:g}: no Ray node has that many (at most {most_cpus:g} CPUs "
        f"and {most_gpus:g} GPUs on one node), so no task could start"
    )


def run_batch(
    jobs: list[Job],
    root: Path,
    *,
    address: str = "local",
    cpus: float = 1,
    gpus: float = 0,
    retries: int = 2,
    export: bool = False,
    evaluate: bool = False,
    weights=None,
) -> list[dict]:
    """Run every job that is not done as a Ray task; returns one result per job, in order. ``weights``: where the
    tasks look for VGG-19 (an ``ode.features.WeightsSource``; default: the default cache, downloads allowed)."""
    from tqdm import tqdm

    results: dict[str, dict] = {}
    todo = []
    for job in jobs:
        if state(job, root, export, evaluate) == "done":
            results[job.name] = {**json.loads((root / job.name / RESULT).read_text()), "status": "skipped"}
        else:
            todo.append(job)
    if todo:
        ray = start_ray(address)
        try:
            check_task_fits(ray, cpus, gpus)
            task = ray.remote(run_job).options(
                num_cpus=cpus,
                num_gpus=gpus,
                max_retries=retries,
                retry_exceptions=False,
                runtime_env={"env_vars": worker_env(cpus, gpus)},
            )
            pending = {task.remote(job, str(root), export, evaluate, weights): job for job in todo}
            bar = tqdm(
                total=len(jobs), initial=len(jobs) - len(todo), desc="batch", unit="exemplar", dynamic_ncols=True
            )
            while pending:
                done, _ = ray.wait(list(pending), num_returns=1, timeout=2.0)
                for ref in done:
                    job = pending.pop(ref)
                    results[job.name] = _collect(ray, ref, job, root)
                    bar.update(1)
                bar.set_postfix_str(_latest(root, pending.values()), refresh=True)
            bar.close()
        finally:
            if address == "local":
                ray.shutdown()
    return [results[job.name] for job in jobs]


def _collect(ray, ref, job: Job, root: Path) -> dict:
    """A task's result; a task that crashed every retry (or raised unexpectedly) as a failed one."""
    try:
        return ray.get(ref)
    except Exception as e:  # RayTaskError, WorkerCrashedError, ... : report, do not stop the batch
        cause = getattr(e, "cause", None) or e
        first = str(cause).strip().splitlines()[-1] if str(cause).strip() else type(cause).__name__
        attempts = (root / job.name / ATTEMPTS).read_text().strip() if (root / job.name / ATTEMPTS).is_file() else "?"
        return {"name": job.name, "kind": job.kind, "status": "failed", "error": first[:300], "attempts": attempts}


def _latest(root: Path, running) -> str:
    """Each running task's latest iteration and loss, from its run's log (the folders are shared storage)."""
    parts = []
    for job in running:
        log = root / job.name / "run" / "log.jsonl"
        try:
            with open(log, "rb") as f:
                f.seek(max(0, f.seek(0, 2) - 400))
                last = json.loads(f.read().decode(errors="replace").strip().splitlines()[-1])
            parts.append(f"{job.name} it {last['iter'] + 1} loss {last['loss']:.4g}")
        except (OSError, ValueError, IndexError, KeyError, TypeError):
            parts.append(f"{job.name} starting")
    return "; ".join(parts)[:200]


# -- summary

COLUMNS = [
    ("gram", "Gram"),
    ("swd", "SWD"),
    ("non_straightness", "non-str"),
    ("time_order", "order"),
    ("structure", "struct"),
    ("first_patch", "p0"),
    ("first_gradient_ratio", "g0"),
    ("change", "change"),
    ("colour_path", "colour"),
]


def summarise(results: list[dict], source: str, options: dict) -> dict:
    import numpy as np

    rows = [r for r in results if r.get("metrics")]
    mean = {k: float(np.mean([r["metrics"][k] for r in rows if k in r["metrics"]])) for k, _ in COLUMNS if rows}
    return {
        "format": FORMAT,
        "format_version": FORMAT_VERSION,
        "source": str(Path(source).resolve()),
        "options": options,
        "exemplars": results,
        "mean": {k: v for k, v in mean.items() if np.isfinite(v)},
        "counts": {s: sum(r["status"] == s for r in results) for s in ("done", "skipped", "failed")},
    }


def print_table(summary: dict) -> None:
    fmt = lambda v: "-" if v is None else (f"{v:.4g}" if isinstance(v, float) else str(v))
    head = ["exemplar", "kind", "status", "iters", "wall s", "tries"] + [c[1] for c in COLUMNS]
    table = [head]
    for r in summary["exemplars"]:
        m = r.get("metrics", {})
        table.append(
            [
                r["name"],
                r.get("kind", "-"),
                r["status"],
                fmt(r.get("iterations")),
                fmt(r.get("wall_s")),
                fmt(r.get("attempts")),
            ]
            + [fmt(m.get(k)) for k, _ in COLUMNS]
        )
    if summary["mean"]:
        table.append(["mean", "", "", "", "", ""] + [fmt(summary["mean"].get(k)) for k, _ in COLUMNS])
    widths = [max(len(t[i]) for t in table) for i in range(len(head))]
    for i, t in enumerate(table):
        print("  ".join(c.ljust(w) for c, w in zip(t, widths)))
        if i == 0 or (summary["mean"] and i == len(table) - 2):
            print("  ".join("-" * w for w in widths))
    for r in summary["exemplars"]:
        if r["status"] == "failed":
            print(f"{r['name']}: {r.get('error')}", file=sys.stderr)


def check_root(root: Path) -> None:
    """ROOT is new, empty, or a batch root written before (its summary.json says so)."""
    from ndae.ode.checkpoint import loads_strict

    if root.exists() and not root.is_dir():
        raise BatchError(f"--out {root}: is a file, not a folder")
    if not root.is_dir() or not any(root.iterdir()):
        return
    try:
        ours = loads_strict((root / SUMMARY).read_text()).get("format") == FORMAT
    except (OSError, ValueError, AttributeError):
        ours = False
    if not ours:
        raise BatchError(
            f"--out {root}: is not empty and holds no {SUMMARY} of an earlier batch; choose a new or empty folder"
        )


def cmd_batch(a) -> dict:
    from ndae.ode.checkpoint import write_json

    root = Path(a.out)
    defaults = {"kind": a.kind, "preset": a.preset, "size": a.size, "seed": a.seed, "iters": a.iters}
    jobs = plan(a.source, defaults)
    check_root(root)
    if a.dry_run:
        print("  ".join(["exemplar", "kind", "preset", "size", "iters", "seed", "state"]))
        for job in jobs:
            cfg = job.config()
            st = state(job, root, a.export, a.evaluate)
            print("  ".join([job.name, job.kind, job.preset, str(cfg.size), str(cfg.iters), str(job.seed), st]))
        return {"jobs": [dataclasses.asdict(j) for j in jobs]}
    root.mkdir(parents=True, exist_ok=True)
    options = {
        "address": a.address,
        "cpus_per_run": a.cpus_per_run,
        "gpus_per_run": a.gpus_per_run,
        "max_retries": a.max_retries,
        "export": a.export,
        "evaluate": a.evaluate,
        "defaults": defaults,
    }
    tic = time.perf_counter()
    results = run_batch(
        jobs,
        root,
        address=a.address,
        cpus=a.cpus_per_run,
        gpus=a.gpus_per_run,
        retries=a.max_retries,
        export=a.export,
        evaluate=a.evaluate,
        weights=a.weights,
    )
    summary = summarise(results, a.source, options)
    summary["wall_s"] = round(time.perf_counter() - tic, 1)
    write_json(root / SUMMARY, summary)
    print_table(summary)
    c = summary["counts"]
    print(f"ndae batch: {c['done']} done, {c['skipped']} skipped, {c['failed']} failed -> {root / SUMMARY}")
    return summary
