"""The frame-wise baseline of the paper (Gatys-style): every exemplar frame is synthesised on its own by optimising
from one fixed noise state against that frame with the training loss (SWD by default). Frames are realistic one by
one but unrelated to each other in time: the coherence gap the ODE closes.

Two kinds, the two variants' models without the ODE: ``rgb`` optimises the image itself; ``svbrdf`` optimises
svBRDF maps and the flash's intensity per frame with the svBRDF variant's local loss on the whole frame (its
render under the capture flash against the photograph, the mean-colour term and the range penalty): a per-frame
svBRDF capture, the kind of baseline the paper's svBRDF comparison uses, whose maps relight under novel flashes.

A baseline run folder holds ``config.json`` (``kind: framewise``, ``model: rgb | svbrdf``) and
``frames/frame_NNNN.png`` (svBRDF: the centre-flash renders, the novel flashes in ``relit/<light>/`` and the maps in
``maps.npz``); ``ndae evaluate`` reads it like any run.
"""

from __future__ import annotations

import dataclasses
import io
import json
import time
from collections.abc import Callable
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import optax

from . import __version__
from .checkpoint import CONFIG, RunError, atomic_write_bytes, loads_strict, remove_stale_temporaries, write_json
from .exemplar import MAX_FRAMES, load_exemplar
from .features import WeightsSource, load_features
from .host import host_info
from .projection import Model, RGBVariant, SVBRDFVariant, svbrdf_channels

KINDS = ("rgb", "svbrdf")
MAPS = "maps.npz"
PROGRESS = "progress"  # the finished frames of a baseline being made (resume data)


def _per_frame(loss: Callable, prepare: Callable, init, iters: int, lr: float):
    """All ``iters`` Adam steps on one frame in one compiled loop (no per-step Python dispatch), from ``init``, of
    ``loss(params, prepare(target), key)``: (the optimised parameters, the last loss)."""
    opt = optax.adam(lr)

    @jax.jit
    def optimise(target: jax.Array, key: jax.Array):
        prepared = prepare(target)

        def body(carry, k):
            x, state = carry
            value, g = jax.value_and_grad(loss)(x, prepared, k)
            updates, state = opt.update(g, state, x)
            return (optax.apply_updates(x, updates), state), value

        (x, _), values = jax.lax.scan(body, (init, opt.init(init)), jax.random.split(key, iters))
        return x, values[-1]

    return optimise


def svbrdf_frame_config(size: int, cfg=None, brdf: str = "anisotropic", distance: str = "swd"):
    """An svBRDF config (default: the quick preset with ``brdf``) on whole ``size`` frames, one crop of the frame's
    size: its variant's local loss is what a frame-wise svBRDF baseline minimises."""
    from .config import configured, with_brdf

    cfg = configured("svbrdf", "quick", brdf=brdf) if cfg is None else with_brdf(cfg, brdf)
    return dataclasses.replace(cfg, size=size, crop=size, crops=1, distance=distance)


class _Progress:
    """Each finished frame's parameters, loss and seconds in ``progress/frame_NNNN.npz`` (written once, atomically)
    beside the settings they were made with (``progress/settings.json``), so that an interrupted baseline resumes
    where it stopped and ends exactly as an uninterrupted one; removed when the baseline is written."""

    def __init__(self, out, settings: dict, init, resume: bool):
        self.out, self.settings = out, json.loads(json.dumps(settings))
        self.leaves, self.treedef = jax.tree_util.tree_flatten(init)
        path = out.root / PROGRESS / "settings.json"
        if resume:
            if not path.is_file():
                raise RunError(f"{path}: no interrupted baseline to resume here (run without --resume)")
            try:
                found = loads_strict(path.read_text())
            except (ValueError, UnicodeDecodeError):
                raise RunError(f"{path}: not valid JSON; start again in a new --out") from None
            if found != self.settings:
                raise RunError(f"{path}: the baseline there was started with other settings; use them, or a new --out")
            # what a kill in the middle of a write leaves
            remove_stale_temporaries(path.parent, ["settings", *(self._stem(i) for i in range(settings["frames"]))])
        write_json(out.path(f"{PROGRESS}/settings.json"), self.settings)

    @staticmethod
    def _stem(i: int) -> str:
        return f"frame_{i:04d}"

    def _name(self, i: int) -> str:
        return f"{PROGRESS}/{self._stem(i)}.npz"

    def done(self) -> list[tuple]:
        """(parameters, loss, seconds) of the frames finished in order from frame 0."""
        found = []
        while (path := self.out.root / self._name(len(found))).is_file():
            self.out.path(self._name(len(found)))  # this output's file now (removed with the rest at the end)
            try:
                with np.load(path) as f:
                    leaves = [jnp.asarray(f[f"p{k}"]) for k in range(len(self.leaves))]
                    loss, seconds = float(f["loss"]), float(f["seconds"])
            except Exception as e:  # a file that is not what this baseline wrote
                raise RunError(f"{path}: unreadable ({e.__class__.__name__}); delete it to optimise it again") from None
            if [a.shape for a in leaves] != [a.shape for a in self.leaves]:
                raise RunError(f"{path}: holds arrays of other shapes than this baseline's; delete it")
            found.append((self.treedef.unflatten(leaves), loss, seconds))
        return found

    def save(self, i: int, params, loss: float, seconds: float) -> None:
        arrays = {f"p{k}": np.asarray(v) for k, v in enumerate(jax.tree_util.tree_leaves(params))}
        buf = io.BytesIO()
        np.savez(buf, loss=loss, seconds=seconds, **arrays)
        atomic_write_bytes(self.out.path(self._name(i)), buf.getvalue())

    def remove(self, n: int) -> None:
        """The resume data of ``n`` frames, once the baseline is written."""
        for i in range(n):
            self.out.discard(self._name(i))
        self.out.discard(f"{PROGRESS}/settings.json")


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
    kind: str = "rgb",
    brdf: str = "anisotropic",
    config=None,
    resume: bool = False,
) -> dict:
    """The frame-wise baseline of ``kind`` (rgb, svbrdf) into the output folder ``out`` (an
    :class:`export.outdir.OutputFolder`). ``features`` / ``fallback`` (and for svBRDF the loss weights of the
    training ``config``, by default the quick preset's) as a run's, so that a baseline compared with a run
    optimises the same loss the run trained on. ``resume``: go on with the frames an interrupted baseline in ``out``
    left (same settings); the result is the uninterrupted one's."""
    from tqdm import tqdm

    from ndae.export.media import write_png_sequence

    if kind not in KINDS:
        raise ValueError(f"unknown frame-wise kind '{kind}' ({', '.join(KINDS)})")
    if (out.root / CONFIG).exists():
        raise RunError(f"{out.root}: already holds a run; choose another --out")
    ex = load_exemplar(exemplar_path, size, frames or MAX_FRAMES, 0.0, 1.0)
    feats = load_features(features, seed=seed, fallback=fallback, exemplar=ex.frames, weights=weights)
    settings = {"kind": kind, "exemplar": str(Path(exemplar_path).resolve()), "frames": len(ex.frames)}
    settings.update(size=size, iters=iters, lr=lr, distance=distance, seed=seed, feature_net=feats.info)
    if kind == "rgb":
        loss = RGBVariant(feats, distance=distance).image_loss  # the RGB training loss, on the image itself
        init = jax.random.uniform(jax.random.PRNGKey(seed), (size, size, 3))
        optimise = _per_frame(loss, feats, init, iters, lr)
    else:
        cfg = svbrdf_frame_config(size, config, brdf, distance)
        settings["loss"] = cfg.to_dict()
        variant = SVBRDFVariant.from_config(cfg, feats)
        state = variant.noise(jax.random.PRNGKey(seed), size, svbrdf_channels(brdf))
        init = (state, jnp.log(jnp.float32(variant.intensity_init)))

        def loss(p, target, key):
            return variant.loss("local", _model(p), p[0], target, key)

        optimise = _per_frame(loss, lambda target: target, init, iters, lr)

    saved = _Progress(out, settings, init, resume)
    done = saved.done() if resume else []
    result, losses, seconds = [d[0] for d in done], [d[1] for d in done], sum(d[2] for d in done)
    n = len(ex.frames)
    bar = tqdm(total=n, initial=len(done), desc="framewise", unit="frame", disable=not progress, dynamic_ncols=True)
    for i in range(len(done), n):
        tic = time.perf_counter()
        x, value = optimise(jnp.asarray(ex.frames[i]), jax.random.PRNGKey(seed + 1))
        result.append(x)
        losses.append(float(value))
        dt = time.perf_counter() - tic
        seconds += dt
        saved.save(i, x, losses[-1], dt)
        bar.set_postfix(loss=f"{losses[-1]:.4g}")
        bar.update()
    bar.close()
    if kind == "rgb":
        extra = {}
        write_png_sequence(np.clip(np.stack(result), 0.0, 1.0), out.sequence("frames", n))
    else:
        extra = _write_svbrdf(out, variant, result)
    info = {
        "kind": "framewise",
        "model": kind,
        "exemplar": str(Path(exemplar_path).resolve()),
        "size": size,
        "frames": n,
        "iters_per_frame": iters,
        "lr": lr,
        "distance": distance,
        "seed": seed,
        "feature_net": feats.info,
        "exemplar_times": ex.times.tolist(),
        "final_losses": losses,
        **extra,
        "seconds": round(seconds, 2),
        "ndae_version": __version__,
        **host_info(),
    }
    write_json(out.path(CONFIG), info)
    saved.remove(len(result))
    return info


def _model(params) -> Model:
    """A frame's flash intensity as the svBRDF variant reads it (no vector field: the state is optimised itself)."""
    return Model(None, {"log_intensity": params[1]})


def _write_svbrdf(out, variant: SVBRDFVariant, result: list) -> dict:
    """Each frame's maps (``maps.npz``: diffuse, specular, roughness, height, float16), its renders under the
    capture flash (``frames/``) and the novel flashes (``relit/<light>/``); the learnt flash intensities for the
    config."""
    from ndae.export.media import write_png_sequence
    from ndae.renderer.geometry import LIGHTS, NOVEL_LIGHTS

    maps = [variant.maps(x[0]) for x in result]
    arrays = {f: np.stack([np.asarray(getattr(m, f)) for m in maps]).astype(np.float16) for f in maps[0]._fields}
    np.savez_compressed(out.path(MAPS), **arrays)
    for light, folder in [("centre", "frames"), *((light, f"relit/{light}") for light in NOVEL_LIGHTS)]:
        renders = [np.asarray(variant.render(_model(x), x[0], LIGHTS[light])) for x in result]
        write_png_sequence(np.clip(np.stack(renders), 0.0, 1.0), out.sequence(folder, len(renders)))
    return {"brdf": variant.brdf, "light_intensities": [float(jnp.exp(x[1])) for x in result]}


def load_framewise(run_dir: str | Path, sub: str = "frames") -> tuple[dict, np.ndarray]:
    """A baseline run's config and its frames (N, S, S, 3) in [0, 1] (``sub``: ``relit/<light>`` for an svBRDF
    baseline's novel flashes)."""
    from PIL import Image

    from .checkpoint import read_config

    run = Path(run_dir)
    info = read_config(run)
    if info.get("kind") != "framewise":
        raise RunError(f"{run / CONFIG}: not a frame-wise baseline run")
    n = info.get("frames")
    if not isinstance(n, int) or isinstance(n, bool) or n < 1:
        raise RunError(f"{run / CONFIG}: 'frames' must be a positive integer, got {n!r}")
    paths = [run / sub / f"frame_{i:04d}.png" for i in range(info["frames"])]
    missing = [p for p in paths if not p.exists()]
    if missing:
        raise RunError(f"{missing[0]}: missing baseline frame")
    return info, np.stack([np.asarray(Image.open(p).convert("RGB"), np.float32) / 255.0 for p in paths])
