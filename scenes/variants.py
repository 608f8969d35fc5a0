"""Choosing a Mitsuba variant: llvm_ad_rgb where a working libLLVM exists, else scalar_rgb, with a message."""

from __future__ import annotations

import sys

DEFAULT_ORDER = ("llvm_ad_rgb", "scalar_rgb")


def pick_variant(requested: str | None = None, quiet: bool = False) -> str:
    """Set and return a Mitsuba variant. ``requested`` must work (ValueError otherwise); by default llvm_ad_rgb is
    tried first and scalar_rgb is the fallback."""
    try:
        import mitsuba as mi
    except ImportError as e:
        raise ValueError(f"Mitsuba is not installed ({e}); install the extra: pip install 'ndae[mitsuba]'") from None
    if requested:
        if requested not in mi.variants():
            raise ValueError(f"Mitsuba variant '{requested}' is not available (have: {', '.join(mi.variants())})")
        try:
            mi.set_variant(requested)
            _probe(mi)
        except Exception as e:
            raise ValueError(f"Mitsuba variant '{requested}' does not work here ({str(e).splitlines()[0]})") from None
        exr_worker()
        return requested
    for v in DEFAULT_ORDER:
        if v not in mi.variants():
            continue
        try:
            mi.set_variant(v)
            _probe(mi)
            exr_worker()
            return v
        except Exception as e:  # drjit raises when it finds no usable libLLVM
            if not quiet:
                print(
                    f"ndae: Mitsuba variant {v} unavailable ({str(e).splitlines()[0]}); "
                    f"using the next one (install libllvm19 for llvm_ad_rgb)",
                    file=sys.stderr,
                )
    raise ValueError("no usable Mitsuba variant (tried llvm_ad_rgb, scalar_rgb)")


def _probe(mi) -> None:
    """A tiny computation that fails early where the JIT backend cannot run."""
    import drjit as dr

    x = mi.Float(1.0) + 1.0
    dr.eval(x)


def exr_worker() -> None:
    """Give Dr.Jit's thread pool at least two threads. Mitsuba reads and writes EXR files (``mi.Bitmap``: envmaps,
    textures) through OpenEXR's thread pool, sized from that one, and with a single thread (a process allowed one
    CPU: ``taskset``, a one-core container or batch-scheduler slot) it waits forever for a worker it does not have
    (mitsuba-renderer/mitsuba3#21)."""
    import drjit as dr

    if dr.thread_count() < 2:
        dr.set_thread_count(2)
