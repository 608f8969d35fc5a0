"""Five quality figures of a synthesised sequence against its exemplar, in pixel space (no feature network).

They answer what a user looks at: does the sequence go the right way in time (``time_order``), do its frames look
like the exemplar up close (``structure``), is its first frame clean (``first_frame``), does it change as much as
the exemplar (``change``), and does its colour follow the exemplar's (``colour_path``). Definitions, as in the
README's "Quality figures":

- Pairing: synthesised frame i of n goes with the exemplar frame at normalised time u = i / (n - 1), both at the
  synthesis size (svBRDF runs: the centre-flash render).
- Colour statistics of a frame: per-channel mean, std and an 8-bin histogram per channel (fractions), one vector.
- Patch score p: the mean distance of each 5x5 RGB patch of the frame's top half to its nearest 5x5 patch of the
  exemplar frame's bottom half, on a scale whose 0 is that distance for the exemplar frame's own top half and whose
  1 is that of its top half with the pixels shuffled (right colours, no structure); the span is at least 0.05.
- Gradient energy: the mean magnitude of circular forward differences of the luminance.
"""

from __future__ import annotations

import dataclasses

import numpy as np
from jaxtyping import Float

PATCH = 5
HIST_BINS = 8
MIN_SPAN = 0.05
STRUCTURE_FRAMES = 25
PATCH_PASS = 0.5
STRUCTURE_GRADIENT = (0.5, 2.0)  # a frame's gradient-energy ratio that counts as "looks like the exemplar"
FIRST_FRAME_GRADIENT = (0.5, 1.5)  # stricter for the first frame: noise shows as extra gradient energy
TIME_ORDER_MARGIN = 0.15  # frames this close to u = 0.5 are their own mirror and are not counted
_LUMA = np.array([0.2126, 0.7152, 0.0722])

Frames = Float[np.ndarray, "n h w 3"]
ExemplarFrames = Float[np.ndarray, "m eh ew 3"]  # any count and size: paired and resized to the frames'
Image = Float[np.ndarray, "h w 3"]


def colour_stats(image: Image) -> Float[np.ndarray, " d"]:
    """Per-channel mean, std and 8-bin histogram (fractions of pixels) of an image in [0, 1]."""
    x = np.clip(np.asarray(image, np.float64).reshape(-1, 3), 0.0, 1.0)
    hist = [np.histogram(x[:, c], bins=HIST_BINS, range=(0.0, 1.0))[0] / len(x) for c in range(3)]
    return np.concatenate([x.mean(axis=0), x.std(axis=0), *hist])


def gradient_energy(image: Image) -> float:
    """Mean magnitude of the circular forward differences of the luminance."""
    y = np.asarray(image, np.float64) @ _LUMA
    dx, dy = np.roll(y, -1, axis=1) - y, np.roll(y, -1, axis=0) - y
    return float(np.mean(np.sqrt(dx * dx + dy * dy)))


def _patches(image: Image) -> Float[np.ndarray, "m d"]:
    """All 5x5 RGB patches that lie inside the image, flattened."""
    x = np.asarray(image, np.float64)
    win = np.lib.stride_tricks.sliding_window_view(x, (PATCH, PATCH), axis=(0, 1))  # (h', w', 3, 5, 5)
    return win.reshape(-1, 3 * PATCH * PATCH)


def _nearest_distance(queries: np.ndarray, pool: np.ndarray, chunk: int = 2048) -> float:
    """Mean Euclidean distance of each query patch to its nearest patch in the pool."""
    pool_sq = np.sum(pool * pool, axis=1)
    best = []
    for s in range(0, len(queries), chunk):
        q = queries[s : s + chunk]
        d2 = np.sum(q * q, axis=1)[:, None] + pool_sq[None, :] - 2.0 * q @ pool.T
        best.append(np.sqrt(np.maximum(d2.min(axis=1), 0.0)))
    return float(np.concatenate(best).mean())


def patch_score(frame: Image, exemplar: Image, seed: int = 0) -> float:
    """0 = as close to the exemplar's patches as another piece of the exemplar; 1 = as far as its shuffled pixels."""
    h = exemplar.shape[0] // 2
    if h < PATCH:
        raise ValueError(f"patch score needs frames of at least {2 * PATCH} pixels, got {exemplar.shape[0]}")
    pool = _patches(exemplar[h:])
    top = exemplar[:h]
    shuffled = np.random.default_rng(seed).permutation(top.reshape(-1, 3)).reshape(top.shape)
    d0 = _nearest_distance(_patches(top), pool)
    d1 = _nearest_distance(_patches(shuffled), pool)
    d = _nearest_distance(_patches(frame[: frame.shape[0] // 2]), pool)
    return (d - d0) / max(d1 - d0, MIN_SPAN)


def paired_exemplar(exemplar: ExemplarFrames, n: int) -> Frames:
    """The exemplar frame at the same normalised time u = i / (n - 1) for each of n synthesised frames."""
    u = np.linspace(0.0, 1.0, n)
    return exemplar[np.clip(np.round(u * (len(exemplar) - 1)).astype(int), 0, len(exemplar) - 1)]


@dataclasses.dataclass(frozen=True)
class Figures:
    time_order: float
    structure: float
    first_patch: float
    first_gradient_ratio: float
    change: float
    colour_path: float

    @property
    def first_frame_passes(self) -> bool:
        lo, hi = FIRST_FRAME_GRADIENT
        return self.first_patch <= PATCH_PASS and lo <= self.first_gradient_ratio <= hi

    def to_dict(self) -> dict[str, float | bool]:
        return {**dataclasses.asdict(self), "first_frame_passes": self.first_frame_passes}


def time_order(frames: Frames, exemplar: ExemplarFrames) -> float:
    """Fraction of frames (away from the middle) whose colour statistics are closer (L1) to the same-time exemplar
    frame than to the mirrored-time one."""
    n = len(frames)
    same, mirrored = paired_exemplar(exemplar, n), paired_exemplar(exemplar, n)[::-1]
    u = np.linspace(0.0, 1.0, n)
    keep = np.flatnonzero(np.abs(u - 0.5) >= TIME_ORDER_MARGIN)
    if len(keep) == 0:
        raise ValueError(f"time order needs frames away from the middle of the sequence, got {n}")
    wins = []
    for i in keep:
        s = colour_stats(frames[i])
        wins.append(np.abs(s - colour_stats(same[i])).sum() < np.abs(s - colour_stats(mirrored[i])).sum())
    return float(np.mean(wins))


def looks_like(frame: Image, exemplar: Image, seed: int = 0) -> tuple[float, float]:
    """(patch score, gradient-energy ratio) of one frame against its exemplar frame."""
    ge = gradient_energy(exemplar)
    return patch_score(frame, exemplar, seed), gradient_energy(frame) / max(ge, 1e-8)


def _looks_like_picks(frames: Frames, exemplar: ExemplarFrames, seed: int) -> dict[int, tuple[float, float]]:
    """:func:`looks_like` of up to 25 evenly spaced frames (frame 0 always among them), by frame index."""
    paired = paired_exemplar(exemplar, len(frames))
    picks = np.unique(np.linspace(0, len(frames) - 1, min(STRUCTURE_FRAMES, len(frames))).round().astype(int))
    return {int(i): looks_like(frames[i], paired[i], seed) for i in picks}


def _structure_fraction(scores: dict[int, tuple[float, float]]) -> float:
    lo, hi = STRUCTURE_GRADIENT
    return float(np.mean([p <= PATCH_PASS and lo <= g <= hi for p, g in scores.values()]))


def structure(frames: Frames, exemplar: ExemplarFrames, seed: int = 0) -> float:
    """Fraction of up to 25 evenly spaced frames with patch score <= 0.5 and gradient ratio in [1/2, 2]."""
    return _structure_fraction(_looks_like_picks(frames, exemplar, seed))


def change(frames: Frames, exemplar: ExemplarFrames) -> float:
    """L1 distance of the last and first frames' statistics, over the same for the exemplar (1 = as much change)."""
    ex = np.abs(colour_stats(exemplar[-1]) - colour_stats(exemplar[0])).sum()
    return float(np.abs(colour_stats(frames[-1]) - colour_stats(frames[0])).sum() / max(ex, 1e-8))


def colour_path(frames: Frames, exemplar: ExemplarFrames) -> float:
    """Mean distance of mean colours to the same-time exemplar frame's, over that of exemplar frame 0 repeated."""
    paired = paired_exemplar(exemplar, len(frames))
    target = paired.mean(axis=(1, 2))
    ours = np.linalg.norm(np.asarray(frames, np.float64).mean(axis=(1, 2)) - target, axis=-1).mean()
    static = np.linalg.norm(exemplar[0].mean(axis=(0, 1)) - target, axis=-1).mean()
    return float(ours / max(static, 1e-8))


def figures(frames: Frames, exemplar: ExemplarFrames, seed: int = 0) -> Figures:
    """All five figures of a synthesised sequence against the exemplar frames (both in [0, 1], the same size)."""
    frames, exemplar = np.asarray(frames, np.float64), np.asarray(exemplar, np.float64)
    if frames.shape[1:] != exemplar.shape[1:]:
        raise ValueError(f"frames of shape {frames.shape[1:]} but exemplar frames of shape {exemplar.shape[1:]}")
    if len(frames) < 2 or len(exemplar) < 2:
        raise ValueError(f"figures need at least 2 frames each, got {len(frames)} and {len(exemplar)}")
    scores = _looks_like_picks(frames, exemplar, seed)  # frame 0 pairs with exemplar frame 0: the first-frame test
    p0, g0 = scores[0]
    return Figures(
        time_order(frames, exemplar),
        _structure_fraction(scores),
        p0,
        g0,
        change(frames, exemplar),
        colour_path(frames, exemplar),
    )


# the figures' table columns (field, short header), shared by `ndae evaluate` and benchmarks/quality.py
COLUMNS = [
    ("time_order", "order"),
    ("structure", "struct."),
    ("first_patch", "p0"),
    ("first_gradient_ratio", "g0"),
    ("change", "change"),
    ("colour_path", "colour"),
]

DESCRIPTIONS = {
    "time_order": "fraction of frames whose colour statistics are closer to the same-time exemplar frame than to "
    "the mirrored-time one (goal >= 0.9)",
    "structure": f"fraction of frames with patch score <= {PATCH_PASS} and gradient-energy ratio in "
    f"[{STRUCTURE_GRADIENT[0]}, {STRUCTURE_GRADIENT[1]}] (goal >= 0.8)",
    "first_patch": f"patch score of frame 0: 0 = like the exemplar, 1 = like its shuffled pixels "
    f"(goal <= {PATCH_PASS})",
    "first_gradient_ratio": f"gradient energy of frame 0 over the exemplar's (goal {FIRST_FRAME_GRADIENT[0]}-"
    f"{FIRST_FRAME_GRADIENT[1]}; noise shows as > {FIRST_FRAME_GRADIENT[1]})",
    "change": "statistics change first -> last frame over the exemplar's (goal 0.5-2)",
    "colour_path": "mean-colour distance to the exemplar over that of frame 0 repeated (goal <= 0.5)",
}
