"""Sampling a trained run: fresh noise at t_I, one adaptive solve, frames saved at any times and any spatial size.

Deterministic for a given run, seed, size and frame count.
"""

from __future__ import annotations

import dataclasses
import functools
from collections.abc import Callable
from pathlib import Path

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from ndae import renderer

from .checkpoint import CHECKPOINT, RunError, checkpoint_iteration, load_checkpoint, load_config
from .clock import Clock
from .config import TrainConfig
from .dynamics import make_dynamics
from .projection import make_variant
from .solve import check_solve
from .train import make_optimizer, state_template


@dataclasses.dataclass
class LoadedRun:
    path: Path
    config: TrainConfig
    meta: dict
    variant: eqx.Module
    model: eqx.Module
    iteration: int

    @property
    def clock(self) -> Clock | None:
        """Where the exemplar's times lie in the model's (None: the same)."""
        return Clock.of_run(self.meta)

    def exemplar_times(self, times: Float[np.ndarray, " n"]) -> Float[np.ndarray, " n"]:
        """Model times on the exemplar's clock (what a manifest's ``time`` says; the same for a run not retimed)."""
        clock = self.clock
        return np.asarray(times, np.float32) if clock is None else clock.to_real(times)


def load_run(run_dir: str | Path, features=None) -> LoadedRun:
    """A run folder's config and latest checkpoint. ``features`` is only needed to evaluate losses."""
    run = Path(run_dir)
    cfg, meta = load_config(run)
    variant = make_variant(cfg, features)
    like = state_template(variant, cfg, make_optimizer(cfg.lr), checkpoint_iteration(run / CHECKPOINT) or 0)
    header, state = load_checkpoint(run / CHECKPOINT, like)
    return LoadedRun(run, cfg, meta, variant, state["model"], int(header["iter"]))


def frame_times(cfg: TrainConfig, n_frames: int, warmup: bool = False, clock: Clock | None = None) -> np.ndarray:
    """n_frames evenly over [t_S, t_E] of the exemplar's clock, as model times (``clock``: a retimed run's,
    :meth:`Clock.of_run`); with ``warmup``, frames at the same spacing before t_S from t_I on."""
    times = np.linspace(cfg.t_start, cfg.t_end, n_frames)
    if clock is not None:
        times = clock.to_model(times)
    if warmup:
        dt = (cfg.t_end - cfg.t_start) / max(n_frames - 1, 1)
        n_w = int(round((cfg.t_start - cfg.t_warmup) / dt))
        times = np.concatenate([np.linspace(cfg.t_warmup, cfg.t_start, n_w + 1)[:-1], times])
    return times.astype(np.float32)


SAMPLE_MAX_STEPS = 8192  # a sampled trajectory's step budget: far above any trained field's need (50-150)


@eqx.filter_jit
def _trajectory(dynamics, model, z0, t0, ts, max_steps):
    return dynamics.trajectory(model, z0, t0, ts, max_steps)


def sample_latents(
    loaded: LoadedRun,
    size: int,
    times: np.ndarray,
    seed: int = 0,
    max_steps: int = SAMPLE_MAX_STEPS,
    at_start: Callable[[Float[Array, "s s c"]], Float[Array, "s s c"]] | None = None,
) -> tuple[Float[Array, "n s s c"], int]:
    """Latent states at ``times`` from noise of the given spatial size (any multiple of the UNet's multiple).

    The trajectory is solved in two parts, the warm-up t_I..t_S and the process t_S..t_E; ``at_start`` may replace
    the state at t_S before the second (dynamics transfer). Times before t_S are warm-up frames."""
    cfg = loaded.config
    m = cfg.unet.multiple
    if size < m or size % m:
        raise ValueError(f"size {size} must be a positive multiple of {m} for this network")
    times = np.asarray(times, np.float32)
    before, after = times[times < cfg.t_start], times[times >= cfg.t_start]
    dynamics = make_dynamics(cfg)
    z0 = loaded.variant.noise(jax.random.PRNGKey(seed), size, cfg.unet.channels)
    if not dynamics.has_warmup:
        if len(before) or at_start is not None:
            raise RunError(
                f"{loaded.path / 'config.json'}: a zeroth-order run maps noise straight to each time of "
                f"[t_S, t_E]; it has no warm-up {'frames' if len(before) else 'state to carry a picture (transfer)'}"
            )
        zs, steps, ok = _trajectory(dynamics, loaded.model, z0, cfg.t_start, jnp.asarray(after), max_steps)
        return zs, int(steps)
    warm_ts = np.append(before, np.float32(cfg.t_start))
    warm, s1, ok = _trajectory(dynamics, loaded.model, z0, cfg.t_warmup, jnp.asarray(warm_ts), max_steps)
    check_solve(ok, s1, max_steps, cfg.t_warmup, cfg.t_start)
    z_start = warm[-1] if at_start is None else at_start(warm[-1])
    zs, s2, ok = _trajectory(dynamics, loaded.model, z_start, cfg.t_start, jnp.asarray(after), max_steps)
    check_solve(ok, s2, max_steps, cfg.t_start, cfg.t_end)
    return jnp.concatenate([warm[:-1], zs]), int(s1) + int(s2)


@dataclasses.dataclass(frozen=True)
class Sample:
    """A sampled trajectory: the latent states at the sampled times and the solver's step count, seen through the
    run's variant (its appearance for every variant; its svBRDF maps where the variant has maps)."""

    loaded: LoadedRun
    latents: Float[Array, "n s s c"]
    steps: int

    def images(self) -> Float[np.ndarray, "n s s 3"]:
        """The appearance in [0, 1] (svBRDF: the centre-flash render)."""
        variant, model = self.loaded.variant, self.loaded.model
        return np.clip(np.asarray(jax.vmap(lambda z: variant.appearance(model, z))(self.latents)), 0.0, 1.0)

    def maps(self) -> renderer.SvbrdfMaps | None:
        """The maps (leading axis = frame; clipped to their valid ranges, numpy), or None for a variant without."""
        if not self.loaded.variant.has_maps:
            return None
        return jax.vmap(self.loaded.variant.maps)(self.latents).numpy()


def sample(loaded: LoadedRun, size: int, times: np.ndarray, seed: int = 0) -> Sample:
    """The run's trajectory from the noise of ``seed`` at ``times`` and spatial size ``size``. The same run, seed,
    size and times give exactly the same states (``ndae sample``, ``relight``, ``export`` and ``view`` agree)."""
    return Sample(loaded, *sample_latents(loaded, size, times, seed))


def sample_images(loaded: LoadedRun, size: int, times: np.ndarray, seed: int = 0) -> tuple[np.ndarray, int]:
    """Appearance (N, S, S, 3) in [0, 1] at ``times``, plus the solver's step count."""
    s = sample(loaded, size, times, seed)
    return s.images(), s.steps


def require_svbrdf(loaded: LoadedRun, what: str) -> None:
    if not loaded.variant.has_maps:
        raise RunError(
            f"{loaded.path / 'config.json'}: is a '{loaded.config.kind}' run; {what} needs an svBRDF run "
            f"(ndae train --kind svbrdf)"
        )


def sample_maps(loaded: LoadedRun, size: int, times: np.ndarray, seed: int = 0) -> tuple[renderer.SvbrdfMaps, int]:
    """svBRDF maps (leading axis = frame; clipped to their valid ranges, numpy) at ``times``, and solver steps."""
    require_svbrdf(loaded, "sampling maps")
    s = sample(loaded, size, times, seed)
    return s.maps(), s.steps


@functools.partial(jax.jit, static_argnums=3)
def _render_frames(maps: renderer.SvbrdfMaps, lights, intensity, supersample: int):
    size = maps.height.shape[1]
    return jax.vmap(lambda m, light: renderer.render_footprint(m, size, 0, 0, light, intensity, supersample))(
        maps, lights
    )


def render_frames(loaded: LoadedRun, maps: renderer.SvbrdfMaps, lights) -> np.ndarray:
    """Flash renders (N, S, S, 3) in [0, 1] of per-frame maps, each pixel over its footprint as the run's
    appearance (``supersample``; not its capture vignetting); ``lights`` is one (x, y) for all frames or (N, 2)."""
    n = maps.height.shape[0]
    lights = np.broadcast_to(np.asarray(lights, np.float32), (n, 2))
    intensity = loaded.variant.intensity(loaded.model)
    return np.asarray(_render_frames(maps, jnp.asarray(lights), intensity, loaded.variant.supersample))
