"""Where a training iteration's time goes on this CPU: the profile behind the fast paths.

Times (median, after a warm-up call) the pieces of a paper-size iteration, each next to the straightforward way:
the column sort of the SWD (XLA's sort vs NumPy's through ``ode.sorting``), the SWD loss of one image over the
feature network (value and gradient), the svBRDF local loss over 36 crops (batched with vmap vs one crop at a time
with lax.map, with XLA's and with ndae's convolution gradients), and the UNet (forward, forward+backward, eight
evaluations with their gradient inside a loop, as in the solver).

    python benchmarks/profile_loss.py [--size 128] [--crops 36] [--features vgg19-shape|fallback]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "benchmarks"))


def _time(f, *args, n=5) -> float:
    """Median seconds of ``n`` calls of jitted ``f`` after a first (compiling) call."""
    import jax
    import speed

    jf = jax.jit(f)
    return speed._timed(lambda: jf(*args), n=n)[1]


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--size", type=int, default=128)
    p.add_argument("--crops", type=int, default=36)
    p.add_argument("--features", choices=["vgg19-shape", "fallback"], default="vgg19-shape")
    a = p.parse_args()

    import equinox as eqx
    import jax
    import jax.numpy as jnp
    import speed

    from ndae.ode.losses import sliced_wasserstein
    from ndae.ode.sorting import sort_last

    s, keys = a.size, jax.random.split(jax.random.PRNGKey(2), a.crops)
    feats = speed._features(a.features)
    rows = []

    x = jax.random.normal(jax.random.PRNGKey(0), (64, s * s))
    rows.append(
        (f"sort (64, {s * s}) along the last axis", _time(lambda x: jnp.sort(x, axis=-1), x), _time(sort_last, x))
    )
    g = jax.random.normal(jax.random.PRNGKey(1), x.shape)
    rows.append(
        (
            "  its gradient",
            _time(jax.grad(lambda x: jnp.sum(jnp.sort(x, axis=-1) * g)), x),
            _time(jax.grad(lambda x: jnp.sum(sort_last(x) * g)), x),
        )
    )

    img = jax.random.uniform(jax.random.PRNGKey(0), (s, s, 3))
    tgt = jax.random.uniform(jax.random.PRNGKey(1), (s, s, 3))
    imgs = jax.random.uniform(jax.random.PRNGKey(0), (a.crops, s, s, 3))
    tgts = jax.random.uniform(jax.random.PRNGKey(1), (a.crops, s, s, 3))

    def one(x, y, k):
        return sliced_wasserstein(feats(x), feats(y), k)

    def by_vmap(x, y, k):
        return jnp.mean(jax.vmap(one)(x, y, k))

    def by_map(x, y, k):
        return jnp.mean(jax.lax.map(lambda a: one(*a), (x, y, k)))

    def both(label, f, *args, n=5):
        # a fresh wrapper and empty caches for each path: a cached trace would keep the other path's code
        jax.clear_caches()
        with speed._naive_paths():
            naive = _time(lambda *a: f(*a), *args, n=n)
        jax.clear_caches()
        rows.append((label, naive, _time(lambda *a: f(*a), *args, n=n)))

    both(f"feature network forward, {s}^2", lambda x: feats(x), img)
    both(f"SWD over the features, value, {s}^2", one, img, tgt, keys[0])
    both(f"SWD over the features, value + gradient, {s}^2", jax.grad(one), img, tgt, keys[0])
    both(f"{a.crops} crops, value + gradient, vmap", jax.grad(by_vmap), imgs, tgts, keys, n=1)
    both(f"{a.crops} crops, value + gradient, lax.map", jax.grad(by_map), imgs, tgts, keys, n=1)

    cfg, _, model = speed._model("rgb", "realistic", None, a.features)
    params, static = eqx.partition(model, eqx.is_inexact_array)
    z = jax.random.normal(jax.random.PRNGKey(0), (s, s, cfg.unet.channels))

    def fwd(p, z):
        return eqx.combine(p, static)(jnp.float32(0.5), z)

    def vjp(p, z):
        out, back = jax.vjp(fwd, p, z)
        return back(out)

    def loop8(p, z):
        return jax.grad(lambda p: jnp.sum(jax.lax.fori_loop(0, 8, lambda i, z: z + 0.01 * fwd(p, z), z)))(p)

    both(f"RGB paper UNet forward, {s}^2", fwd, params, z)
    both(f"RGB paper UNet forward + backward, {s}^2", vjp, params, z)
    both(f"8 UNet evaluations + gradient in a loop, {s}^2", loop8, params, z, n=3)

    print(f"profile, {a.features} features, 2 cores: seconds (median)\nwhat | straightforward | ndae | ratio")
    for label, naive, ours in rows:
        print(f"{label} | {naive:.4f} | {ours:.4f} | {naive / ours:.1f}x")


if __name__ == "__main__":
    main()
