"""The evaluation commands: ``ndae evaluate`` (the paper's Tab. 1 for one or more runs), ``ndae synth`` (synthetic
dynamic materials with relit ground truth) and ``ndae baseline framewise``."""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from .commands import sample_setup


def cmd_synth(a) -> dict | None:
    from ndae.export.outdir import OutputFolder
    from ndae.scenes.synthetic import MATERIALS, write_dataset

    if a.list or not a.name:
        for name, (_, text) in MATERIALS.items():
            print(f"{name:8s} {text}")
        return None
    if not a.out:
        raise ValueError("ndae synth NAME needs --out DIR")
    tic = time.perf_counter()
    with OutputFolder.open(a.out, "synth", overwrite=a.overwrite) as out:
        info = write_dataset(a.name, out, size=a.size, frames=a.frames, seed=a.seed)
    print(
        f"synthesised '{a.name}': {a.frames} frames at {a.size}x{a.size} with {info['renderer']} in "
        f"{time.perf_counter() - tic:.1f} s -> {a.out}/exemplar (train on this), {a.out}/relit (--relit-gt), "
        f"{a.out}/maps (true maps, EXR)"
    )
    return info


def cmd_baseline(a) -> dict:
    from ndae.export.outdir import OutputFolder
    from ndae.ode.framewise import framewise

    # resuming after a kill (no marker yet) writes into the folder the interrupted baseline left
    with OutputFolder.open(a.out, "baseline", overwrite=a.overwrite or a.resume) as out:
        info = framewise(
            a.exemplar,
            out,
            size=a.size,
            frames=a.frames,
            iters=a.iters,
            features=a.features or "auto",
            seed=a.seed,
            weights=a.weights,
            kind=a.kind,
            brdf=a.brdf,
            resume=a.resume,
        )
    print(
        f"frame-wise {a.kind} baseline: {info['frames']} frames at {info['size']}x{info['size']}, "
        f"{info['iters_per_frame']} steps each, in {info['seconds']:.1f} s -> {a.out}/frames"
    )
    return info


def variant_label(meta: dict) -> str:
    """What sets a run apart from the paper's model, in the words of the supplement's Tab. S1 ("ours" if nothing)."""
    parts = []
    if meta.get("order", 1) == 0:
        parts.append("zeroth order")
    if meta.get("keyframes"):
        parts.append(f"{meta['keyframes']} key frames")
    if meta.get("until", 1.0) < 1.0:
        parts.append(f"until {meta['until']:g}")
    if meta.get("brdf") == "isotropic":
        parts.append("isotropic")
    return ", ".join(parts) or "ours"


def _method_frames(run: Path):
    """(kind, label, frames (N, S, S, 3), times in [0, 1], a function from a novel light's name to frames for
    svBRDF runs, size, the run's config)."""
    from ndae.ode.checkpoint import read_config
    from ndae.renderer.geometry import LIGHTS

    meta = read_config(run)
    if meta.get("kind") == "framewise":
        from ndae.ode.framewise import load_framewise

        info, frames = load_framewise(run)
        times = np.asarray(info["exemplar_times"])
        if info.get("model") == "svbrdf":
            relit = lambda light: load_framewise(run, f"relit/{light}")[1]  # noqa: E731
            return "framewise", "frame-wise svBRDF (per-frame maps)", frames, times, relit, info["size"], info
        return "framewise", "frame-wise (Gatys-style)", frames, times, None, info["size"], info
    from ndae.ode.sample import render_frames, sample

    loaded, size, times = sample_setup(run)
    cfg = loaded.config
    own = loaded.exemplar_times(times)  # paired in the exemplar's clock
    unit = (own - cfg.t_start) / (cfg.t_end - cfg.t_start)
    sampled = sample(loaded, size, times, seed=0)
    maps = sampled.maps()
    relight = None if maps is None else (lambda light: render_frames(loaded, maps, LIGHTS[light]))
    return cfg.kind, f"ndae {loaded.variant.label} ({cfg.preset})", sampled.images(), unit, relight, size, meta


def frame_split(meta: dict, ex, unit: np.ndarray) -> dict[str, np.ndarray] | None:
    """For a run trained on some frames only: which sampled frames lie past the trained range ("beyond":
    extrapolation), and of the others which pair with a training frame ("key") and which with one between them
    ("between": interpolation)."""
    if "training_times" not in meta or len(meta["training_times"]) >= len(meta.get("exemplar_times", [])):
        return None
    t_s, t_e = meta["t_start"], meta["t_end"]
    trained = (np.asarray(meta["training_times"]) - t_s) / (t_e - t_s)
    paired = ex.times[ex.index_at(unit)]
    beyond = unit > trained[-1] + 1e-6
    key = (np.abs(paired[:, None] - trained[None, :]).min(axis=1) < 1e-4) & ~beyond
    return {"key": key, "between": ~key & ~beyond, "beyond": beyond}


def cmd_evaluate(a) -> dict:
    """``ndae evaluate``: :func:`evaluate_runs`, written to --out and printed as a table."""
    from ndae.export.outdir import check_output_file
    from ndae.ode.checkpoint import write_json

    out = check_output_file(a.out, "ndae-metrics", overwrite=a.overwrite)
    result = evaluate_runs(
        a.runs, a.exemplar, relit_gt=a.relit_gt, features=a.features or "auto", seed=a.seed, weights=a.weights
    )
    if a.table == "ablation":
        result["ablation_markdown"] = ablation_table(result)
        print(result["ablation_markdown"])
    else:
        _print_table(result)
    write_json(out, result)
    return result


def evaluate_runs(runs, exemplar, *, relit_gt=None, features: str = "auto", seed: int = 0, weights=None) -> dict:
    """Realism (Gram, SWD to the exemplar frame at the same time), non-straightness and the quality figures of each
    run (and of key-frame runs per frame split), the exemplar's own non-straightness, and for svBRDF runs realism
    under novel flashes against the ground truth in ``relit_gt``; the metrics JSON as a dict."""
    from functools import cache

    from ndae.metrics import by_time, non_straightness, realism
    from ndae.metrics.figures import DESCRIPTIONS, figures
    from ndae.ode.exemplar import MAX_FRAMES, load_exemplar
    from ndae.ode.features import WeightsSource, load_features
    from ndae.renderer.geometry import NOVEL_LIGHTS

    if relit_gt:  # bad input fails before any sampling
        for light in NOVEL_LIGHTS:
            if not (Path(relit_gt) / light).is_dir():
                raise ValueError(
                    f"{Path(relit_gt) / light}: missing ground-truth relit frames "
                    f"(expected {', '.join(l + '/' for l in NOVEL_LIGHTS)})"
                )

    @cache
    def frames_of(folder: str, size: int):  # each exemplar / ground-truth folder is read once per size
        return load_exemplar(folder, size, MAX_FRAMES, 0.0, 1.0)

    features = load_features(features, seed=seed, weights=weights or WeightsSource())
    rows, sizes = [], set()
    for run in runs:
        tic = time.perf_counter()
        kind, label, frames, unit, relight, size, meta = _method_frames(Path(run))
        ex = frames_of(exemplar, size)
        targets = ex.frames[ex.index_at(unit)]
        r = realism(features, frames, targets, seed=seed)
        row = {
            "method": label,
            "run": str(Path(run).resolve()),
            "kind": kind,
            "size": size,
            "frames": len(frames),
            "gram": r["gram"],
            "swd": r["swd"],
            "gram_by_time": by_time(r["gram_per_frame"]),
            "non_straightness": non_straightness(features, frames),
            **figures(frames, ex.frames, seed=seed).to_dict(),
        }
        if kind != "framewise":  # a baseline has no variant of the model
            row["variant"] = variant_label(meta)
        split = frame_split(meta, ex, unit)
        if split is not None:
            row["frames_split"] = {}
            for name, mask in split.items():
                if mask.any():
                    r = realism(features, frames[mask], targets[mask], seed=seed)
                    row["frames_split"][name] = {"frames": int(mask.sum()), "gram": r["gram"], "swd": r["swd"]}
        if relight is not None and relit_gt:
            novel = {}
            for light in NOVEL_LIGHTS:
                gt = frames_of(str(Path(relit_gt) / light), size)
                novel[light] = realism(features, relight(light), gt.frames[gt.index_at(unit)], seed=seed)
            row["gram_novel"] = float(np.mean([v["gram"] for v in novel.values()]))
            row["swd_novel"] = float(np.mean([v["swd"] for v in novel.values()]))
            row["novel_per_light"] = {k: {"gram": v["gram"], "swd": v["swd"]} for k, v in novel.items()}
        row["seconds"] = round(time.perf_counter() - tic, 2)
        rows.append(row)
        sizes.add(size)
    size = sorted(sizes)[0]
    ex = frames_of(exemplar, size)
    rows.append(
        {
            "method": "exemplar",
            "kind": "exemplar",
            "size": size,
            "frames": len(ex.frames),
            "non_straightness": non_straightness(features, ex.frames),
        }
    )
    result = {
        "format": "ndae-metrics",
        "exemplar": str(Path(exemplar).resolve()),
        "feature_net": features.info,
        "seed": seed,
        "metrics": {
            "gram": "mean Gram-matrix distance to the exemplar frame at the same time",
            "swd": "mean sliced Wasserstein distance, same pairing",
            "gram_by_time": "Gram over ten consecutive parts of the frames, first to last (fewer for fewer frames)",
            "non_straightness": "mean angle (rad) between successive feature-trajectory steps",
            **DESCRIPTIONS,
        },
        "rows": rows,
    }
    return result


ABLATION_ORDER = ("zeroth order", "isotropic", "key frames", "ours")  # the supplement's row order


def ablation_table(result: dict) -> str:
    """The supplement's Tab. S1 for the evaluated runs, as Markdown: an RGB and an svBRDF block, one row per variant
    (zeroth order, isotropic, key frames, ours; others after them), Gram and SWD at the centre flash and under novel
    flashes (svBRDF with ground truth), non-straightness and the quality figures; key-frame runs add their error
    on the frames they did not see (between key frames; past the trained range)."""
    from ndae.metrics.figures import COLUMNS as FIGURE_COLUMNS

    fmt = lambda v: "-" if v is None else (f"{v:.3f}" if isinstance(v, float) else str(v))
    rank = lambda r: next((i for i, n in enumerate(ABLATION_ORDER) if n in r.get("variant", "")), len(ABLATION_ORDER))
    cols = [
        ("gram", "Gram"),
        ("gram_novel", "Gram novel"),
        ("swd", "SWD"),
        ("swd_novel", "SWD novel"),
        ("non_straightness", "non-straight."),
        *FIGURE_COLUMNS,
    ]
    lines = [
        f"| | variant | {' | '.join(c[1] for c in cols)} | unseen frames: Gram between / beyond |",
        "|---|---|" + "---|" * (len(cols) + 1),
    ]
    for kind, block in (("rgb", "RGB"), ("svbrdf", "svBRDF"), ("framewise", "frame-wise")):
        rows = sorted((r for r in result["rows"] if r.get("kind") == kind), key=rank)
        for i, r in enumerate(rows):
            split = r.get("frames_split") or {}
            unseen = " / ".join(fmt(split.get(n, {}).get("gram")) for n in ("between", "beyond")) if split else "-"
            cells = [block if i == 0 else "", r.get("variant", r["method"])]
            cells += [fmt(r.get(k)) for k, _ in cols] + [unseen]
            lines.append("| " + " | ".join(cells) + " |")
    lines.append(
        f"\nfeatures: {result['feature_net']['features']}; Gram/SWD: lower is more realistic; non-straightness: the "
        f"exemplar's own is {fmt(result['rows'][-1]['non_straightness'])}"
    )
    return "\n".join(lines)


def _print_table(result: dict) -> None:
    from ndae.metrics.figures import COLUMNS as FIGURE_COLUMNS

    cols = [
        ("method", "method"),
        ("variant", "variant"),
        *FIGURE_COLUMNS,
        ("gram", "Gram"),
        ("swd", "SWD"),
        ("non_straightness", "non-straight."),
        ("gram_novel", "Gram novel"),
        ("swd_novel", "SWD novel"),
        ("seconds", "s"),
    ]
    fmt = lambda v: "-" if v is None else (f"{v:.4f}" if isinstance(v, float) else str(v))
    table = [[c[1] for c in cols]] + [[fmt(r.get(k)) for k, _ in cols] for r in result["rows"]]
    widths = [max(len(row[i]) for row in table) for i in range(len(cols))]
    print(f"features: {result['feature_net']['features']}; exemplar: {result['exemplar']}")
    for i, row in enumerate(table):
        print("  ".join(c.ljust(w) for c, w in zip(row, widths)))
        if i == 0:
            print("  ".join("-" * w for w in widths))
    for r in result["rows"]:
        if "gram_by_time" in r:
            parts = r["gram_by_time"]
            worst = int(np.argmax(parts))
            print(
                f"Gram over time, {Path(r['run']).name} ({len(parts)} equal parts of the frames, first to last): "
                f"{' '.join(f'{v:.4f}' for v in parts)} (highest: part {worst + 1})"
            )
