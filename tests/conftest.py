"""Shared fixtures: tiny synthetic exemplars and a tiny training config, so the suite runs on 2 CPU cores."""

from __future__ import annotations

import atexit
import dataclasses
import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

# XLA's LLVM back end at optimisation level 0 for the suite and its subprocesses: it compiles the tiny programs in
# about half the time (a cold tiny RGB run 23 s against 43 s), which is most of what the suite does. The last bits
# then differ from a default build, as they differ from one CPU to another; every test asserts properties that hold
# within one setting (a resume is bit-identical to an uninterrupted run, a parity within its tolerance). Set
# xla_backend_optimization_level in XLA_FLAGS yourself to test another level.
if "xla_backend_optimization_level" not in os.environ.get("XLA_FLAGS", ""):
    os.environ["XLA_FLAGS"] = f"{os.environ.get('XLA_FLAGS', '')} --xla_backend_optimization_level=0".strip()
# Under pytest-xdist (scripts/test.sh runs one worker per CPU) each worker's XLA on one thread, so that the workers
# share the cores instead of oversubscribing them.
if os.environ.get("PYTEST_XDIST_WORKER") and "xla_cpu_multi_thread_eigen" not in os.environ.get("XLA_FLAGS", ""):
    os.environ["XLA_FLAGS"] += " --xla_cpu_multi_thread_eigen=false intra_op_parallelism_threads=1"
os.environ.setdefault("NDAE_OFFLINE", "1")  # never try to download VGG-19 from the tests

import jax  # noqa: E402  (after XLA_FLAGS: the back end reads them once)
import numpy as np  # noqa: E402
import pytest  # noqa: E402
from PIL import Image  # noqa: E402

# One XLA compilation cache on disk for the whole session, the `ndae` subprocesses included: the test modules (whose
# in-memory compilations are dropped after each, below) and the subprocesses compile the same tiny programs again
# and again. Outside the working tree; removed at exit.
if "JAX_COMPILATION_CACHE_DIR" not in os.environ:
    os.environ["JAX_COMPILATION_CACHE_DIR"] = tempfile.mkdtemp(prefix="ndae-tests-xla-")
    atexit.register(shutil.rmtree, os.environ["JAX_COMPILATION_CACHE_DIR"], True)
os.environ.setdefault("JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS", "0")  # the tiny programs too
jax.config.update("jax_compilation_cache_dir", os.environ["JAX_COMPILATION_CACHE_DIR"])
jax.config.update(
    "jax_persistent_cache_min_compile_time_secs", float(os.environ["JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS"])
)


@pytest.fixture(autouse=True, scope="module")
def _release_compiled_code():
    """Every XLA:CPU executable maps its code into the process: the whole suite in one process would pass Linux's
    vm.max_map_count (65,530 by default) and abort in LLVM. Dropping the compiled functions after each test module
    keeps the count to what one module needs."""
    yield
    import gc

    jax.clear_caches()
    gc.collect()


# the bundled copy of ../shared/data/exemplars/rusting_steel.webp, so the suite runs in any checkout
RUSTING_STEEL = Path(__file__).resolve().parents[1] / "pipeline" / "data" / "rusting_steel.webp"
COPPER = Path(__file__).resolve().parents[1] / "pipeline" / "data" / "copper_patinating.webp"  # flash-lit


def run_on_one_core(code: str, *args: str, timeout: float = 180) -> subprocess.CompletedProcess:
    """``python -c code args`` in a process allowed one CPU (set before ``code`` imports anything that sizes a thread
    pool to the CPUs it may use); the test fails with its stderr unless it exits 0."""
    prelude = "import os\nos.sched_setaffinity(0, {min(os.sched_getaffinity(0))})\n"
    done = subprocess.run(
        [sys.executable, "-c", prelude + code, *args], capture_output=True, text=True, timeout=timeout
    )
    assert done.returncode == 0, done.stderr[-2000:]
    return done


def growing_spots(n: int = 12, size: int = 32, seed: int = 0) -> np.ndarray:
    """A small dynamic texture: dark spots on a light ground, growing with time (uint8, N x S x S x 3)."""
    rng = np.random.default_rng(seed)
    centres = rng.uniform(0, size, (6, 2))
    yy, xx = np.mgrid[0:size, 0:size]
    frames = []
    for i in range(n):
        r = 1.0 + 4.0 * i / max(n - 1, 1)
        img = np.ones((size, size, 3)) * np.array([0.8, 0.8, 0.85])
        for cy, cx in centres:
            dy = np.minimum(np.abs(yy - cy), size - np.abs(yy - cy))
            dx = np.minimum(np.abs(xx - cx), size - np.abs(xx - cx))
            mask = (dy**2 + dx**2) < r**2
            img[mask] = [0.45, 0.2, 0.1]
        frames.append(img)
    return (np.stack(frames) * 255).astype(np.uint8)


@pytest.fixture
def spots_gif(tmp_path) -> Path:
    frames = growing_spots()
    p = tmp_path / "spots.gif"
    imgs = [Image.fromarray(f) for f in frames]
    imgs[0].save(p, save_all=True, append_images=imgs[1:], duration=50, loop=0)
    return p


@pytest.fixture
def tiny_config():
    from ndae.ode.config import PhaseConfig, preset
    from ndae.ode.unet import UNetConfig

    return dataclasses.replace(
        preset("rgb", "quick"),
        teacher_phases=(),  # trained on the frames: the teacher has its own tests (test_distil)
        size=16,
        frames=12,
        unet=UNetConfig(channels=12, widths=(8, 16), attention=True),
        phases=(PhaseConfig("global", 8, 3),),
        eval_every=4,
        checkpoint_every=4,
        features="random",
        lr=2e-3,
        warmup="solve",  # see tiny_rgb_config
        retime=0.0,  # see tiny_rgb_config
    )


def tiny_rgb_config(**changes):
    """The tiny RGB config of the shared trained run (16^2, widths 8/16, 12 iterations with R = 3)."""
    from ndae.ode.config import PhaseConfig, preset
    from ndae.ode.unet import UNetConfig

    cfg = dataclasses.replace(
        preset("rgb", "quick"),
        teacher_phases=(),  # trained on the frames: the teacher has its own tests (test_distil)
        size=16,
        frames=12,
        unet=UNetConfig(channels=12, widths=(8, 16), attention=False),
        phases=(PhaseConfig("global", 12, 3),),
        eval_every=12,
        checkpoint_every=12,
        features="random",
        lr=5e-3,
        # the paper's warm-up: after 12 iterations a one-pass warm-up (the quick preset's) starts from an almost
        # flat picture, which the checks written on these runs (transfer's colour offset) do not expect; the
        # one-pass warm-ups have their own tests (test_solve, test_train)
        warmup="solve",
        retime=0.0,  # the frames' own times, which the checks on these runs pair with; retiming: test_clock
    )
    return dataclasses.replace(cfg, **changes)


@pytest.fixture(scope="session")
def trained_run(tmp_path_factory):
    """One tiny trained RGB run shared by the sampling and CLI tests (training is the slow part)."""
    from ndae.ode.train import train

    root = tmp_path_factory.mktemp("trained")
    frames = growing_spots()
    gif = root / "spots.gif"
    imgs = [Image.fromarray(f) for f in frames]
    imgs[0].save(gif, save_all=True, append_images=imgs[1:], duration=50, loop=0)
    train(gif, root / "run", tiny_rgb_config(), progress=False)
    return root / "run", gif


def tiny_svbrdf_config(**changes):
    """A tiny svBRDF config (16^2 frames, 8^2 crops x 2, widths 8/16) on the quick preset's settings, trained on the
    exemplar itself (no teacher: the tests pass the phases they train)."""
    from ndae.ode.config import preset
    from ndae.ode.unet import UNetConfig

    cfg = dataclasses.replace(
        preset("svbrdf", "quick"),
        teacher_phases=(),
        teacher_widths=(),
        size=16,
        crop=8,
        crops=2,
        frames=10,
        unet=UNetConfig(channels=18, widths=(8, 16), attention=False),
        features="random",
        # the frames' own times, which the checks on these runs pair with (retiming: test_clock, a teacher on its
        # own times: test_distil)
        retime=0.0,
        retime_cap=0.0,
        teacher_own_times=False,
    )
    return dataclasses.replace(cfg, **changes)


@pytest.fixture(scope="session")
def svbrdf_run(tmp_path_factory):
    """One tiny trained svBRDF run (both phases) shared by the svBRDF, export and Mitsuba tests."""
    from ndae.ode.config import PhaseConfig
    from ndae.ode.train import train

    root = tmp_path_factory.mktemp("svbrdf")
    cfg = tiny_svbrdf_config(
        phases=(PhaseConfig("init", 6, 2, lr=1e-2), PhaseConfig("local", 6, 3, fresh_optimizer=True, lr=2e-3)),
        eval_every=6,
        checkpoint_every=6,
        # the paper's warm-up: the Mitsuba parity tests' footprint tolerances were set on this run's maps; the
        # one-pass warm-up's (12 iterations) differ at a few pixels by more (median 0, mean relative 0.23 at t_E)
        warmup="solve",
        colour_weight=0.0,
    )
    train(COPPER, root / "run", cfg, progress=False)
    return root / "run"
