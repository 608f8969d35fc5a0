"""Where a number was computed: the device, the CPU model and the numerical libraries' versions, recorded in every
run's and baseline's config.json (training is deterministic for one machine and set of releases, not across them)."""

from __future__ import annotations

import platform
from importlib import metadata
from pathlib import Path
from typing import Any

import jax

LIBRARIES = ("jax", "jaxlib", "equinox", "diffrax", "optax", "numpy")


def library_versions() -> dict[str, str]:
    """The numerical libraries' versions: training is deterministic for one set of them, and XLA's fusions (so the
    last bits of every step, and from there the whole run) change between releases."""
    return {name: metadata.version(name) for name in LIBRARIES}


def cpu_name() -> str:
    """The host CPU's model name (what a CPU run's speed and last bits depend on; ``device.kind`` is only "cpu")."""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine() or "unknown"


def host_info() -> dict[str, Any]:
    """Where a run was computed: the device (backend, kind, CPU model) and the numerical libraries' versions, so
    that a number can be traced to the machine and releases that gave it."""
    return {
        "device": {"backend": jax.default_backend(), "kind": jax.devices()[0].device_kind, "cpu": cpu_name()},
        "libraries": library_versions(),
    }
