"""Feature networks for the texture losses: VGG-19 (ImageNet) or a documented random multi-scale fallback.

``load_features()`` returns a :class:`FeatureNet` and says which one it is in ``.info`` (recorded in every run config
and metrics file, so numbers are never mislabelled).

VGG-19 (docs/method.md): ImageNet mean/std input normalisation, reflect padding, average pooling instead of max pooling;
the features are the input image plus the last ReLU of each of the 5 blocks. Weights come from torchvision's
``vgg19-dcbb9e9d.pth``, read without torch (``torch_weights``), checked against the SHA-256 prefix in its name and
cached as ``.npz``.

Exemplar-PCA fallback (``exemplar-pca-v1``, the quick RGB preset's choice when that file is absent): whitened
principal components of the exemplar's own 5x5 patches on the same pyramid (:func:`exemplar_pca`).

Random fallback (``random-multiscale-v1``, the other presets' choice when that file is absent): a single layer of
random, zero-mean 5x5 filters (norm 10) applied to every level of an image pyramid, ReLU. Random *shallow multi-scale*
filters are known to be good texture descriptors (Ustyuzhaninov et al., ICLR 2017) whereas a deep random VGG is not;
a pyramid gives the receptive fields of large filters (5, 10, 20, 40, ... px) at the cost of small ones.
"""

from __future__ import annotations

import dataclasses
import hashlib
import os
import sys
import urllib.request
from collections.abc import Mapping
from pathlib import Path

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from .layers import conv_valid

VGG19_FILE = "vgg19-dcbb9e9d.pth"
VGG19_URL = f"https://download.pytorch.org/models/{VGG19_FILE}"
_VGG19_CFG = (64, 64, "P", 128, 128, "P", 256, 256, 256, 256, "P", 512, 512, 512, 512, "P", 512, 512, 512, 512)
_VGG19_TORCH_INDICES = (0, 2, 5, 7, 10, 12, 14, 16, 19, 21, 23, 25, 28, 30, 32, 34)
_IMAGENET_MEAN = np.array([0.485, 0.456, 0.406], np.float32)
_IMAGENET_STD = np.array([0.229, 0.224, 0.225], np.float32)
FALLBACK_NAME = "random-multiscale-v1"


class WeightsError(RuntimeError):
    """A weights file that is corrupt, of the wrong format or fails its hash check."""


def _conv_reflect(
    x: Float[Array, "h w c"], w: Float[Array, "k k ci co"], b: Float[Array, " co"]
) -> Float[Array, "h w co"]:
    p = w.shape[0] // 2
    x = jnp.pad(x, ((p, p), (p, p), (0, 0)), mode="reflect")
    return conv_valid(x, w) + b


def _avg_pool2(x: Float[Array, "h w c"]) -> Float[Array, "h2 w2 c"]:
    h, w, c = x.shape
    h2, w2 = h // 2, w // 2
    return x[: 2 * h2, : 2 * w2].reshape(h2, 2, w2, 2, c).mean(axis=(1, 3))


class FeatureNet(eqx.Module):
    """image (H, W, 3) in [0, 1] -> list of feature maps (h, w, c); the first is the image itself."""

    kind: str = eqx.field(static=True)
    weights: tuple[tuple[Array, Array], ...]
    info: dict = eqx.field(static=True)

    def __call__(self, image: Float[Array, "h w 3"]) -> list[Float[Array, "hh ww c"]]:
        if self.kind == "vgg19":
            return self._vgg(image)
        return self._pyramid(image)

    def _vgg(self, image):
        feats = [image]
        x = (image - _IMAGENET_MEAN) / _IMAGENET_STD
        layers = iter(self.weights)
        for item in _VGG19_CFG:
            if item == "P":
                feats.append(x)
                x = _avg_pool2(x)
            else:
                w, b = next(layers)
                x = jax.nn.relu(_conv_reflect(x, w, b))
        feats.append(x)
        return feats

    def _pyramid(self, image):
        feats = [image]
        x = image - 0.5
        ((w, b),) = self.weights
        min_size = self.info["min_size"]
        while min(x.shape[:2]) >= min_size:
            feats.append(jax.nn.relu(_conv_reflect(x, w, b)))
            x = _avg_pool2(x)
        return feats


def random_multiscale(
    seed: int = 0, filters: int = 64, kernel: int = 5, min_size: int = 8, gain: float = 10.0
) -> FeatureNet:
    """The documented offline fallback: zero-mean random 5x5 filters of norm ``gain`` on an image pyramid (seeded).

    The gain puts the feature layers on the scale of the image layer (RMS about 0.5 on natural textures instead of
    0.07), so that with equally weighted layers the loss sees structure, not only colour histograms."""
    rng = np.random.default_rng(seed)
    w = rng.standard_normal((kernel, kernel, 3, filters)).astype(np.float32)
    w -= w.mean(axis=(0, 1, 2), keepdims=True)
    w *= gain / np.sqrt((w**2).sum(axis=(0, 1, 2), keepdims=True))
    b = np.zeros((filters,), np.float32)
    info = {
        "features": FALLBACK_NAME,
        "seed": seed,
        "filters": filters,
        "kernel": kernel,
        "min_size": min_size,
        "gain": gain,
        "pretrained": False,
    }
    return FeatureNet("pyramid", ((jnp.asarray(w), jnp.asarray(b)),), info)


def exemplar_pca(
    frames: Float[np.ndarray, "n s s 3"],
    components: int = 32,
    kernel: int = 5,
    min_size: int = 8,
    gain: float = 0.5,
    patches: int = 20000,
    seed: int = 0,
) -> FeatureNet:
    """An offline fallback built from the exemplar's own 5x5 patches (``exemplar-pca-v1``): the principal components
    of its patches over every frame and pyramid level, whitened (each component's response has std ``gain`` on the
    exemplar, with a floor of 1e-3 of the largest variance), both signs through the ReLU (2 x ``components``
    filters). The low-variance components are the directions the exemplar hardly uses: per-pixel or colour noise
    excites them strongly, so the loss sees it, where random filters mostly see the exemplar's dominant structure."""
    rng = np.random.default_rng(seed)
    levels, x = [], np.asarray(frames, np.float32) - 0.5
    while min(x.shape[1:3]) >= max(min_size, kernel):
        levels.append(x)
        n, h, w, c = x.shape
        x = x[:, : h // 2 * 2, : w // 2 * 2].reshape(n, h // 2, 2, w // 2, 2, c).mean(axis=(2, 4))
    if not levels:
        raise ValueError(f"exemplar frames of {frames.shape[1]} px are too small for {kernel}x{kernel} patches")
    rows = []
    for lv in levels:  # the same number of patches from every level (coarse levels set the large-scale statistics)
        n, h, w, _ = lv.shape
        f, i, j = (rng.integers(0, m, patches // len(levels)) for m in (n, h - kernel + 1, w - kernel + 1))
        idx = np.arange(kernel)
        rows.append(lv[f[:, None, None], (i[:, None] + idx)[:, :, None], (j[:, None] + idx)[:, None, :]])
    p = np.concatenate(rows).reshape(-1, kernel * kernel * 3).astype(np.float64)
    mean = p.mean(axis=0)
    var, vecs = np.linalg.eigh(np.cov(p, rowvar=False))
    order = np.argsort(var)[::-1][:components]
    var, vecs = var[order], vecs[:, order]
    w = vecs * (gain / np.sqrt(np.maximum(var, 1e-3 * var[0])))  # (k*k*3, components)
    w = np.concatenate([w, -w], axis=1).reshape(kernel, kernel, 3, -1)  # patch layout (ky, kx, c)
    b = -np.tensordot(mean.reshape(kernel, kernel, 3), w, axes=3)
    info = {
        "features": "exemplar-pca-v1",
        "components": components,
        "kernel": kernel,
        "min_size": min_size,
        "gain": gain,
        "patches": len(p),
        "seed": seed,
        "pretrained": False,
    }
    return FeatureNet("pyramid", ((jnp.asarray(w, jnp.float32), jnp.asarray(b, jnp.float32)),), info)


def vgg19_from_state_dict(sd: dict[str, np.ndarray], source: str) -> FeatureNet:
    weights = []
    for i in _VGG19_TORCH_INDICES:
        try:
            w, b = sd[f"features.{i}.weight"], sd[f"features.{i}.bias"]
        except KeyError:
            raise WeightsError(f"{source}: missing features.{i} (not a torchvision VGG-19 state dict)") from None
        weights.append((jnp.asarray(np.transpose(w, (2, 3, 1, 0)), jnp.float32), jnp.asarray(b, jnp.float32)))
    convs = [c for c in _VGG19_CFG if c != "P"]
    for (w, _), c in zip(weights, convs):
        if w.shape[-1] != c:
            raise WeightsError(f"{source}: layer shape {w.shape} does not match VGG-19")
    info = {"features": "vgg19-imagenet", "source": source, "pretrained": True, "pooling": "average"}
    return FeatureNet("vgg19", tuple(weights), info)


def vgg19_random(seed: int = 0, width_divisor: int = 1) -> FeatureNet:
    """VGG-19's layer structure with seeded random (He-initialised) weights: costs what the pretrained network costs,
    so benchmarks time VGG-19 without the weights file; ``width_divisor`` shrinks every layer for small tests.
    Not a texture descriptor (deep random VGGs are poor ones): never used for training."""
    rng, weights, cin = np.random.default_rng(seed), [], 3
    for c in (c // width_divisor for c in _VGG19_CFG if c != "P"):
        w = rng.normal(0, (2 / (9 * cin)) ** 0.5, (3, 3, cin, c)).astype(np.float32)
        weights.append((jnp.asarray(w), jnp.asarray(rng.normal(0, 0.1, c).astype(np.float32))))
        cin = c
    info = {
        "features": "vgg19-shape (random weights, timing only)",
        "seed": seed,
        "width_divisor": width_divisor,
        "pretrained": False,
    }
    return FeatureNet("vgg19", tuple(weights), info)


@dataclasses.dataclass(frozen=True)
class WeightsSource:
    """Where pretrained VGG-19 weights are looked for, and whether they may be downloaded. The command line builds
    it from the environment (:meth:`from_environ`); the library only uses what it is given."""

    cache: Path = Path.home() / ".cache" / "ndae"  # downloads and the verified .npz copy go here
    file: Path | None = None  # a weights file named by the user, looked at first
    offline: bool = False  # never download

    @classmethod
    def from_environ(cls, environ: Mapping[str, str]) -> WeightsSource:
        """``NDAE_CACHE`` (the cache folder), ``NDAE_VGG19`` (a weights file), ``NDAE_OFFLINE`` (1/true/yes)."""
        return cls(
            cache=Path(environ["NDAE_CACHE"]) if environ.get("NDAE_CACHE") else cls.cache,
            file=Path(environ["NDAE_VGG19"]) if environ.get("NDAE_VGG19") else None,
            offline=environ.get("NDAE_OFFLINE", "").lower() in ("1", "true", "yes"),
        )


def sha256_of(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def verify_and_read(path: Path) -> dict[str, np.ndarray]:
    """Check the SHA-256 prefix torchvision encodes in the name (``name-<prefix>.pth``), then read the tensors."""
    from .torch_weights import load_state_dict

    prefix = path.stem.rsplit("-", 1)[-1]
    digest = sha256_of(path)
    if not digest.startswith(prefix):
        raise WeightsError(f"{path}: SHA-256 {digest[:16]}... does not start with {prefix} (corrupt or wrong file)")
    try:
        return load_state_dict(path)
    except WeightsError:
        raise
    except Exception as e:
        raise WeightsError(f"{path}: cannot read torch state dict ({e})") from None


def _download(url: str, dest: Path, timeout: float = 10.0) -> None:
    from tqdm import tqdm

    dest.parent.mkdir(parents=True, exist_ok=True)
    tmp = dest.with_suffix(dest.suffix + ".part")
    with urllib.request.urlopen(url, timeout=timeout) as r, open(tmp, "wb") as f:
        total = int(r.headers.get("Content-Length", 0)) or None
        with tqdm(total=total, unit="B", unit_scale=True, desc=f"downloading {dest.name}") as bar:
            for block in iter(lambda: r.read(1 << 20), b""):
                f.write(block)
                bar.update(len(block))
    os.replace(tmp, dest)


def find_vgg19_file(source: WeightsSource) -> Path | None:
    candidates = [source.file] if source.file else []
    candidates += [source.cache / VGG19_FILE, Path.home() / ".cache" / "torch" / "hub" / "checkpoints" / VGG19_FILE]
    return next((p for p in candidates if p.is_file()), None)


def load_vgg19(path: Path, cache: Path) -> FeatureNet:
    """VGG-19 from a torchvision file, through a verified ``.npz`` copy in ``cache``."""
    npz = cache / (path.stem + ".features.npz")
    if npz.is_file() and npz.stat().st_mtime >= path.stat().st_mtime:
        with np.load(npz) as data:
            return vgg19_from_state_dict(dict(data), str(path))
    sd = verify_and_read(path)
    net = vgg19_from_state_dict(sd, str(path))
    try:
        npz.parent.mkdir(parents=True, exist_ok=True)
        keep = {k: v for k, v in sd.items() if k.startswith("features.")}
        tmp = npz.with_name(npz.name + ".tmp.npz")
        np.savez(tmp, **keep)
        os.replace(tmp, npz)
    except OSError:
        pass
    return net


FALLBACKS = ("random", "pca")


def load_features(
    prefer: str = "auto",
    seed: int = 0,
    quiet: bool = False,
    fallback: str = "random",
    exemplar: Float[np.ndarray, "n s s 3"] | None = None,
    weights: WeightsSource = WeightsSource(),
) -> FeatureNet:
    """``auto``: VGG-19 if its file is found or can be downloaded (``weights`` says where and whether), else the
    ``fallback`` (with a loud banner on stderr): ``random`` (:func:`random_multiscale`) or ``pca``
    (:func:`exemplar_pca` of ``exemplar``'s frames). ``vgg19``: VGG-19 or an error. ``random`` / ``pca``: that
    fallback."""
    if fallback not in FALLBACKS:
        raise ValueError(f"unknown fallback features '{fallback}' ({', '.join(FALLBACKS)})")
    if prefer in FALLBACKS:
        return _fallback(prefer, seed, exemplar)
    path = find_vgg19_file(weights)
    if path is None and not weights.offline:
        try:
            _download(VGG19_URL, weights.cache / VGG19_FILE)
            path = weights.cache / VGG19_FILE
        except Exception as e:  # offline, firewalled, interrupted
            reason = f"{e.__class__.__name__}: {e}"
            path = None
            if prefer == "vgg19":
                raise WeightsError(f"{VGG19_FILE}: not found locally and download failed ({reason})") from None
    if path is not None:
        return load_vgg19(path, weights.cache)
    if prefer == "vgg19":
        raise WeightsError(f"{VGG19_FILE}: not found (set NDAE_VGG19 or put it in {weights.cache})")
    net = _fallback(fallback, seed, exemplar)
    if not quiet:
        what = {"random": "seeded random multi-scale", "pca": "exemplar-PCA multi-scale"}[fallback]
        msg = (
            f"WARNING: pretrained VGG-19 ({VGG19_FILE}) unavailable; using the {what} fallback features "
            f"'{net.info['features']}'. Results and metrics are labelled accordingly. "
            f"Put the file in {weights.cache} or set NDAE_VGG19 to use VGG-19."
        )
        print("\n" + "!" * 78 + "\n" + msg + "\n" + "!" * 78, file=sys.stderr)
    return net


def _fallback(name: str, seed: int, exemplar) -> FeatureNet:
    if name == "random":
        return random_multiscale(seed)
    if exemplar is None:
        raise ValueError("the 'pca' features are built from the exemplar's frames; none were given")
    return exemplar_pca(exemplar, seed=seed)
