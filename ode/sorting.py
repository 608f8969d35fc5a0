"""Sort along the last axis for the sliced Wasserstein loss, with the gradient of a sort (a permutation of the
cotangent).

Why not ``jnp.sort`` on the CPU: XLA:CPU sorts a (64, 16384) float array in about 190 ms (an element-wise
comparator that orders NaNs, not vectorised) while NumPy's vectorised sort takes about 3 ms, and the SWD of a VGG-19
feature pyramid sorts about 2 million values per image, so the sorts were most of the loss's time
(benchmarks/profile_loss.py). On other backends (GPU) XLA's sort is fast and is used as is.

Same mathematics: the forward value is the sorted array; the backward pass sends each cotangent entry back to the
position its value came from, the derivative of ``jnp.sort``.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float, Int


def _host_sort(x) -> np.ndarray:
    return np.sort(np.asarray(x), axis=-1)


def _host_sort_with_order(x) -> tuple[np.ndarray, np.ndarray]:
    """Sorted rows and, for each sorted entry, the index it came from. (``x`` may arrive as a jax Array: convert it,
    since indexing one here would call back into jax and deadlock.)"""
    x = np.asarray(x)
    order = np.argsort(x, axis=-1).astype(np.int32)
    return np.take_along_axis(x, order, axis=-1), order


def _shape(x, dtype=None):
    return jax.ShapeDtypeStruct(x.shape, dtype or x.dtype)


@jax.custom_vjp
def _sort_last_cpu(x: Float[Array, "... n"]) -> Float[Array, "... n"]:
    return jax.pure_callback(_host_sort, _shape(x), x, vmap_method="expand_dims")


def _fwd(x):
    sorted_x, order = jax.pure_callback(
        _host_sort_with_order, (_shape(x), _shape(x, jnp.int32)), x, vmap_method="expand_dims"
    )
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
