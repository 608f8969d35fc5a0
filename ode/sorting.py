"""Sort along the last axis for the sliced Wasserstein loss, with the gradient of a sort (a permutation of the
cotangent).

Why not ``jnp.sort`` on the CPU: XLA:CPU sorts a (64, 16384) float array in about 190 ms (an element-wise
comparator that orders NaNs, not vectorised) while NumPy's vectorised sort takes about 3 ms, and the SWD of a VGG-19
feature pyramid sorts about 2 million values per image, so the sorts were most of the loss's time
(benchmarks/profile_loss.py). On other backends (GPU) XLA's sort is fast and is used as is.

Same mathematics: the forward value is the sorted array; the backward pass sends each cotangent entry back to the
position its value came from, the derivative of ``jnp.sort``.

Why ``buffer_callback`` and not ``jax.pure_callback``: a pure callback receives its operands ``device_put`` back onto
the CPU device, and reading one of several MiB waits for a copy that XLA queues on its own CPU thread pool. In a
process that may use one CPU (``taskset``, a one-core container, a batch scheduler's one-CPU slot) that pool's one
thread is the one running the callback, so the first whole-trajectory evaluation at 64^2 waited forever
(``tests/test_fast_paths.py`` runs it on one core). ``buffer_callback`` hands the callback XLA's own buffers.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
from jax.experimental.buffer_callback import buffer_callback
from jaxtyping import Array, Float, Int


def _sort_into(ctx, out, x) -> None:
    """``out`` = ``x`` sorted along its last axis (in place: one copy, then NumPy's in-place sort)."""
    sorted_x = np.asarray(out)
    sorted_x[...] = np.asarray(x)
    sorted_x.sort(axis=-1)


def _sort_with_order_into(ctx, out, x) -> None:
    """``out`` = (sorted rows, for each sorted entry the index it came from)."""
    sorted_x, order = (np.asarray(o) for o in out)
    x = np.asarray(x)
    order[...] = np.argsort(x, axis=-1)
    sorted_x[...] = np.take_along_axis(x, order, axis=-1)


def _shape(x, dtype=None):
    return jax.ShapeDtypeStruct(x.shape, dtype or x.dtype)


@jax.custom_vjp
def _sort_last_cpu(x: Float[Array, "... n"]) -> Float[Array, "... n"]:
    return buffer_callback(_sort_into, _shape(x), vmap_method="expand_dims")(x)


def _fwd(x):
    sorted_x, order = buffer_callback(
        _sort_with_order_into, (_shape(x), _shape(x, jnp.int32)), vmap_method="expand_dims"
    )(x)
    return sorted_x, order


def _bwd(order: Int[Array, "... n"], g: Float[Array, "... n"]):
    # sorted[..., i] = x[..., order[i]], so dx[..., order[i]] = g[..., i]
    return (jnp.put_along_axis(jnp.zeros_like(g), order, g, axis=-1, inplace=False),)


_sort_last_cpu.defvjp(_fwd, _bwd)


def sort_last(x: Float[Array, "... n"]) -> Float[Array, "... n"]:
    """``jnp.sort(x, axis=-1)``: NumPy's sort through a callback on the CPU, XLA's sort elsewhere."""
    if jax.default_backend() == "cpu":
        return _sort_last_cpu(x)
    return jnp.sort(x, axis=-1)
