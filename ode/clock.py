"""A run's clock: where in the model's time each moment of the exemplar's own time lies.

A time-lapse can change in bursts (a capture gap, a sudden spread of rust) that a smooth field has to cover in a
frame interval or two. ``retime`` spreads the exemplar's frames over [t_S, t_E] by how much they change as well as by
their own times, so the field gets more model time where the exemplar changes fast; the run keeps both sets of
times, and sampling maps the user's times (the exemplar's clock) onto the model's, so sequences keep the exemplar's
timing.
"""

from __future__ import annotations

import dataclasses

import equinox as eqx
import jax.numpy as jnp
import numpy as np
from jaxtyping import Float

from .exemplar import Exemplar
from .features import random_multiscale
from .losses import gram_loss


@eqx.filter_jit
def _gram_step(features, x: Float[jnp.ndarray, "h w 3"], y: Float[jnp.ndarray, "h w 3"]):
    return gram_loss(features(x), features(y))


def frame_changes(features, frames: Float[np.ndarray, "n s s 3"]) -> Float[np.ndarray, " n-1"]:
    """Gram distance of each pair of consecutive frames under ``features``."""
    return np.array([float(_gram_step(features, jnp.asarray(a), jnp.asarray(b))) for a, b in zip(frames, frames[1:])])


def change_times(
    times: Float[np.ndarray, " n"], changes: Float[np.ndarray, " n-1"], share: float, cap: float = 0.0
) -> Float[np.ndarray, " n"]:
    """Frame times on the same span whose every interval is ``1 - share`` of its own share of the span plus
    ``share`` of its share of the total change (0: ``times`` unchanged). ``cap`` >= 1 bounds each interval at that
    many times its own share, the time above it spread over the other intervals by their shares (0: no bound), so
    one jump (a first frame unlike the rest) cannot take the clock from the whole process."""
    steps = np.diff(np.asarray(times, np.float64))
    changes = np.maximum(np.asarray(changes, np.float64), 0.0)
    total = changes.sum()
    mix = (1.0 - share) * steps / steps.sum() + (share * changes / total if total > 0 else share * steps / steps.sum())
    if cap:
        bound = cap * steps / steps.sum()
        while (over := mix > bound * (1 + 1e-12)).any():
            excess = (mix[over] - bound[over]).sum()
            mix[over] = bound[over]
            free = mix < bound
            mix[free] += excess * mix[free] / mix[free].sum()
    out = times[0] + (times[-1] - times[0]) * np.concatenate([[0.0], np.cumsum(mix)])
    out[-1] = times[-1]
    return out.astype(np.float32)


def _through(t, knots: np.ndarray, onto: np.ndarray) -> np.ndarray:
    """``t`` mapped piecewise linearly from ``knots`` onto ``onto``; the same outside the knots' span (the warm-up's
    times before t_S, which neither clock retimes)."""
    t = np.asarray(t, np.float64)
    inside = (t >= knots[0]) & (t <= knots[-1])
    return np.where(inside, np.interp(t, knots, onto), t).astype(np.float32)


@dataclasses.dataclass(frozen=True)
class Clock:
    """Matching knots: the exemplar frames' own times (``real``) and the times the run trained them at
    (``model``), both on [t_S, t_E]; piecewise linear between them."""

    real: Float[np.ndarray, " n"]
    model: Float[np.ndarray, " n"]

    def to_model(self, t: Float[np.ndarray, " m"]) -> Float[np.ndarray, " m"]:
        return _through(t, self.real, self.model)

    def to_real(self, t: Float[np.ndarray, " m"]) -> Float[np.ndarray, " m"]:
        return _through(t, self.model, self.real)

    @classmethod
    def of_run(cls, meta: dict) -> Clock | None:
        """A run's clock from its config.json (None: the run trained on the exemplar's own times)."""
        if "exemplar_clock" not in meta:
            return None
        return cls(np.asarray(meta["exemplar_clock"], np.float64), np.asarray(meta["exemplar_times"], np.float64))


def running_median(frames: Float[np.ndarray, "n h w c"], window: int) -> Float[np.ndarray, "n h w c"]:
    """Each pixel's median over ``window`` consecutive frames (odd; the ends repeat the first and last frame): a
    step that lasts keeps its place and size, a flicker of fewer than ``window // 2 + 1`` frames goes."""
    if window == 1:
        return frames
    half = window // 2
    padded = np.concatenate([frames[:1].repeat(half, 0), frames, frames[-1:].repeat(half, 0)])
    windows = np.lib.stride_tricks.sliding_window_view(padded, window, axis=0)  # (n, h, w, c, window)
    return np.median(windows, axis=-1).astype(frames.dtype)


def retimed(ex: Exemplar, share: float, window: int = 1, cap: float = 0.0) -> Exemplar:
    """``ex`` with its frames spread over its time span by their change as well (:func:`change_times`, each
    interval at most ``cap`` times its own share), measured by the Gram distance under the metrics' fixed random
    network on the frames' running median over ``window`` frames: a property of the exemplar, the same whichever
    loss features the run uses."""
    changes = frame_changes(random_multiscale(0), running_median(ex.frames, window))
    return dataclasses.replace(ex, times=change_times(ex.times, changes, share, cap))
