"""Run configuration and the two presets (`paper`: METHOD.md's numbers; `quick`: sized for 2 CPU cores).

A config is plain data; it is written resolved into every run folder (``config.json``) so a run says exactly what
it trained with.
"""

from __future__ import annotations

import dataclasses
from typing import Any

from .unet import UNetConfig


@dataclasses.dataclass(frozen=True)
class PhaseConfig:
    """One training phase: its loss, iteration count and refresh rate R (paper Alg. 1)."""

    loss: str  # "global" (RGB), "init" or "local" (svBRDF)
    iters: int
    refresh: int = 6


@dataclasses.dataclass(frozen=True)
class TrainConfig:
    kind: str  # "rgb" or "svbrdf"
    preset: str
    size: int  # exemplar size (and the ODE size for RGB)
    frames: int  # exemplar frames after resampling
    t_warmup: float
    t_start: float
    t_end: float
    unet: UNetConfig
    phases: tuple[PhaseConfig, ...]
    lr: float = 5e-4
    lr_min: float = 1e-4
    plateau_patience: int = 2500
    eval_every: int = 500
    checkpoint_every: int = 500
    distance: str = "swd"  # "swd" or "gram"
    penalty_weight: float = 100.0
    rtol: float = 1e-2
    atol: float = 1e-2
    max_steps: int = 512  # solver step budget per training solve; exceeding it is a "stiff ODE" error
    features: str = "auto"  # "auto" | "vgg19" | "random"
    seed: int = 0

    @property
    def iters(self) -> int:
        return sum(p.iters for p in self.phases)

    def to_dict(self) -> dict[str, Any]:
        d = dataclasses.asdict(self)
        d["unet"] = self.unet.to_dict()
        return d

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> "TrainConfig":
        d = dict(d)
        d["unet"] = UNetConfig.from_dict(d["unet"])
        d["phases"] = tuple(PhaseConfig(**p) for p in d["phases"])
        fields = {f.name for f in dataclasses.fields(cls)}
        return cls(**{k: v for k, v in d.items() if k in fields})

    def with_iters(self, iters: int) -> "TrainConfig":
        """Scale every phase so that they add up to ``iters`` (at least one iteration each)."""
        total = self.iters
        phases, left = [], iters
        for i, p in enumerate(self.phases):
            n = left if i == len(self.phases) - 1 else max(1, round(p.iters * iters / total))
            phases.append(dataclasses.replace(p, iters=n))
            left -= n
        return dataclasses.replace(self, phases=tuple(phases))


def preset(kind: str, name: str) -> TrainConfig:
    if (kind, name) not in _PRESETS:
        raise ValueError(f"no preset '{name}' for kind '{kind}' (have: {sorted({n for _, n in _PRESETS})})")
    return _PRESETS[(kind, name)]


_RGB_PAPER = TrainConfig(
    kind="rgb", preset="paper", size=128, frames=100, t_warmup=-1.0, t_start=0.0, t_end=5.0,
    unet=UNetConfig(channels=12, widths=(32, 64, 128), attention=True),
    phases=(PhaseConfig("global", 50_000, 6),),
    eval_every=500, checkpoint_every=1000, plateau_patience=2500,
)

# quick: see README "What the quick preset trades away". Numbers measured on 2 cores (benchmarks/).
_RGB_QUICK = dataclasses.replace(
    _RGB_PAPER, preset="quick", size=32,
    unet=UNetConfig(channels=12, widths=(16, 32, 64), attention=False),
    phases=(PhaseConfig("global", 1500, 6),),
    lr=2e-3, lr_min=2.5e-4, eval_every=100, checkpoint_every=100, plateau_patience=400, features="auto",
)

_PRESETS = {("rgb", "paper"): _RGB_PAPER, ("rgb", "quick"): _RGB_QUICK}
