"""Run configuration and the two presets (`paper`: the paper's numbers, docs/method.md; `quick`: sized for 2 CPU cores).

A config is plain data; it is written resolved into every run folder (``config.json``) so a run says exactly what
it trained with.
"""

from __future__ import annotations

import dataclasses
import math
import types
import typing
from typing import Any

from .layers import TIME_ENCODINGS
from .losses import LOSSES
from .unet import UNetConfig


class ConfigError(ValueError):
    """A config value that is missing, of the wrong type or not finite; the message names the field."""


def from_plain(cls: type, d: Any, prefix: str = "") -> Any:
    """The dataclass ``cls`` from plain JSON data, every field checked against its annotation."""
    if not isinstance(d, dict):
        raise ConfigError(f"'{prefix.rstrip('.') or cls.__name__}' must be an object, got {type(d).__name__}")
    hints = typing.get_type_hints(cls)
    values = {}
    for f in dataclasses.fields(cls):
        if f.name in d:
            values[f.name] = _typed(hints[f.name], d[f.name], prefix + f.name)
        elif f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING:
            raise ConfigError(f"missing field '{prefix + f.name}'")
    return cls(**values)


def _typed(tp: Any, v: Any, name: str) -> Any:
    origin, args = typing.get_origin(tp), typing.get_args(tp)
    if dataclasses.is_dataclass(tp):
        return from_plain(tp, v, name + ".")
    if origin in (typing.Union, types.UnionType):
        if v is None and type(None) in args:
            return None
        (inner,) = [a for a in args if a is not type(None)]
        return _typed(inner, v, name)
    if origin is tuple:
        if not isinstance(v, (list, tuple)):
            raise ConfigError(f"field '{name}' must be a list, got {v!r}")
        return tuple(_typed(args[0], x, f"{name}[{i}]") for i, x in enumerate(v))
    if tp is bool and isinstance(v, bool):
        return v
    if tp is int and isinstance(v, int) and not isinstance(v, bool):
        return v
    if tp is float and isinstance(v, (int, float)) and not isinstance(v, bool):
        if not math.isfinite(v):
            raise ConfigError(f"field '{name}' must be a finite number, got {v!r}")
        return float(v)
    if tp is str and isinstance(v, str):
        return v
    kind = {bool: "true or false", int: "an integer", float: "a number", str: "a string"}.get(tp, str(tp))
    raise ConfigError(f"field '{name}' must be {kind}, got {v!r}"[:200])


# the loss terms' weights (the svBRDF local loss's; the RGB loss has the mean colour's, and both the distil loss's
# gradient weight): config fields that a phase may also set for itself
LOSS_WEIGHTS = (
    "colour_weight",
    "gradient_weight",
    "palette_weight",
    "relief_weight",
    "highlight_weight",
    "tint_weight",
    "specular_weight",
)
# every weight a phase may set for itself: the loss terms' and the kinetic-energy penalty's
PHASE_WEIGHTS = (*LOSS_WEIGHTS, "kinetic")


@dataclasses.dataclass(frozen=True)
class PhaseConfig:
    """One training phase: its loss, iteration count and refresh rate R (paper Alg. 1)."""

    loss: str  # "global" (RGB), "init" or "local" (svBRDF), "distil" (either: regression onto the teacher's states)
    iters: int
    refresh: int = 6  # R; R = 1 supervises only t_S (a warm-up-only phase)
    fresh_optimizer: bool = False  # start the phase with a new optimiser state
    lr: float | None = None  # the phase starts at this learning rate (None: carry on with the schedule)
    # > 0: the learning rate follows a cosine from the phase's ``lr`` down to ``lr_min`` over this many iterations
    # (the floor after them, so extending a run does not raise it again) instead of halving on plateaus
    decay: int = 0
    # svBRDF: this phase's crop size and crops per iteration (0: the config's ``crop`` / ``crops``), so crops can
    # grow from phase to phase (coarse to fine)
    crop: int = 0
    crops: int = 0
    # this phase's mean-colour weight and (svBRDF local loss) palette, relief, highlight, tint and specular weights
    # (None: the config's), so a term can weigh in one phase only (e.g. on whole frames and not on crops)
    colour_weight: float | None = None
    gradient_weight: float | None = None
    palette_weight: float | None = None
    relief_weight: float | None = None
    highlight_weight: float | None = None
    tint_weight: float | None = None
    specular_weight: float | None = None
    distance: str | None = None  # this phase's texture distance (None: the config's)
    # this phase's kinetic-energy penalty weight (None: the config's), e.g. to keep a regression's field smooth and
    # leave the frame phase after it free to sharpen
    kinetic: float | None = None
    # > 0 (a frame phase of a distilled run): the teacher's state for the cycle's noise is a second target beside the
    # frame, its ``distil`` loss at this weight added to the phase's, so the phase sharpens the texture where the
    # teacher put it instead of moving its layout
    anchor: float = 0.0

    @property
    def uses_teacher(self) -> bool:
        """Whether an iteration of this phase needs the teacher's state (a ``distil`` target, or an anchor)."""
        return self.loss == "distil" or self.anchor > 0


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
    # the zeroth-order teacher's schedule (ode.distil): a run with ``distil`` phases first trains the zeroth-order model
    # of this config on these phases (in the run's ``teacher/`` folder), then regresses the ODE onto its trajectory;
    # () for a run without one
    teacher_phases: tuple[PhaseConfig, ...] = ()
    # the teacher's network widths (() for the ODE's ``unet.widths``): a one-pass map and the ODE it teaches need not
    # be the same size; its other network settings are the ODE's
    teacher_widths: tuple[int, ...] = ()
    lr: float = 5e-4
    lr_min: float = 1e-4
    plateau_patience: int = 2500
    eval_every: int = 500
    checkpoint_every: int = 500
    distance: str = "swd"  # a name in ode.losses.LOSSES: "swd", "gram" or "swd_quadrants"
    penalty_weight: float = 100.0
    rtol: float = 1e-2
    atol: float = 1e-2
    max_steps: int = 512  # solver step budget per training solve; exceeding it is a "stiff ODE" error
    noise_std: float = 1.0  # standard deviation of the initial noise at t_I (the paper's: 1)
    kinetic: float = 0.0  # weight of the kinetic-energy penalty (ode.solve.solve_kinetic); 0 = the paper's loss
    features: str = "auto"  # "auto" (VGG-19 if its file is there, else the fallback) | "vgg19" | "random" | "pca"
    fallback_features: str = "random"  # "random" | "pca" (ode.features.exemplar_pca): what "auto" uses without VGG-19
    seed: int = 0
    warmup: str = "solve"  # z(t_S) from the noise: "solve" (paper), "euler", "direct", "seeded" (ode.dynamics)
    order: int = 1  # 1: the ODE dz/dt = f(t, z) (the paper's); 0: f(t, noise) is the state at t (ode.dynamics)
    keyframes: int = 0  # train on this many frames evenly spaced in time (first and last kept); 0: every frame
    until: float = 1.0  # train on the frames up to this fraction of [t_S, t_E] only (extrapolate past it)
    retime: float = 0.0  # the share of the frames' times set by how much they change (ode/clock.py); 0: their own
    # times, the paper's
    retime_window: int = 1  # frames in the running median that change is measured on (odd; 1: the frames as
    # captured): a flicker shorter than half the window, which the capture undoes, is not counted as change
    retime_cap: float = 0.0  # >= 1: no frame interval takes more than this many times its own share of the time (0:
    # no bound), so one jump cannot take the clock from the rest of the process
    # a distilled run: its teacher trains on the frames' own times, not the retimed ones, and the distil phases ask it
    # for its state at the frame time each of the ODE's times stands for. Retiming eases the ODE's field; a direct map
    # integrates nothing, and on copper_patinating one trained on the retimed frames misled its ODE
    teacher_own_times: bool = False
    # svBRDF only: the ODE runs at crop size; each iteration averages ``crops`` random crops (local loss) or pixel
    # shuffles (init loss) of the size x size exemplar frame
    crop: int = 0
    crops: int = 36
    brdf: str = "anisotropic"  # or "isotropic" (one roughness channel; the latent has one channel less)
    height_weight: float = 1.0  # init phase: weight of the squared penalty pulling the height map to zero
    colour_weight: float = 0.0  # weight of the mean-colour term (losses.mean_colour; svBRDF: per crop); 0: paper
    # distil phases (and anchors): weight of the SWD of the state's and the teacher's forward differences beside the
    # squared difference of their values (losses.distil: the teacher's contrast, which a regression smooths); 0: none
    gradient_weight: float = 0.0
    palette_weight: float = 0.0  # local phase: weight of the SWD of the crop's colours (losses.palette); 0: paper
    relief_weight: float = 0.0  # local phase: weight of the height's mean squared slope (glints); 0: paper
    highlight_weight: float = 0.0  # local phase: weight of the render's brightness over the crop's brightest
    # (losses.highlight: glints the photograph does not have); 0: paper
    tint_weight: float = 0.0  # local phase: weight of the specular albedo's mean squared distance from grey (a
    # dielectric's reflectance is grey, so a colour must be the diffuse's; metals need 0); 0: paper
    specular_weight: float = 0.0  # local phase: weight of the specular albedo's mean (a sparsity prior: a flash next
    # to the lens sees a near-mirror's lobe on a pixel or two, so specular it does not see costs nothing without it)
    # the flash intensity training starts from (learnt from there); 1: the paper's renderer unit. At 1 an albedo of
    # 1 renders (1/pi)^(1/2.2) = 0.59 at the frame's centre, so brighter pixels must come from the specular lobe
    intensity_init: float = 1.0
    vignetting: float = 0.0  # the capture camera's fall-off cos^k of the ray's angle in renders compared with the
    # exemplar (renderer.vignette; 4: a thin lens's natural vignetting); 0: paper, none
    supersample: int = 1  # samples per pixel side of those renders over the bilinear maps (renderer.render_footprint);
    # 1: the pixel centre, the paper's
    roughness_min: float = 0.0  # the smallest GGX alpha the maps hold (above renderer.ALPHA_MIN): under a flash next
    # to the lens a near-mirror's lobe is seen at a pixel or two only, so a rendered texture barely constrains it;
    # 0: the renderer's own clamp, the paper's

    @property
    def iters(self) -> int:
        return sum(p.iters for p in self.phases)

    def at_phase(self, phase: PhaseConfig) -> TrainConfig:
        """The config as ``phase`` trains it: with that phase's crop size and count, loss weights, texture distance and
        kinetic penalty where it sets them."""
        weights = {n: w for n in (*PHASE_WEIGHTS, "distance") if (w := getattr(phase, n)) is not None}
        return dataclasses.replace(self, crop=phase.crop or self.crop, crops=phase.crops or self.crops, **weights)

    def teacher_config(self) -> TrainConfig:
        """The zeroth-order run the ``distil`` phases learn from: this config, order 0, on ``teacher_phases`` and
        ``teacher_widths``, without the kinetic-energy penalty (it weighs the ODE's trajectory; the zeroth-order model
        has none) or a distil loss's gradient weight (it learns the frames), and with ``teacher_own_times`` not
        retimed."""
        own = dict(retime=0.0, retime_window=1, retime_cap=0.0) if self.teacher_own_times else {}
        unet = dataclasses.replace(self.unet, widths=self.teacher_widths) if self.teacher_widths else self.unet
        return dataclasses.replace(
            self,
            order=0,
            unet=unet,
            phases=self.teacher_phases,
            teacher_phases=(),
            teacher_widths=(),
            kinetic=0.0,
            gradient_weight=0.0,
            teacher_own_times=False,
            **own,
        )

    def locate(self, it: int) -> tuple[int, int]:
        """The index of the phase iteration ``it`` belongs to and ``it``'s index in that phase (the last phase for
        ``it`` past the end)."""
        first = 0
        for idx, phase in enumerate(self.phases[:-1]):
            if it < first + phase.iters:
                return idx, it - first
            first += phase.iters
        return len(self.phases) - 1, it - first

    def to_dict(self) -> dict[str, Any]:
        d = dataclasses.asdict(self)
        d["unet"] = self.unet.to_dict()
        return d

    @classmethod
    def from_dict(cls, d: Any) -> TrainConfig:
        """A config read back from JSON, each field checked against its type (:class:`ConfigError` names the
        field); keys that are not fields (a run's metadata) are ignored."""
        return from_plain(cls, d)

    def check(self) -> None:
        """One-line ConfigErrors for values out of range, and sizes the network or the crop loss cannot use."""
        self._check("phases")

    def _check(self, field: str) -> None:
        """``check``, naming this config's phase list ``field`` (a teacher's are its run's ``teacher_phases``)."""
        from .projection import VARIANTS

        choices = {
            "kind": tuple(VARIANTS),
            "distance": tuple(LOSSES),
            "brdf": ("anisotropic", "isotropic"),
            "features": ("auto", "vgg19", "random", "pca"),
            "fallback_features": ("random", "pca"),
            "warmup": ("solve", "euler", "direct", "seeded"),
        }
        values = {name: getattr(self, name) for name in choices}
        choices["unet.time_encoding"] = tuple(TIME_ENCODINGS)
        values["unet.time_encoding"] = self.unet.time_encoding
        for i, p in enumerate(self.phases):
            if p.distance is not None:
                choices[f"{field}[{i}].distance"], values[f"{field}[{i}].distance"] = choices["distance"], p.distance
        for name, allowed in choices.items():
            if values[name] not in allowed:
                raise ConfigError(f"field '{name}' must be one of {', '.join(allowed)}, got {values[name]!r}")
        losses = VARIANTS[self.kind].phases
        if not self.phases or any(p.loss not in losses for p in self.phases):
            raise ConfigError(f"field '{field}' must list at least one phase, each with a loss of {', '.join(losses)}")
        distils = any(p.loss == "distil" for p in self.phases)
        if distils != bool(self.teacher_phases):
            raise ConfigError("'distil' phases and 'teacher_phases' go together: the teacher is what they learn from")
        if self.teacher_phases:
            if self.order != 1:
                raise ConfigError(
                    f"this {self.kind} {self.preset} schedule distils a zeroth-order teacher into the ODE (order 1); "
                    f"for the zeroth-order model itself use --preset direct"
                )
            if any(p.loss == "distil" for p in self.teacher_phases):
                raise ConfigError(
                    "field 'teacher_phases' must not hold a 'distil' phase (the teacher learns the frames)"
                )
            if any(not w > 0 for w in self.teacher_widths):
                raise ConfigError(f"field 'teacher_widths' must list positive widths, got {list(self.teacher_widths)}")
            self.teacher_config()._check("teacher_phases")
        positive = {
            "size": self.size,
            "frames": self.frames,
            "lr": self.lr,
            "lr_min": self.lr_min,
            "plateau_patience": self.plateau_patience,
            "eval_every": self.eval_every,
            "checkpoint_every": self.checkpoint_every,
            "rtol": self.rtol,
            "atol": self.atol,
            "max_steps": self.max_steps,
            "noise_std": self.noise_std,
            "intensity_init": self.intensity_init,
            "supersample": self.supersample,
            "crops": self.crops,
            "unet.channels": self.unet.channels,
            "unet.heads": self.unet.heads,
            "unet.head_dim": self.unet.head_dim,
        }
        positive.update({f"{field}[{i}].iters": p.iters for i, p in enumerate(self.phases)})
        positive.update({f"{field}[{i}].refresh": p.refresh for i, p in enumerate(self.phases)})
        positive.update({f"unet.widths[{i}]": w for i, w in enumerate(self.unet.widths)})
        for name, v in positive.items():
            if not v > 0:
                raise ConfigError(f"field '{name}' must be positive, got {v!r}")
        if not self.unet.widths or any(p.lr is not None and not p.lr > 0 for p in self.phases):
            raise ConfigError("field 'unet.widths' must list at least one width, and a phase's lr must be positive")
        for name in ("penalty_weight", "kinetic", "height_weight", "vignetting", *LOSS_WEIGHTS):
            if getattr(self, name) < 0:
                raise ConfigError(f"field '{name}' must not be negative")
        for i, p in enumerate(self.phases):
            for name in PHASE_WEIGHTS:
                if (w := getattr(p, name)) is not None and w < 0:
                    raise ConfigError(f"field '{field}[{i}].{name}' must not be negative, got {w}")
            if p.decay < 0 or (p.decay and p.lr is None):
                raise ConfigError(f"field '{field}[{i}].decay' must be 0, or positive with the phase's own 'lr'")
            if p.anchor < 0 or (p.anchor and (p.loss == "distil" or not self.teacher_phases)):
                raise ConfigError(
                    f"field '{field}[{i}].anchor' must be 0, or positive on a frame phase of a run with a teacher "
                    f"(it weighs the teacher's state beside the frames), got {p.anchor!r}"
                )
        if not 0 <= self.roughness_min < 1:
            raise ConfigError(f"field 'roughness_min' must be in [0, 1), got {self.roughness_min!r}")
        if self.order not in (0, 1):
            raise ConfigError(f"field 'order' must be 0 or 1, got {self.order!r}")
        penalised = [f"{field}[{i}].kinetic" for i, p in enumerate(self.phases) if p.kinetic]
        if self.order == 0 and (self.kinetic or penalised):
            name = "kinetic" if self.kinetic else penalised[0]
            raise ConfigError(f"field '{name}' must be 0 for order 0 (there is no trajectory to integrate)")
        if self.keyframes == 1 or self.keyframes < 0:
            raise ConfigError(f"field 'keyframes' must be 0 (every frame) or at least 2, got {self.keyframes}")
        if not 0 < self.until <= 1:
            raise ConfigError(f"field 'until' must be in (0, 1], got {self.until!r}")
        if not 0 <= self.retime < 1:
            raise ConfigError(f"field 'retime' must be in [0, 1), got {self.retime!r}")
        if self.retime_window < 1 or self.retime_window % 2 == 0:
            raise ConfigError(f"field 'retime_window' must be an odd number of frames, got {self.retime_window}")
        if self.retime_window > 1 and not self.retime:
            raise ConfigError(
                f"field 'retime_window' is {self.retime_window} but 'retime' is 0: the window is where the retiming "
                "measures change, so without retiming it would do nothing"
            )
        if not (self.retime_cap == 0 or self.retime_cap >= 1) or (self.retime_cap and not self.retime):
            raise ConfigError(
                f"field 'retime_cap' must be 0 (no bound), or at least 1 with 'retime' on (an interval's bound, in "
                f"its own shares of the time), got {self.retime_cap!r} with retime {self.retime!r}"
            )
        if self.teacher_widths and not self.teacher_phases:
            raise ConfigError("field 'teacher_widths' is set but the run has no 'teacher_phases' (no teacher)")
        if self.teacher_own_times and not self.teacher_phases:
            raise ConfigError("field 'teacher_own_times' is on but the run has no 'teacher_phases' (no teacher)")
        if self.retime and (self.keyframes or self.until < 1):
            raise ConfigError(
                "field 'retime' needs every frame (no keyframes, until 1): it measures the change between all of "
                "them, which would pass the held-out frames' timing to the run"
            )
        if not self.t_warmup < self.t_start < self.t_end:
            raise ConfigError(
                f"times must increase: t_warmup {self.t_warmup} < t_start {self.t_start} < t_end {self.t_end}"
            )
        if any(p.crop < 0 or p.crops < 0 for p in self.phases):
            raise ConfigError("a phase's 'crop' and 'crops' must be positive, or 0 for the config's")
        for p in self.phases:
            VARIANTS[self.kind].check_config(self.at_phase(p))

    def with_iters(self, iters: int) -> TrainConfig:
        """Scale every phase so that they add up to ``iters`` (at least one iteration each); the teacher's phases
        scale by the same ratio."""
        if iters < len(self.phases):
            raise ConfigError(f"iters must be at least the number of phases ({len(self.phases)}), got {iters}")
        teacher = self.teacher_phases
        if teacher:
            teacher = _scaled(teacher, max(len(teacher), round(sum(p.iters for p in teacher) * iters / self.iters)))
        return dataclasses.replace(self, phases=_scaled(self.phases, iters), teacher_phases=teacher)

    def extended_to(self, iters: int) -> TrainConfig:
        """The same schedule with the last phase lengthened so the total is ``iters`` (resuming for longer keeps
        every iteration already done the same)."""
        extra = iters - self.iters
        if extra <= 0:
            return self
        last = self.phases[-1]
        return dataclasses.replace(
            self, phases=self.phases[:-1] + (dataclasses.replace(last, iters=last.iters + extra),)
        )


def _scaled(phases: tuple[PhaseConfig, ...], iters: int) -> tuple[PhaseConfig, ...]:
    """``phases`` scaled to add up to ``iters``, at least one iteration each."""
    total = sum(p.iters for p in phases)
    scaled, left = [], iters
    for i, p in enumerate(phases):
        after = len(phases) - 1 - i  # phases still to come, each keeps at least one iteration
        n = left if not after else min(max(1, round(p.iters * iters / total)), left - after)
        scaled.append(dataclasses.replace(p, iters=n, decay=p.decay and max(1, round(p.decay * n / p.iters))))
        left -= n
    return tuple(scaled)


def preset_order(kind: str, name: str) -> int:
    """The model order of a preset (1 where the kind has no such preset: ``preset`` then says so)."""
    return _PRESETS[(kind, name)].order if (kind, name) in _PRESETS else 1


def preset(kind: str, name: str) -> TrainConfig:
    if (kind, name) not in _PRESETS:
        raise ValueError(f"no preset '{name}' for kind '{kind}' (have: {sorted({n for _, n in _PRESETS})})")
    return _PRESETS[(kind, name)]


_RGB_PAPER = TrainConfig(
    kind="rgb",
    preset="paper",
    size=128,
    frames=100,
    t_warmup=-1.0,
    t_start=0.0,
    t_end=5.0,
    unet=UNetConfig(channels=12, widths=(32, 64, 128), attention=True),
    phases=(PhaseConfig("global", 50_000, 6),),
    eval_every=500,
    checkpoint_every=1000,
    plateau_patience=2500,
)

# the zeroth-order model's RGB schedule: the `direct` preset's, and the quick preset's teacher
_RGB_DIRECT_PHASES = (PhaseConfig("global", 600, 1, lr=3e-3), PhaseConfig("global", 4800, 6, lr=1e-3))

# quick: sized for 2 CPU cores (README, "What the quick preset trades away"). The ODE is distilled from a zeroth-order
# teacher (ode.distil; the `direct` preset's schedule, 2-3 minutes): 2,200 Alg. 1 iterations (R = 11: t_S and one time
# in each tenth of [t_S, t_E] per noise) regress its colours onto the teacher's states for the same noise, then 600 on
# the frames at a low rate (1e-4, below the floor, where the plateau schedule leaves it; a fresh optimiser state)
# sharpen what the regression blurred: at 3e-4 that phase grew extra spots and pale bands over the teacher's layouts for
# some noises, the figures' worst sequences (docs/quality.md, "Where the bad draws come from"), and at 1e-4 still for a
# few; anchored to the teacher's state at weight 0.1 (its distil loss beside the frame's) it keeps them
# (docs/quality.md, "The frame phase anchored to its teacher"). The first frame is one network pass with the noise kept
# in the hidden channels (warmup "seeded"), so every pixel keeps the seed the teacher's spots grow from (distil loss
# 0.031 against 0.074 with "direct" after 1,200 iterations). Trained on the frames alone (400 warm-up iterations, then
# 3,200 with R = 6, `warmup: direct`), the state at t_S was almost uniform and the process grew frame-sized forms from
# it: grey diagonal streaks or one frame-wide blob on rusting_steel where the exemplar forms round spots, with structure
# figures that passed them (docs/quality.md, "Distilled from the direct model"). Noise of std 0.5 at t_I starts the
# state mostly inside [0, 1]. The frames are retimed by half (retime 0.5, ode/clock.py; docs/quality.md, "Retiming on
# three seeds"). About 8-11 minutes.
_RGB_QUICK = dataclasses.replace(
    _RGB_PAPER,
    preset="quick",
    size=32,
    unet=UNetConfig(channels=12, widths=(16, 32, 64), attention=False),
    teacher_phases=_RGB_DIRECT_PHASES,
    phases=(
        PhaseConfig("distil", 2200, 11, lr=1e-3),
        PhaseConfig("global", 600, 6, fresh_optimizer=True, lr=1e-4, anchor=0.1),
    ),
    lr=3e-3,
    lr_min=2.5e-4,
    eval_every=100,
    checkpoint_every=100,
    plateau_patience=200,
    features="auto",
    noise_std=0.5,
    fallback_features="pca",
    warmup="seeded",
    retime=0.5,
)

# long: for a CPU left running for a quarter of an hour: the quick preset's recipe at 64^2, twice the resolution, so
# textures with detail of a few pixels at 32^2 keep it. Its teacher trains on the `direct` schedule at 64^2 (4
# minutes), then 1,500 distil iterations (R = 11) and 2,500 on the frames at 1e-4, anchored to the teacher at 0.1, as
# quick's. At 64^2 rusting_steel's regression stiffened the field (15 solver steps per segment by iteration 800, 1.3 s
# an iteration), so the distil phase carries the kinetic-energy penalty at 0.1 (3 steps) and the frame phase none,
# free to sharpen. The plateau schedule halves down to 5e-5 (with quick's floor the loss stopped falling early). The
# long preset before it trained 7,500 iterations on the frames without a teacher in 40-57 minutes, and this one is
# better on rusting_steel's Gram, SWD and colour path (three seeds) and on melting_honey's colour path, the figure
# that one missed (docs/quality.md, "The long preset distilled, its regression penalised").
_RGB_LONG = dataclasses.replace(
    _RGB_QUICK,
    preset="long",
    size=64,
    phases=(
        PhaseConfig("distil", 1500, 11, lr=1e-3, kinetic=0.1),
        PhaseConfig("global", 2500, 6, fresh_optimizer=True, lr=1e-4, anchor=0.1),
    ),
    lr_min=5e-5,
    plateau_patience=300,
    checkpoint_every=50,
)

# direct: the supplement's zeroth-order model (ode/dynamics.ZerothOrder: the network maps the noise and a time
# straight to the state; no ODE, so no warm-up frames and no transfer) on the quick recipe. An iteration is one
# network pass instead of a solve (0.023 s at 32^2 on 2 cores against 0.26 s), so it trains three times as
# many iterations in a quarter of the time (README, "The direct preset").
_RGB_DIRECT = dataclasses.replace(
    _RGB_QUICK,
    preset="direct",
    order=0,
    teacher_phases=(),
    phases=_RGB_DIRECT_PHASES,
    checkpoint_every=200,
    warmup="direct",  # the ODE's first frame with --order 1, as measured ("The direct preset")
    retime=0.0,  # not measured with the zeroth-order model
)

# svBRDF (docs/method.md): 256^2 flash-lit frames, ODE at 128^2 crops, 20k init iterations (R = 2) then 40k local-crop
# iterations (R = 6) with a fresh optimiser state; 2 levels 64/128, no attention; 9 map + 9 free channels.
_SVBRDF_PAPER = TrainConfig(
    kind="svbrdf",
    preset="paper",
    size=256,
    frames=100,
    t_warmup=-2.0,
    t_start=0.0,
    t_end=10.0,
    unet=UNetConfig(channels=18, widths=(64, 128), attention=False),
    phases=(PhaseConfig("init", 20_000, 2), PhaseConfig("local", 40_000, 6, fresh_optimizer=True, lr=5e-4)),
    crop=128,
    crops=36,
    eval_every=500,
    checkpoint_every=1000,
    plateau_patience=2500,
)

# the zeroth-order model's svBRDF schedule (the quick preset's teacher): a short init phase, 4,680 local iterations on
# 32^2 crops without the mean-colour term, then 600 on the whole frame with it. The init loss (renders of shuffled
# pixels against shuffled target pixels) is minimised by maps that are the same everywhere, and a direct map can
# settle there (honeycomb_melting after 1,200 init iterations: one constant frame at every time); 120 give the
# average look without that. The whole frame alone holds a texture's large shapes and the frame's contrast
# (watercolor_painting on crops only: its colour path missed, whatever the weights); the colour term on the crops cost
# honeycomb_melting its structure (0.96 -> 0.68), on whole frames only it brings the mean colour onto the exemplar's
# path (colour path 1.08 -> 0.16 on watercolor_painting, 0.55 -> 0.18 on honeycomb_melting) and keeps the crops'
# texture (README, "The direct preset").
_SVBRDF_TEACHER_PHASES = (
    PhaseConfig("init", 120, 1, lr=2e-3, colour_weight=0.0),
    PhaseConfig("local", 4680, 6, fresh_optimizer=True, lr=5e-4, colour_weight=0.0),
    PhaseConfig("local", 600, 6, crop=64, crops=1, lr=5e-4, colour_weight=1.0),
)

# the `direct` preset's: the same with a longer whole-frame phase (3,480 crop iterations, then 1,200 whole-frame ones).
# Only a whole frame shows the layout the texture sits in (the flash's streak, a band of patina), which copper keeps
# filling in late in its process: with 600 the direct map's last frame was closest to the exemplar's at 0.63 of the
# time, with 1,200 at 0.84 (docs/quality.md, "Where the svBRDF gap is"). On the six dataset runs (three exemplars, two
# seeds) Gram 0.0092 -> 0.0068 on average (copper_patinating 0.0150 -> 0.0078, honeycomb_melting seed 1 0.0098 ->
# 0.0033; higher on both watercolor_painting seeds, 0.0066 -> 0.0078, 0.0085 -> 0.0099), the colour path lower on five
# of six, in 236-325 s instead of 277-350 s. Only the whole frame (4,400 iterations) lost the time order (0.76 on
# copper). As the quick preset's teacher it made the distilled ODE better on copper (Gram 0.0204 -> 0.0143) and cost
# honeycomb_melting its time order (0.93 -> 0.84), so the teacher keeps the schedule above.
_SVBRDF_DIRECT_PHASES = (
    _SVBRDF_TEACHER_PHASES[0],
    dataclasses.replace(_SVBRDF_TEACHER_PHASES[1], iters=3480),
    dataclasses.replace(_SVBRDF_TEACHER_PHASES[2], iters=1200),
)

# the svBRDF settings sized for 2 CPU cores (the quick, direct and long presets'): 64^2 frames, 32^2 crops, 4 crops or
# shuffles, widths 16/32; as for RGB the first frame is the network's output at t_I (warmup "direct") and noise of std
# 0.5 at t_I starts the maps mostly in range. Its phases train the ODE on the frames, coarse to fine: 2,400 local
# iterations on crops, then 600 on the whole frame (3.5x a crop iteration's cost), from 5e-4 again (at the crops' floor
# honeycomb_melting's melt lagged), the mean-colour term on both (the quick preset before its teacher: docs/quality.md,
# "A higher learning-rate floor"). The learning-rate floor stays at 1e-4: 2.5e-4 (the RGB quick preset's) lowered Gram
# on five of the six dataset runs but gave the bundled copper exemplar, the demo's, a pixel grid and time order 0.74.
_SVBRDF_SMALL = dataclasses.replace(
    _SVBRDF_PAPER,
    preset="quick",
    size=64,
    crop=32,
    crops=4,
    unet=UNetConfig(channels=18, widths=(16, 32), attention=False),
    phases=(
        PhaseConfig("init", 120, 1, lr=2e-3),
        PhaseConfig("local", 2400, 6, fresh_optimizer=True, lr=5e-4),
        PhaseConfig("local", 600, 6, crop=64, crops=1, lr=5e-4),
    ),
    colour_weight=1.0,
    lr=2e-3,
    lr_min=1e-4,
    eval_every=50,
    checkpoint_every=100,
    plateau_patience=200,
    noise_std=0.5,
    warmup="direct",
)

# direct: the zeroth-order model on the quick recipe, coarse to fine with more iterations (_SVBRDF_DIRECT_PHASES).
_SVBRDF_DIRECT = dataclasses.replace(
    _SVBRDF_SMALL,
    preset="direct",
    order=0,
    phases=_SVBRDF_DIRECT_PHASES,
    colour_weight=0.0,
    checkpoint_every=200,
)

# quick: the ODE distilled from the zeroth-order model (ode.distil). The teacher is a zeroth-order run on these settings
# with _SVBRDF_TEACHER_PHASES (3-7 minutes on 2 cores), then 2,800 Alg. 1 iterations (R = 11: t_S and one time in
# each tenth of [t_S, t_E] per noise) regress the ODE's maps and height onto the teacher's states from 1e-3 (the cosine
# below; 5-8 minutes), beside the SWD of their forward differences at 10 (`gradient_weight`, losses.distil): the
# squared error alone averages what the ODE cannot place exactly, and copper_patinating's seed-2 ODE had half its
# exemplar's gradient energy (the structure figure's floor) after 3,850 iterations and lost its structure after
# 2,800 (0.50); with the term it keeps 0.67-0.80 of it and every figure after 2,800, Gram 0.0143 against 0.0159
# (docs/quality.md, "The teacher's contrast kept through the regression").
# Trained on the frames (the phases above) the ODE missed honeycomb_melting's structure on both seeds (0.72, 0.76): its
# melted honey a near-mirror whose glints hold all of its blue, where the direct map finds a rough specular and a
# diffuse that render it; the regression on the maps gives the ODE the teacher's layers (docs/quality.md).
# With the RGB quick preset's `seeded` first frame copper_patinating's Gram fell (0.0204 ->
# 0.0160) but the field stiffened (96 solver steps per trajectory, 19 minutes); the kinetic penalty at 0.1 kept it at
# 21 steps and took the gain with it, at 0.02 too (docs/quality.md, "Four more levers").
# The ODE trains on the frames retimed by half, no interval above 4x its share of the time, and its teacher on the
# frames' own times: on the frames' own times the ODE lagged honeycomb_melting's melt, a tenth of the time, where its
# teacher did not (time order 0.84 against 0.96); with both retimed, copper_patinating's ODE drifted from its teacher
# late in the process (structure 0.08, Gram 0.0088 -> 0.0282); with the teacher on its own times both hold
# (docs/quality.md, "The ODE retimed, its teacher not").
# The ODE's network is half as wide again as its teacher's (widths 24/48, 80,682 parameters, against the teacher's
# 16/32, `teacher_widths`), its learning rate on a cosine from 1e-3 to the floor over its iterations: at 16/32
# copper_patinating's seed-2 ODE drifted from a teacher that passes, its Gram rising from 0.009 to 0.038 over the
# process (structure 0.17), on a cosine too (0.19); at 24/48 it holds (0.93; 1.00 on the cosine), and on the plateau
# schedule, which halved its rate early, the wider ODE regressed honeycomb_melting worse than the narrow one
# (structure 0.80). The teacher keeps its width: at 32/64 it takes 1.5x its minutes, which the wider ODE leaves no
# room for (docs/quality.md, "A wider svBRDF quick ODE").
_SVBRDF_QUICK = dataclasses.replace(
    _SVBRDF_SMALL,
    unet=dataclasses.replace(_SVBRDF_SMALL.unet, widths=(24, 48)),
    teacher_widths=_SVBRDF_SMALL.unet.widths,
    teacher_phases=_SVBRDF_TEACHER_PHASES,
    phases=(PhaseConfig("distil", 2800, 11, lr=1e-3, decay=2800, gradient_weight=10.0),),
    retime=0.5,
    retime_cap=4.0,
    teacher_own_times=True,
)


# long: the quick recipe with the network twice as wide as quick's teacher's (32/64: 4x the convolutions' work), for
# teacher and ODE, and 7,700 iterations of regression on the cosine (twice quick's before its contrast term, which the
# long preset has not been measured with: its regression weighs the values alone), at quick's 64^2, so its figures
# compare with quick's directly: on copper_patinating seed 0 the wide teacher scores Gram 0.0063 against quick's
# teacher's 0.0085; on three seeds the long preset's ODE scored Gram 0.0112 against the quick preset's 0.0148 when
# quick's ODE was 16/32 (its seed 2 drifting from a teacher that passes, structure 0.17, which long held), the same
# time order, better on every other figure but the first frame's patch score (0.032 against 0.026); 21-27 minutes on 2
# cores. The long preset before it, the ODE on the frames at 128^2 without a teacher (53 minutes), and one distilled
# at 128^2 (the regression blurred the teacher's patches: structure 0.68) are in docs/quality.md ("A wider svBRDF long
# preset").
_SVBRDF_LONG = dataclasses.replace(
    _SVBRDF_QUICK,
    preset="long",
    unet=dataclasses.replace(_SVBRDF_QUICK.unet, widths=(32, 64)),
    teacher_widths=(),
    phases=(PhaseConfig("distil", 7700, 11, lr=1e-3, decay=7700),),
)


def configured(
    kind: str,
    name: str,
    *,
    size: int | None = None,
    seed: int = 0,
    features: str | None = None,
    brdf: str | None = None,
    iters: int | None = None,
    order: int | None = None,
    keyframes: int = 0,
    until: float = 1.0,
    retime: float | None = None,
    retime_window: int | None = None,
    retime_cap: float | None = None,
) -> TrainConfig:
    """A preset with what ``ndae train`` lets a user change (``ndae batch`` uses the same): another size (svBRDF:
    the crop keeps the preset's crop : frame ratio), seed, feature network, BRDF model, iteration count, model
    order, the training frames (key frames, the part of the time range) and their retiming, its window and cap (None:
    the preset's, which gives way to key frames and ``until``: it needs every frame)."""
    cfg = preset(kind, name)
    changes: dict[str, Any] = {"seed": seed, "order": cfg.order if order is None else order}
    changes.update(keyframes=keyframes, until=until)
    if features:
        changes["features"] = features
    if retime is not None:
        changes["retime"] = retime
    elif keyframes or until < 1:
        changes["retime"] = 0.0
    if not changes.get("retime", cfg.retime):  # the preset's window and cap act on a retiming only
        changes.update(retime_window=1, retime_cap=0.0)
    if retime_window is not None:
        changes["retime_window"] = retime_window
    if retime_cap is not None:
        changes["retime_cap"] = retime_cap
    cfg = dataclasses.replace(cfg, **changes)
    if size:
        from .projection import VARIANTS

        cfg = VARIANTS[kind].with_size(cfg, size)
    if brdf:
        cfg = with_brdf(cfg, brdf)
    return cfg.with_iters(iters) if iters else cfg


def with_brdf(cfg: TrainConfig, brdf: str) -> TrainConfig:
    """An svBRDF config with the anisotropic or isotropic model (the latent loses one channel for isotropic)."""
    from .projection import svbrdf_channels

    if cfg.kind != "svbrdf":
        raise ValueError("--brdf applies to --kind svbrdf only")
    free = cfg.unet.channels - svbrdf_channels(cfg.brdf)
    unet = dataclasses.replace(cfg.unet, channels=svbrdf_channels(brdf) + free)
    return dataclasses.replace(cfg, brdf=brdf, unet=unet)


_PRESETS = {
    ("rgb", "paper"): _RGB_PAPER,
    ("rgb", "quick"): _RGB_QUICK,
    ("rgb", "long"): _RGB_LONG,
    ("rgb", "direct"): _RGB_DIRECT,
    ("svbrdf", "paper"): _SVBRDF_PAPER,
    ("svbrdf", "quick"): _SVBRDF_QUICK,
    ("svbrdf", "long"): _SVBRDF_LONG,
    ("svbrdf", "direct"): _SVBRDF_DIRECT,
}

_LISTED = ("quick", "direct", "long", "paper")  # the command line's order; any other preset name follows
PRESET_NAMES = [*_LISTED, *sorted({name for _, name in _PRESETS} - set(_LISTED))]
