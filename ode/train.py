"""Training (paper Alg. 1, "online" with refreshes), shared by every variant.

Iteration i of a phase with refresh rate R: k = i mod R. k = 0: fresh noise at t_I, integrate to t_S, supervise
with the first frame. k = 1..R-1: continue from the last state (no gradient through the past) to a time drawn from
the k-th of R-1 equal strata of [t_S, t_E] (``supervision``; ``dynamics`` says what "integrate" and "the last state"
are for the model's order). One optimiser step per iteration: per-leaf unit-norm gradients, then
Adam; the learning rate halves on plateaus of a periodic inference loss, down to a floor, or, in a phase with a
``decay``, follows a cosine down to that floor.

Randomness of iteration i comes from ``fold_in(key(seed), i)``, and the checkpoint holds the whole state
(parameters, optimiser, online ODE state, schedule), so a resumed run reproduces an uninterrupted one exactly.
"""

from __future__ import annotations

import dataclasses
import functools
import json
import math
import os
import sys
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import optax
from jaxtyping import Array, Float, PRNGKeyArray

from . import __version__
from .checkpoint import (
    CHECKPOINT,
    CONFIG,
    LOG,
    RunError,
    RunLock,
    check_resumable,
    checkpoint_iteration,
    load_checkpoint,
    load_config,
    remove_stale_temporaries,
    save_checkpoint,
    truncate_log,
    write_json,
)
from .clock import retimed
from .config import PhaseConfig, TrainConfig
from .distil import TEACHER, Teacher, teacher_clock, teacher_state, teacher_states
from .dynamics import Dynamics, make_dynamics
from .exemplar import Exemplar, load_exemplar, training_frames
from .features import WeightsSource, load_features
from .host import host_info
from .memory import available_bytes, check_fits, train_bytes
from .projection import Model, make_variant
from .solve import check_solve
from .supervision import Supervision

EVAL_STEP_FACTOR = 4  # a whole trajectory t_I..t_E may take this many times a training segment's step budget
EVAL_NOISE_SEED = 7919  # the inference loss's fixed noise: seed + this, apart from every training draw


class NaNLossError(RuntimeError):
    """The loss became NaN/inf; the run stopped and its last good checkpoint is untouched."""


def normalize_leaves() -> optax.GradientTransformation:
    """Each parameter leaf's gradient scaled to unit norm, g / (|g| + 1e-8) (docs/method.md)."""
    return optax.stateless(lambda g, _p=None: jax.tree_util.tree_map(lambda x: x / (jnp.linalg.norm(x) + 1e-8), g))


@functools.cache
def _optimizer() -> optax.GradientTransformation:
    return optax.inject_hyperparams(lambda learning_rate: optax.chain(normalize_leaves(), optax.adam(learning_rate)))(
        learning_rate=0.0
    )


def make_optimizer(lr: float) -> optax.GradientTransformation:
    """Unit-norm leaves, then Adam; the learning rate is in the optimiser's state (``hyperparams``), ``lr`` at
    ``init``. Every learning rate shares one ``update``, so the compiled training step (which calls only that) is
    reused by every run of a process."""
    base = _optimizer()

    def init(params):
        state = base.init(params)
        state.hyperparams["learning_rate"] = jnp.asarray(lr, jnp.float32)
        return state

    return optax.GradientTransformation(init, base.update)


@dataclasses.dataclass
class Plateau:
    """Halve the learning rate when the inference loss has not improved (relative 1e-4) for ``patience`` iterations."""

    lr: float
    best: float = math.inf
    best_iter: int = 0

    def update(self, loss: float, it: int, patience: int, floor: float) -> bool:
        if loss < self.best * (1 - 1e-4):
            self.best, self.best_iter = loss, it
            return False
        if it - self.best_iter >= patience and self.lr > floor:
            self.lr = max(floor, self.lr * 0.5)
            self.best_iter = it
            return True
        return False


def cosine_lr(start: float, floor: float, local: int, decay: int) -> float:
    """The learning rate of a phase's iteration ``local`` on a cosine from ``start`` to ``floor`` over ``decay``
    iterations, ``floor`` after them: a function of the iteration alone, so it is not moved by the inference loss's
    noise (which the plateau schedule halves on) and a resumed run has it exactly."""
    u = min(local, decay) / decay
    return floor + (start - floor) * 0.5 * (1 + math.cos(math.pi * u))


def make_train_step(opt: optax.GradientTransformation, cfg: TrainConfig, dynamics: Dynamics) -> Callable:
    """The jitted optimiser step of Alg. 1; ``step(variant, phase, model, opt_state, carry, t0, t1, target, key,
    anchor)`` (``anchor``: None, or the teacher's state and its weight for a phase anchored to it)."""
    return _train_step(opt.update, float(cfg.kinetic), dynamics)


@functools.lru_cache(maxsize=8)
def _train_step(update: Callable, kinetic: float, dynamics: Dynamics) -> Callable:
    """One step function per (optimiser, penalty, dynamics), so that runs of one process share its compilations (a
    resumed run, another learning rate, another exemplar of the same preset and size): the rest of what it depends on
    is its arguments (the variant's settings, the shapes), each compiled once."""

    @eqx.filter_jit
    def step(variant, phase: str, model: Model, opt_state, carry, t0, t1, target, key, anchor=None):
        def loss_fn(m):
            z1, carry1, energy, steps, ok = dynamics.advance(m, carry, t0, t1)
            loss = variant.loss(phase, m, z1, target, key) + kinetic * energy
            if anchor is not None:
                state, weight = anchor
                loss = loss + weight * variant.loss("distil", m, z1, state, key)
            return loss, (carry1, steps, ok)

        (loss, (carry1, steps, ok)), grads = eqx.filter_value_and_grad(loss_fn, has_aux=True)(model)
        params = eqx.filter(model, eqx.is_inexact_array)
        updates, opt_state = update(grads, opt_state, params)
        model = eqx.apply_updates(model, updates)
        return model, opt_state, loss, carry1, steps, ok

    return step


def make_inference(
    cfg: TrainConfig, dynamics: Dynamics, exemplar: Exemplar, teacher: Teacher | None = None
) -> Callable:
    """The inference loss that drives the plateau schedule: one trajectory from fixed noise at t_I, scored at six
    fixed times in [t_S, t_E] against the frames shown then (a ``distil`` phase: the teacher's states for the same
    noise). ``inference(variant, phase, model, size)`` (``size``: the phase's ODE size) returns (loss, the six
    appearances (the preview), solver steps)."""
    max_steps = EVAL_STEP_FACTOR * cfg.max_steps
    ts = np.linspace(cfg.t_start, cfg.t_end, 6).astype(np.float32)
    targets = exemplar.frames[exemplar.index_at(ts)]
    evaluate = _evaluate_trajectory(dynamics, float(cfg.t_warmup), max_steps)

    def inference(variant, phase: str, model, size: int) -> tuple[float, np.ndarray, int]:
        z0 = variant.noise(jax.random.PRNGKey(cfg.seed + EVAL_NOISE_SEED), size, cfg.unet.channels)
        wanted = teacher_states(teacher, z0, jnp.asarray(ts)) if phase == "distil" else targets
        loss, images, steps, ok = evaluate(
            variant, phase, model, z0, jnp.asarray(ts), wanted, jax.random.PRNGKey(cfg.seed + 1)
        )
        check_solve(ok, steps, max_steps, cfg.t_warmup, cfg.t_end)
        return float(loss), np.asarray(images), int(steps)

    return inference


@functools.lru_cache(maxsize=8)
def _evaluate_trajectory(dynamics: Dynamics, t_warmup: float, max_steps: int) -> Callable:
    """The inference loss's jitted trajectory and scores, one per (dynamics, t_I, budget) as :func:`_train_step`."""

    @eqx.filter_jit
    def evaluate(variant, phase, model, z0, ts, targets, key):
        zs, steps, ok = dynamics.trajectory(model, z0, t_warmup, ts, max_steps)
        keys = jax.random.split(key, ts.shape[0])
        losses = jax.vmap(lambda z, y, k: variant.loss(phase, model, z, y, k))(zs, targets, keys)
        images = jax.vmap(lambda z: variant.appearance(model, z))(zs)
        return jnp.mean(losses), images, steps, ok

    return evaluate


def state_template(variant, cfg: TrainConfig, opt, it: int = 0) -> dict[str, Any]:
    """A fresh training state (model, optimiser state, online ODE state): the start of a run and the structure a
    checkpoint written at iteration ``it`` is read into (its ODE state has the size of the phase that wrote it)."""
    model = variant.init_model(cfg.unet, jax.random.PRNGKey(cfg.seed))
    ode_size = variant.ode_size(cfg.at_phase(cfg.phases[cfg.locate(max(it - 1, 0))[0]]))
    return {
        "model": model,
        "opt_state": opt.init(eqx.filter(model, eqx.is_inexact_array)),
        "z": jnp.zeros((ode_size, ode_size, cfg.unet.channels)),
    }


def _preview(images: np.ndarray, path: Path) -> None:
    from PIL import Image

    strip = np.concatenate(list(np.clip(images, 0, 1)), axis=1)
    path.parent.mkdir(parents=True, exist_ok=True)
    Image.fromarray((strip * 255 + 0.5).astype(np.uint8)).save(path)


def _resolve_run(
    run: Path, cfg: TrainConfig, resume: bool, extend_to: int | None, exemplar_path
) -> tuple[TrainConfig, str | Path]:
    """The config and exemplar a call of :func:`train` uses: a resumed run's own (checked to be the same kind of run,
    lengthened to ``extend_to``), else ``cfg``, in a folder that is new, empty or left by a start killed early."""
    if run.exists() and not run.is_dir():
        raise RunError(f"--out {run}: is a file, not a run folder")
    if resume:
        saved = check_resumable(run, cfg)
        cfg, _ = load_config(run)  # a resumed run keeps its own config ...
        if extend_to:
            cfg = cfg.extended_to(extend_to)  # ... lengthened on request
        saved_exemplar = saved.get("exemplar")
        if saved_exemplar is not None:
            if not Path(saved_exemplar).exists():
                raise RunError(
                    f"{saved_exemplar}: the run's exemplar (path from {run / CONFIG}) no longer exists; "
                    f"move it back, or edit 'exemplar' in {CONFIG}"
                )
            if exemplar_path is not None and Path(exemplar_path).resolve() != Path(saved_exemplar):
                print(
                    f"ndae: --resume trains on the run's own exemplar {saved_exemplar} (from {CONFIG}), not "
                    f"{exemplar_path}",
                    file=sys.stderr,
                )
            exemplar_path = saved_exemplar
    elif (run / CONFIG).exists():
        raise RunError(f"{run}: already holds a run; pass --resume to continue it or choose another --out")
    # a folder holding only the lock or temporaries of a start that was killed early counts as empty
    elif run.is_dir() and any(p.name != RunLock.NAME and p.suffix != ".tmp" for p in run.iterdir()):
        raise RunError(f"--out {run}: is not empty and holds no ndae run; choose a new or empty folder")
    return cfg, exemplar_path


@dataclasses.dataclass
class _Progress:
    """What changes from one iteration to the next, and what a checkpoint holds besides the iteration count."""

    model: Model
    opt_state: Any
    z: Any  # the online state the next iteration continues from
    t0: float  # its time
    plateau: Plateau

    @classmethod
    def start(cls, run: Path, like: dict, cfg: TrainConfig, resume: bool) -> tuple[int, _Progress]:
        """(first iteration, state): a fresh run's, or a resumed run's from its checkpoint (its log cut to match)."""
        header: dict[str, Any] = {"iter": 0, "lr": cfg.lr, "plateau_best": math.inf, "plateau_iter": 0}
        state, t0 = like, cfg.t_warmup
        if resume and (run / CHECKPOINT).exists():
            header, state = load_checkpoint(run / CHECKPOINT, like)
            t0 = float(header["t0"])
        if resume:
            truncate_log(run / LOG, int(header["iter"]))
        plateau = Plateau(float(header["lr"]), float(header["plateau_best"]), int(header["plateau_iter"]))
        progress = cls(state["model"], state["opt_state"], state["z"], t0, plateau)
        progress.set_lr()
        return int(header["iter"]), progress

    def set_lr(self) -> None:
        self.opt_state.hyperparams["learning_rate"] = jnp.asarray(self.plateau.lr, jnp.float32)

    def save(self, path: Path, it: int) -> None:
        p = self.plateau
        header = {"iter": it, "lr": p.lr, "plateau_best": p.best, "plateau_iter": p.best_iter, "t0": self.t0}
        save_checkpoint(path, header, {"model": self.model, "opt_state": self.opt_state, "z": self.z})


@dataclasses.dataclass(frozen=True)
class _Loop:
    """What every iteration of one :func:`train` call shares."""

    run: Path
    cfg: TrainConfig
    phase_cfgs: tuple[TrainConfig, ...]  # the config as each phase trains it (a phase may set its own crops)
    variants: tuple[Any, ...]  # one per phase, built from its config
    opt: optax.GradientTransformation
    steps: tuple[Callable, ...]  # one per phase (a phase may set its own kinetic penalty)
    inference: Callable
    supervision: Supervision
    frames: np.ndarray  # numpy: indexing a device array with a new Python int would compile each time
    key: PRNGKeyArray  # iteration i draws from fold_in(key, i)
    teacher: Teacher | None  # what ``distil`` phases learn from

    def enter_phase(self, p: _Progress, i: int) -> tuple[Any, int, int]:
        """The phase of iteration ``i``, its index and the iteration's index in it; at a phase's first iteration,
        its own optimiser and learning rate (a new loss, or new crops, start a new plateau record)."""
        idx, local = self.cfg.locate(i)
        phase = self.cfg.phases[idx]
        if local == 0:
            if phase.loss == "distil":  # the teacher's renders are the targets: its flash, not one of our own
                p.model = eqx.tree_at(lambda m: m.extra, p.model, self.teacher.model.extra)
            if phase.fresh_optimizer:
                p.opt_state = self.opt.init(eqx.filter(p.model, eqx.is_inexact_array))
            if phase.lr is not None or phase.fresh_optimizer or phase.crop or phase.crops:
                p.plateau = Plateau(p.plateau.lr if phase.lr is None else phase.lr, best_iter=i)
            p.set_lr()
        return phase, idx, local

    def keys(self, i: int) -> tuple[PRNGKeyArray, PRNGKeyArray, PRNGKeyArray]:
        """Iteration ``i``'s draws: its refresh noise, its time in the stratum and its loss."""
        nkey, tkey, lkey = jax.random.split(jax.random.fold_in(self.key, i), 3)
        return nkey, tkey, lkey

    def targets(self, phase: PhaseConfig, noise: Array | None, t: float, frame) -> tuple[Any, tuple[Any, Any] | None]:
        """The step's target and anchor at time ``t``: a ``distil`` phase's target is the teacher's state for
        ``noise``, any other's the ``frame``; an anchored phase adds that state with its weight (else None). The
        teacher runs only where ``phase.uses_teacher``."""
        state = teacher_state(self.teacher, noise, jnp.float32(t)) if phase.uses_teacher else None
        target = state if phase.loss == "distil" else frame
        return target, ((state, jnp.float32(phase.anchor)) if phase.anchor else None)

    def compile(self, first_phase: int, stop: threading.Event) -> None:
        """Compile the step and the inference loss of every phase from ``first_phase`` on, by running each once on
        zeros of the training state's shapes (the results are thrown away; the programs stay in the process's jit
        caches, so the phase's first iteration starts at once); ``stop`` set ends it after the current program."""
        for idx in range(first_phase, len(self.cfg.phases)):
            phase, cfg, variant = self.cfg.phases[idx], self.phase_cfgs[idx], self.variants[idx]
            size = variant.ode_size(cfg)
            model = _zeros_of(variant.init_model, cfg.unet, self.key)
            opt_state = _zeros_of(self.opt.init, eqx.filter(model, eqx.is_inexact_array))
            z = jnp.zeros((size, size, cfg.unet.channels))
            target, anchor = self.targets(phase, z, cfg.t_start, self.frames[0])
            t0, t1 = jnp.float32(cfg.t_warmup), jnp.float32(cfg.t_start)
            if stop.is_set():
                return
            step = self.steps[idx]
            jax.block_until_ready(step(variant, phase.loss, model, opt_state, z, t0, t1, target, self.key, anchor))
            if stop.is_set():
                return
            self.inference(variant, phase.loss, model, size)

    def iteration(self, p: _Progress, i: int) -> dict[str, Any]:
        """One step of Alg. 1 on ``p``; returns the log record."""
        phase, idx, local = self.enter_phase(p, i)
        cfg, variant = self.phase_cfgs[idx], self.variants[idx]
        if phase.decay:
            p.plateau.lr = cosine_lr(phase.lr, cfg.lr_min, local, phase.decay)
            p.set_lr()
        size = variant.ode_size(cfg)
        # a teacher has a state at every time, so distil phases are supervised at dense times even on key frames
        supervision = (
            dataclasses.replace(self.supervision, sparse=False) if phase.loss == "distil" else self.supervision
        )
        refresh = supervision.refresh(phase.refresh)
        k = local % refresh
        nkey, tkey, lkey = self.keys(i)
        if k == 0:
            p.z, p.t0 = variant.noise(nkey, size, cfg.unet.channels), cfg.t_warmup
        t1, j = supervision.pick(k, refresh, float(jax.random.uniform(tkey)))
        tic = time.perf_counter()
        t0 = jnp.float32(p.t0)
        noise = None  # the teacher's state is for the cycle's noise, drawn again from the cycle's first key
        if phase.uses_teacher:
            noise = variant.noise(self.keys(i - k)[0], size, cfg.unet.channels)
        target, anchor = self.targets(phase, noise, t1, self.frames[j])
        model, opt_state, loss, carry, steps, ok = self.steps[idx](
            variant, phase.loss, p.model, p.opt_state, p.z, t0, jnp.float32(t1), target, lkey, anchor
        )
        loss = float(loss)
        check_solve(ok, steps, cfg.max_steps, p.t0, t1)
        if not math.isfinite(loss):
            ckpt = self.run / CHECKPOINT
            raise NaNLossError(
                f"{self.run}: loss became {loss} at iteration {i} (t={t1:.3f}); stopped, the last good checkpoint "
                f"({ckpt.name}, iteration {checkpoint_iteration(ckpt)}) is untouched"
            )
        rec = {
            "iter": i,
            "loss": loss,
            "steps": int(steps),
            "lr": p.plateau.lr,
            "seconds": round(time.perf_counter() - tic, 4),
            "phase": phase.loss,
            "t0": round(p.t0, 4),
            "t1": round(t1, 4),
        }
        p.model, p.opt_state, p.z, p.t0 = model, opt_state, carry, t1
        if (i + 1) % cfg.eval_every == 0 or i + 1 == cfg.iters:
            rec["eval_loss"], images, rec["eval_steps"] = self.inference(variant, phase.loss, p.model, size)
            if not phase.decay and p.plateau.update(rec["eval_loss"], i + 1, cfg.plateau_patience, cfg.lr_min):
                p.set_lr()
            _preview(images, self.run / "previews" / f"iter_{i + 1:06d}.png")
        return rec


def _zeros_of(fn: Callable, *args):
    """What ``fn(*args)`` returns, with every array zeros of its shape: a state of the right shapes made without
    running (and compiling) the initialiser ``fn``."""
    shapes = eqx.filter_eval_shape(fn, *args)
    return jax.tree_util.tree_map(lambda s: jax.device_put(np.zeros(s.shape, s.dtype)), shapes)


def _ode_loop(
    run: Path,
    cfg: TrainConfig,
    features,
    exemplar: Exemplar,
    opt: optax.GradientTransformation,
    teacher: Teacher | None,
) -> _Loop:
    """What the ODE's iterations share (``teacher``: the trained one the ``distil`` phases learn from)."""
    dynamics = make_dynamics(cfg)
    phase_cfgs = tuple(cfg.at_phase(p) for p in cfg.phases)
    return _Loop(
        run,
        cfg,
        phase_cfgs,
        tuple(make_variant(c, features) for c in phase_cfgs),
        opt,
        tuple(make_train_step(opt, c, make_dynamics(c)) for c in phase_cfgs),
        make_inference(cfg, dynamics, exemplar, teacher),
        Supervision(exemplar, sparse=cfg.keyframes > 0),
        exemplar.frames,
        jax.random.PRNGKey(cfg.seed),
        teacher,
    )


class _Compiling:
    """The ODE's programs compiling on a thread while its teacher trains: the same programs the ODE then runs, so the
    run's numbers are unchanged, and about a minute of compiling leaves the ODE's start. The thread runs at the
    lowest priority, so that it takes the time the teacher's steps leave (at normal priority, on two cores, it
    slowed the teacher by most of what it saved). Started only where the teacher has iterations left and both runs'
    memory fits at once. A failure here is left to the ODE's own first step, which compiles the same again."""

    def __init__(
        self, run: Path, cfg: TrainConfig, features, exemplar: Exemplar, start: int, clock: tuple[Array, Array] | None
    ) -> None:
        self.stop = threading.Event()
        self.thread = threading.Thread(target=lambda: None)  # started only if replaced below
        teacher_cfg = cfg.teacher_config()
        teacher_done = checkpoint_iteration(run / TEACHER / CHECKPOINT) or 0
        free = available_bytes()
        if teacher_done >= teacher_cfg.iters or (
            free is not None and train_bytes(cfg) + train_bytes(teacher_cfg) > free
        ):
            return
        init = make_variant(teacher_cfg, features).init_model
        stand_in = Teacher(
            _zeros_of(init, teacher_cfg.unet, jax.random.PRNGKey(0)),
            make_variant(cfg, features).shown_channels(cfg),
            clock,  # the teacher's, so its programs are the ones the ODE then runs
        )
        loop = _ode_loop(run, cfg, features, exemplar, make_optimizer(cfg.lr), stand_in)

        def work():
            if sys.platform.startswith("linux"):  # a thread's id is a task there (elsewhere it could name a process)
                try:
                    os.setpriority(os.PRIO_PROCESS, threading.get_native_id(), 19)
                except OSError:
                    pass
            try:
                loop.compile(cfg.locate(start)[0], self.stop)
            except Exception:  # noqa: BLE001 - the ODE's first step compiles again and reports what is wrong
                pass

        self.thread = threading.Thread(target=work, name="ndae-compile", daemon=True)
        self.thread.start()

    def finish(self) -> None:
        """Wait for the programs (at once where the thread never started)."""
        if self.thread.is_alive():
            self.thread.join()

    def cancel(self) -> None:
        """Stop after the program being compiled (an interrupted teacher)."""
        self.stop.set()
        self.finish()


def _run_meta(
    cfg: TrainConfig, exemplar_path, features, whole: Exemplar, exemplar: Exemplar, own_times: np.ndarray
) -> dict[str, Any]:
    """config.json: the config, where the exemplar is, the feature network, the times (and with ``retime`` the
    frames' own times: the run's :class:`~ode.clock.Clock`), the device and the libraries."""
    clock = {"exemplar_clock": own_times.tolist()} if cfg.retime else {}
    return {
        **cfg.to_dict(),
        "exemplar": str(Path(exemplar_path).resolve()),
        "feature_net": features.info,
        "ndae_version": __version__,
        "exemplar_times": whole.times.tolist(),
        "training_times": exemplar.times.tolist(),
        **clock,
        **host_info(),
    }


def train(
    exemplar_path: str | Path,
    run_dir: str | Path,
    cfg: TrainConfig,
    *,
    resume: bool = False,
    extend_to: int | None = None,
    progress: bool = True,
    stop_after: int | None = None,
    time_budget: float | None = None,
    weights: WeightsSource = WeightsSource(),
) -> dict[str, Any]:
    """Train (or resume) a run; a resumed run uses its saved config, with ``extend_to`` total iterations if given.
    ``stop_after`` ends early after that many iterations in total, as an interruption
    would (the test of resume uses it); ``time_budget`` (seconds) ends early, with a checkpoint, once this call has
    trained that long (the demo uses it to bound its wall time). The config keeps its full iteration count, so
    ``--resume`` can finish the run. ``weights``: where VGG-19 is looked for (``features: auto`` / ``vgg19``)."""
    from tqdm import tqdm

    started = time.perf_counter()
    run = Path(run_dir)
    cfg, exemplar_path = _resolve_run(run, cfg, resume, extend_to, exemplar_path)
    cfg.check()
    check_fits(train_bytes(cfg), f"training at {cfg.size}x{cfg.size}", lambda s: train_bytes(cfg, s), cfg.unet.multiple)
    whole: Exemplar = load_exemplar(exemplar_path, cfg.size, cfg.frames, cfg.t_start, cfg.t_end)
    own_times = whole.times
    if cfg.retime:
        whole = retimed(whole, cfg.retime, cfg.retime_window, cfg.retime_cap)
    exemplar = training_frames(whole, cfg.keyframes, cfg.until, cfg.t_start, cfg.t_end)
    features = load_features(
        cfg.features, seed=cfg.seed, fallback=cfg.fallback_features, exemplar=exemplar.frames, weights=weights
    )
    variant = make_variant(cfg, features)
    opt = make_optimizer(cfg.lr)
    like = state_template(variant, cfg, opt, (checkpoint_iteration(run / CHECKPOINT) or 0) if resume else 0)
    run.mkdir(parents=True, exist_ok=True)
    with RunLock(run):  # one trainer per run folder
        remove_stale_temporaries(run)
        start, state = _Progress.start(run, like, cfg, resume)
        write_json(run / CONFIG, _run_meta(cfg, exemplar_path, features, whole, exemplar, own_times))
        result = {"run": str(run), "iters_done": start, "iters_total": cfg.iters, "final_loss": None}
        result["features"] = features.info["features"]
        teacher = None
        if cfg.teacher_phases:
            left = None if time_budget is None else time_budget - (time.perf_counter() - started)
            clock = teacher_clock(whole.times, own_times if cfg.teacher_own_times else whole.times)
            compiling = _Compiling(run, cfg, features, exemplar, start, clock)
            try:
                teacher, result["teacher"] = _teacher(exemplar_path, run, cfg, progress, left, weights, whole.times)
            except BaseException:
                compiling.cancel()
                raise
            compiling.finish()
            if teacher is None:  # its time ran out: the ODE starts when the teacher is done
                return {**result, "seconds": round(time.perf_counter() - started, 1)}
        loop = _ode_loop(run, cfg, features, exemplar, opt, teacher)
        end = cfg.iters if stop_after is None else min(cfg.iters, stop_after)
        model = "zeroth order" if cfg.order == 0 else "ODE"
        style = dict(desc=f"train {cfg.kind} {model} ({jax.default_backend()})", unit="it", dynamic_ncols=True)
        losses: list[float] = []
        with tqdm(total=cfg.iters, initial=start, disable=not progress, **style) as bar:
            with open(run / LOG, "a") as log:
                for i in range(start, end):
                    rec = loop.iteration(state, i)
                    losses.append(rec["loss"])
                    log.write(json.dumps(rec) + "\n")
                    log.flush()
                    bar.set_postfix(loss=f"{rec['loss']:.4g}", steps=rec["steps"], lr=f"{rec['lr']:.2g}", refresh=False)
                    bar.update(1)
                    out_of_time = time_budget is not None and time.perf_counter() - started > time_budget
                    if (i + 1) % cfg.checkpoint_every == 0 or i + 1 == end or out_of_time:
                        state.save(run / CHECKPOINT, i + 1)
                    if out_of_time:
                        end = i + 1
                        break
        seconds = round(time.perf_counter() - started, 1)  # the whole call's, the teacher's included
        return {**result, "iters_done": end, "final_loss": losses[-1] if losses else None, "seconds": seconds}


def _teacher(
    exemplar_path,
    run: Path,
    cfg: TrainConfig,
    progress: bool,
    time_budget: float | None,
    weights: WeightsSource,
    times: Float[np.ndarray, " n"],
) -> tuple[Teacher | None, dict[str, Any]]:
    """Train (or resume) the zeroth-order teacher of ``cfg`` in ``run/teacher``; (the trained teacher, or None when
    ``time_budget`` ended its training early; its :func:`train` result). ``times``: the ODE's frame times, which
    the teacher's clock maps onto the ones it trained on."""
    folder = run / TEACHER
    done = train(
        exemplar_path,
        folder,
        cfg.teacher_config(),
        resume=(folder / CONFIG).exists(),
        progress=progress,
        time_budget=time_budget,
        weights=weights,
    )
    if done["iters_done"] < done["iters_total"]:
        return None, done
    from .sample import load_run  # sample imports this module

    trained = load_run(folder)
    clock = teacher_clock(times, np.asarray(trained.meta["exemplar_times"], np.float32))
    return Teacher(trained.model, trained.variant.shown_channels(trained.config), clock), done
