"""Memory guard: estimate what training or sampling at a size needs before allocating it, and refuse with one line
(the estimate and the largest size that fits) where the machine does not have it, instead of being killed by the
OS minutes later.

The estimate is a model fitted to peak resident memory measured on CPU (``benchmarks/memory.py`` prints the measured
peaks next to it): a fixed runtime share, a share per ODE-state pixel proportional to the network's channels
(activations kept for the backward pass; the UNet's attention is linear in the pixel count, so it is part of this
share), a share per pixel of the loss images (the feature pyramids) and the exemplar's frames; a run whose phases
train at several crop settings compiles a program for each.
"""

from __future__ import annotations

from collections.abc import Callable

RUNTIME = 1.5e9  # JAX, XLA's compiled code and the Python process
PROGRAM = 0.15e9  # the compiled code of each further crop setting a run's phases train at (svBRDF coarse to fine)
PER_CHANNEL_PIXEL = 200.0  # training: bytes per ODE-state pixel and network channel
PER_LOSS_PIXEL = 9.5e3  # training: bytes per pixel of an image the loss compares (its feature pyramid)
FORWARD_SHARE = 0.25  # sampling keeps no activations for a backward pass
MARGIN = 1.25  # on everything but the runtime share


class MemoryGuardError(ValueError):
    """A size or frame count whose estimated memory exceeds what the machine has; one line."""


def available_bytes() -> int | None:
    """Memory the computation can have now: on a GPU what JAX's allocator may still use there; on the CPU what the
    OS can give this process (Linux ``MemAvailable``; else free physical pages); None if unknown."""
    import jax

    device = jax.devices()[0]
    if device.platform != "cpu":
        stats = device.memory_stats() or {}
        if "bytes_limit" in stats:
            return int(stats["bytes_limit"] - stats.get("bytes_in_use", 0))
    try:
        with open("/proc/meminfo") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except OSError:
        pass
    try:
        import os

        return os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    except (ValueError, OSError, AttributeError):
        return None


def train_bytes(cfg, size: int | None = None) -> float:
    """Estimated peak bytes of training ``cfg`` (at ``size`` instead of ``cfg.size`` if given, the crop scaled
    alike)."""
    from .projection import VARIANTS

    size = size or cfg.size
    variant = VARIANTS[cfg.kind]
    sized = variant.with_size(cfg, size)
    channels = sum(cfg.unet.widths) + cfg.unet.channels
    frames = cfg.frames * size * size * 3 * 4 * 2  # the resized stack and its float64 decode

    phases = [sized.at_phase(p) for p in sized.phases]  # a phase may set its own crops: the largest sets the peak

    def phase_bytes(at) -> float:
        ode = variant.ode_size(at)
        return ode * ode * channels * PER_CHANNEL_PIXEL + ode * ode * variant.renders_per_loss(at) * PER_LOSS_PIXEL

    programs = len({(at.crop, at.crops) for at in phases})
    return RUNTIME + PROGRAM * (programs - 1) + MARGIN * (max(map(phase_bytes, phases)) + frames)


def sample_bytes(cfg, size: int, frames: int) -> float:
    """Estimated peak bytes of sampling ``frames`` frames at ``size``: the forward solve plus every frame's maps and
    renders held at once (16 float channels a pixel covers the svBRDF maps, normals and a render)."""
    channels = sum(cfg.unet.widths) + cfg.unet.channels
    held = frames * size * size * 16 * 4
    return RUNTIME + MARGIN * (size * size * channels * PER_CHANNEL_PIXEL * FORWARD_SHARE + held)


def _gib(n: float) -> str:
    return f"{n / 2**30:.1f} GiB"


def check_fits(
    need: float,
    what: str,
    largest: Callable[[int], float] | None = None,
    multiple: int = 1,
    available: int | None = None,
) -> None:
    """Refuse ``what`` where ``need`` bytes exceed the available memory; ``largest(s)`` (the need at size s) finds the
    largest size, a multiple of ``multiple``, that fits."""
    have = available_bytes() if available is None else available
    if have is None or need <= have:
        return
    hint = ""
    if largest is not None:
        lo, hi = 0, 1
        while largest(hi * multiple) <= have:
            hi *= 2
        while hi - lo > 1:
            mid = (lo + hi) // 2
            lo, hi = (mid, hi) if largest(mid * multiple) <= have else (lo, mid)
        hint = f"; the largest size that fits is {lo * multiple}" if lo else "; use fewer frames"
    raise MemoryGuardError(
        f"{what} needs about {_gib(need)} of memory and this machine has {_gib(have)} available{hint}"
    )
