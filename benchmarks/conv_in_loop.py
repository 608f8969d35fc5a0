"""Convolution gradients inside a loop body on XLA:CPU: XLA's own backward pass vs ndae's (`ode.layers.conv_valid`).

Eight chained 3x3 convolutions with tanh, gradient with respect to the kernel and the input, either unrolled or
inside `lax.scan` (what the ODE solver's backward pass is). Prints median seconds.

    python benchmarks/conv_in_loop.py [--json]
"""

from __future__ import annotations

import argparse
import json
import time

import jax
import jax.numpy as jnp
import numpy as np

from ndae.ode.layers import conv_valid  # noqa: E402


def _xla_conv(xp, w):
    return jax.lax.conv_general_dilated(xp[None], w, (1, 1), "VALID", dimension_numbers=("NHWC", "HWIO", "NHWC"))[0]


def _median_time(f, *args, n=5):
    jax.block_until_ready(f(*args))
    ts = []
    for _ in range(n):
        t = time.perf_counter()
        jax.block_until_ready(f(*args))
        ts.append(time.perf_counter() - t)
    return float(np.median(ts))


def measure(channels: int, size: int) -> dict:
    w = jax.random.normal(jax.random.PRNGKey(0), (3, 3, channels, channels)) * 0.05
    x = jax.random.normal(jax.random.PRNGKey(1), (size, size, channels))
    row = {"channels": channels, "size": size}
    for name, conv in (("xla", _xla_conv), ("ndae", conv_valid)):

        def layer(x, w, conv=conv):
            return jnp.tanh(conv(jnp.pad(x, ((1, 1), (1, 1), (0, 0)), mode="wrap"), w))

        def scanned(w, x):
            return jnp.sum(jax.lax.scan(lambda x, _: (layer(x, w), None), x, None, length=8)[0] ** 2)

        def unrolled(w, x):
            for _ in range(8):
                x = layer(x, w)
            return jnp.sum(x**2)

        row[f"{name}_scan_s"] = _median_time(jax.jit(jax.grad(scanned, argnums=(0, 1))), w, x)
        row[f"{name}_unrolled_s"] = _median_time(jax.jit(jax.grad(unrolled, argnums=(0, 1))), w, x)
    return row


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--json", action="store_true")
    a = p.parse_args()
    rows = [measure(c, s) for c, s in ((32, 64), (32, 128), (64, 128))]
    if a.json:
        print(json.dumps({"device": str(jax.devices()[0]), "rows": rows}, indent=2))
        return
    print(f"device: {jax.devices()[0]}; gradient of 8 chained 3x3 convs (seconds, median of 5)")
    print("channels | size | XLA in scan | XLA unrolled | ndae in scan | ndae unrolled | speed-up in scan")
    for r in rows:
        print(
            f"{r['channels']} | {r['size']}^2 | {r['xla_scan_s']:.4f} | {r['xla_unrolled_s']:.4f} | "
            f"{r['ndae_scan_s']:.4f} | {r['ndae_unrolled_s']:.4f} | {r['xla_scan_s'] / r['ndae_scan_s']:.1f}x"
        )


if __name__ == "__main__":
    main()
