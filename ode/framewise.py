"""The frame-wise baseline of the paper (Gatys-style): every exemplar frame is synthesised on its own by optimising
an image from one fixed noise image against that frame's features with the training loss (SWD by default). Frames
are realistic one by one but unrelated to each other in time: the coherence gap the ODE closes.

A baseline run folder holds ``config.json`` (``kind: framewise``) and ``frames/frame_NNNN.png``; ``ndae evaluate``
reads it like any run.
"""

from __future__ import annotations

import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import optax

from . import __version__
from .checkpoint import CONFIG, RunError, write_json
from .exemplar import MAX_FRAMES, load_exemplar
from .features import WeightsSource, load_features
from .host import host_info
from .projection import RGBVariant


def framewise(
    exemplar_path: str | Path,
    out,
    size: int = 32,
    frames: int | None = None,
    iters: int = 200,
    lr: float = 0.02,
    features: str = "auto",
    fallback: str = "random",
    distance: str = "swd",
    seed: int = 0,
    progress: bool = True,
    weights: WeightsSource = WeightsSource(),
) -> dict:
    """The frame-wise baseline into the output folder ``out`` (an :class:`export.outdir.OutputFolder`).
    ``features`` / ``fallback`` as a run's config (``pca``: from these frames), so that a baseline compared with a
    run optimises the same loss the run trained on."""
    from tqdm import tqdm

    from ndae.export.media import write_png_sequence

    if (out.root / CONFIG).exists():
        raise RunError(f"{out.root}: already holds a run; choose another --out")
    ex = load_exemplar(exemplar_path, size, frames or MAX_FRAMES, 0.0, 1.0)
    feats = load_features(features, seed=seed, fallback=fallback, exemplar=ex.frames, weights=weights)
    opt = optax.adam(lr)
    noise = jax.random.uniform(jax.random.PRNGKey(seed), (size, size, 3))

    loss = RGBVariant(feats, distance=distance).image_loss  # the RGB training loss, on the image itself

    @jax.jit
    def optimise(target: jax.Array, key: jax.Array):
        """All ``iters`` Adam steps of one frame in one compiled loop (no per-step Python dispatch)."""
        target_feats = feats(target)

        def body(carry, k):
            x, state = carry
            value, g = jax.value_and_grad(loss)(x, target_feats, k)
            updates, state = opt.update(g, state, x)
            return (optax.apply_updates(x, updates), state), value

        (x, _), values = jax.lax.scan(body, (noise, opt.init(noise)), jax.random.split(key, iters))
        return x, values[-1]

    result, losses = [], []
    tic = time.perf_counter()
    for i in tqdm(range(len(ex.frames)), desc="framewise", unit="frame", disable=not progress, dynamic_ncols=True):
        x, value = optimise(jnp.asarray(ex.frames[i]), jax.random.PRNGKey(seed + 1))
        result.append(np.clip(np.asarray(x), 0.0, 1.0))
        losses.append(float(value))
    seconds = time.perf_counter() - tic
    write_png_sequence(np.stack(result), out.sequence("frames", len(result)))
    info = {
        "kind": "framewise",
        "exemplar": str(Path(exemplar_path).resolve()),
        "size": size,
        "frames": len(result),
        "iters_per_frame": iters,
        "lr": lr,
        "distance": distance,
        "seed": seed,
        "feature_net": feats.info,
        "exemplar_times": ex.times.tolist(),
        "final_losses": losses,
        "seconds": round(seconds, 2),
        "ndae_version": __version__,
        **host_info(),
    }
    write_json(out.path(CONFIG), info)
    return info


def load_framewise(run_dir: str | Path) -> tuple[dict, np.ndarray]:
    """A baseline run's config and its frames (N, S, S, 3) in [0, 1]."""
    from PIL import Image

    from .checkpoint import read_config

    run = Path(run_dir)
    info = read_config(run)
    if info.get("kind") != "framewise":
        raise RunError(f"{run / CONFIG}: not a frame-wise baseline run")
    n = info.get("frames")
    if not isinstance(n, int) or isinstance(n, bool) or n < 1:
        raise RunError(f"{run / CONFIG}: 'frames' must be a positive integer, got {n!r}")
    paths = [run / "frames" / f"frame_{i:04d}.png" for i in range(info["frames"])]
    missing = [p for p in paths if not p.exists()]
    if missing:
        raise RunError(f"{missing[0]}: missing baseline frame")
    return info, np.stack([np.asarray(Image.open(p).convert("RGB"), np.float32) / 255.0 for p in paths])
