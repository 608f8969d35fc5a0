"""Feature networks: the torch-free VGG-19 loader (restricted unpickler, hash check, cache) and the fallback."""

from __future__ import annotations

import hashlib
import os
import pickle
import shutil

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from conftest import RUSTING_STEEL
from torch_format import write_legacy, write_zip

from ndae.ode import features as F
from ndae.ode.torch_weights import UnsafePickleError, load_state_dict


def _small_sd():
    rng = np.random.default_rng(0)
    return {
        "features.0.weight": rng.standard_normal((4, 3, 3, 3)).astype(np.float32),
        "features.0.bias": rng.standard_normal(4).astype(np.float32),
        "transposed": rng.standard_normal((3, 5)).astype(np.float32).T,
    }


@pytest.mark.parametrize("writer", [write_zip, write_legacy])
def test_reads_torch_state_dict_formats(tmp_path, writer):
    sd = _small_sd()
    p = tmp_path / "w.pth"
    writer(p, sd)
    out = load_state_dict(p)
    assert list(out) == list(sd)
    for k in sd:
        np.testing.assert_array_equal(out[k], sd[k])


def test_restricted_unpickler_refuses_code(tmp_path):
    class Evil:
        def __reduce__(self):
            return (os.system, ("echo pwned",))

    p = tmp_path / "evil.pth"
    import zipfile

    with zipfile.ZipFile(p, "w") as zf:
        zf.writestr("archive/data.pkl", pickle.dumps({"x": Evil()}, protocol=2))
    with pytest.raises(UnsafePickleError, match="refusing to load global (posix|os|nt).system"):
        load_state_dict(p)


def _vgg_sd():
    sd = {}
    cin = 3
    convs = [c for c in F._VGG19_CFG if c != "P"]
    rng = np.random.default_rng(0)
    for idx, cout in zip(F._VGG19_TORCH_INDICES, convs):
        sd[f"features.{idx}.weight"] = (rng.standard_normal((cout, cin, 3, 3)) * np.sqrt(2 / (9 * cin))).astype(
            np.float32
        )
        sd[f"features.{idx}.bias"] = np.zeros(cout, np.float32)
        cin = cout
    return sd


def _named_by_hash(tmp_path, sd, wrong=False):
    p = tmp_path / "tmp.pth"
    write_zip(p, sd)
    digest = hashlib.sha256(p.read_bytes()).hexdigest()[:8]
    dest = tmp_path / f"vgg19-{'00000000' if wrong else digest}.pth"
    shutil.move(p, dest)
    return dest


def test_vgg19_loader_verifies_hash_caches_and_runs(tmp_path):
    sd = _vgg_sd()
    path = _named_by_hash(tmp_path, sd)
    net = F.load_vgg19(path, tmp_path / "cache")
    assert net.info["features"] == "vgg19-imagenet" and net.info["pretrained"]
    cached = tmp_path / "cache" / (path.stem + ".features.npz")
    assert cached.is_file()
    feats = net(jnp.full((32, 32, 3), 0.5))
    assert [f.shape for f in feats] == [(32, 32, 3), (32, 32, 64), (16, 16, 128), (8, 8, 256), (4, 4, 512), (2, 2, 512)]
    # the cache gives the same network
    again = F.load_vgg19(path, tmp_path / "cache")
    for (w1, b1), (w2, b2) in zip(net.weights, again.weights):
        np.testing.assert_array_equal(w1, w2)
        np.testing.assert_array_equal(b1, b2)
    # torch's OIHW became HWIO
    np.testing.assert_array_equal(net.weights[0][0][:, :, 1, 5], sd["features.0.weight"][5, 1])


def test_vgg19_hash_mismatch_is_refused(tmp_path):
    path = _named_by_hash(tmp_path, {"features.0.weight": np.zeros((1, 1, 1, 1), np.float32)}, wrong=True)
    with pytest.raises(F.WeightsError, match="does not start with 00000000"):
        F.load_vgg19(path, tmp_path / "cache")


def test_auto_falls_back_loudly_and_records_it(tmp_path, monkeypatch, capsys):
    monkeypatch.setattr(F, "find_vgg19_file", lambda source: None)
    offline = F.WeightsSource(cache=tmp_path / "empty", offline=True)
    net = F.load_features("auto", weights=offline)
    assert net.info["features"] == F.FALLBACK_NAME and not net.info["pretrained"]
    err = capsys.readouterr().err
    assert err.count("WARNING: pretrained VGG-19") == 1 and "random multi-scale" in err  # once, on stderr
    assert str(tmp_path / "empty") in err  # where to put the file
    with pytest.raises(F.WeightsError):
        F.load_features("vgg19", weights=offline)


def test_weights_source_reads_the_environment_it_is_given(tmp_path):
    assert F.WeightsSource.from_environ({}) == F.WeightsSource()
    source = F.WeightsSource.from_environ(
        {"NDAE_CACHE": str(tmp_path), "NDAE_VGG19": str(tmp_path / "w.pth"), "NDAE_OFFLINE": "True"}
    )
    assert source == F.WeightsSource(cache=tmp_path, file=tmp_path / "w.pth", offline=True)
    assert not F.WeightsSource.from_environ({"NDAE_OFFLINE": "0"}).offline
    (tmp_path / "w.pth").write_bytes(b"x")
    assert F.find_vgg19_file(source) == tmp_path / "w.pth"  # the named file first


def test_fallback_is_seeded():
    a, b, c = F.random_multiscale(0), F.random_multiscale(0), F.random_multiscale(1)
    np.testing.assert_array_equal(a.weights[0][0], b.weights[0][0])
    assert not np.array_equal(a.weights[0][0], c.weights[0][0])
    img = jax.random.uniform(jax.random.PRNGKey(0), (32, 32, 3))
    assert [f.shape for f in a(img)] == [(32, 32, 3), (32, 32, 64), (16, 16, 64), (8, 8, 64)]


def _correlation_length(img: np.ndarray) -> float:
    """Pixels until the luminance autocorrelation falls below 1/2 (periodic, averaged over x and y)."""
    lum = img.mean(-1)
    lum = lum - lum.mean()
    spec = np.abs(np.fft.fft2(lum)) ** 2
    ac = np.real(np.fft.ifft2(spec))
    ac /= ac[0, 0]
    prof = 0.5 * (ac[0, : lum.shape[1] // 2] + ac[: lum.shape[0] // 2, 0])
    below = np.nonzero(prof < 0.5)[0]
    return float(below[0]) if len(below) else float(len(prof))


def test_fallback_features_synthesise_texture_structure():
    """Optimising an image from noise against one exemplar frame with the fallback features gives blobs at the
    exemplar's scale (correlation length within 2x of the exemplar's), not coloured noise (length ~1 px)."""
    import optax

    from ndae.ode.exemplar import load_exemplar
    from ndae.ode.losses import sliced_wasserstein

    size = 48
    ex = load_exemplar(RUSTING_STEEL, size, 100, 0.0, 5.0)
    target = jnp.asarray(ex.frames[70])
    net = F.random_multiscale(0)
    tf = net(target)
    x = jax.random.uniform(jax.random.PRNGKey(0), (size, size, 3))
    opt = optax.adam(0.02)
    st = opt.init(x)

    @jax.jit
    def step(x, st, key):
        loss, g = jax.value_and_grad(lambda x: sliced_wasserstein(net(x), tf, key))(x)
        u, st = opt.update(g, st)
        return jnp.clip(optax.apply_updates(x, u), 0, 1), st, loss

    first = None
    for i in range(250):
        x, st, loss = step(x, st, jax.random.PRNGKey(i))
        first = float(loss) if first is None else first
    out = np.asarray(x)
    lt, lo, ln = (
        _correlation_length(np.asarray(target)),
        _correlation_length(out),
        _correlation_length(np.asarray(jax.random.uniform(jax.random.PRNGKey(0), (size, size, 3)))),
    )
    assert float(loss) < first / 20
    assert ln <= 1.0 and lt >= 2.0
    assert lt / 2 <= lo <= lt * 2, (lt, lo)
    # colour statistics follow as well
    np.testing.assert_allclose(out.mean(axis=(0, 1)), np.asarray(target).mean(axis=(0, 1)), atol=0.05)


def _steel(size=32):
    from ndae.ode.exemplar import load_exemplar

    return load_exemplar(RUSTING_STEEL, size, 100, 0.0, 5.0).frames


def test_exemplar_pca_is_whitened_seeded_and_shaped():
    frames = _steel()
    a, b = F.exemplar_pca(frames), F.exemplar_pca(frames)
    np.testing.assert_array_equal(a.weights[0][0], b.weights[0][0])
    assert a.info["features"] == "exemplar-pca-v1" and not a.info["pretrained"]
    assert [f.shape for f in a(jnp.asarray(frames[0]))] == [(32, 32, 3), (32, 32, 64), (16, 16, 64), (8, 8, 64)]
    # on the exemplar's own full-resolution patches every kept component responds with std ~ gain (whitened), and
    # the two signs of each component are mirror images
    w, bias = (np.asarray(x, np.float64) for x in a.weights[0])
    win = np.lib.stride_tricks.sliding_window_view(frames - 0.5, (5, 5), axis=(1, 2))  # (n, h', w', 3, 5, 5)
    patches = np.moveaxis(win, 3, -1).reshape(-1, 75)  # patch layout (ky, kx, c), as the filters
    resp = patches @ w.reshape(75, -1) + bias
    stds = resp[:, :32].std(axis=0)
    assert np.all(stds < 0.5 * 1.6) and np.median(stds) == pytest.approx(0.5, rel=0.35)
    np.testing.assert_allclose(resp[:, :32], -resp[:, 32:], atol=1e-9)
    assert abs(resp[:, :32].mean()) < 0.05  # centred on the exemplar's mean patch


def test_exemplar_pca_sees_per_pixel_noise_better_than_random_filters():
    """Relative to the exemplar's own change over time (frame 0 vs frame 50), per-pixel noise of std 0.05 on frame 0
    costs the SWD at least 1.5x more under the exemplar-PCA features than under the random ones (measured: 2x)."""
    from ndae.ode.losses import sliced_wasserstein

    frames = _steel()
    clean = jnp.asarray(frames[0])
    noisy = jnp.clip(clean + 0.05 * jax.random.normal(jax.random.PRNGKey(0), clean.shape), 0, 1)
    later = jnp.asarray(frames[50])

    def ratio(net):
        d = lambda x: np.mean([float(sliced_wasserstein(net(x), net(clean), jax.random.PRNGKey(k))) for k in range(4)])
        return d(noisy) / d(later)

    assert ratio(F.exemplar_pca(frames)) > 1.5 * ratio(F.random_multiscale(0))


def test_load_features_fallback_choice(monkeypatch, capsys):
    monkeypatch.setattr(F, "find_vgg19_file", lambda source: None)
    frames = _steel(16)
    offline = F.WeightsSource(offline=True)
    assert F.load_features("auto", fallback="pca", exemplar=frames, weights=offline).info["features"] == (
        "exemplar-pca-v1"
    )
    assert "exemplar-PCA" in capsys.readouterr().err
    assert F.load_features("pca", exemplar=frames).info["features"] == "exemplar-pca-v1"
    with pytest.raises(ValueError, match="built from the exemplar"):
        F.load_features("pca")
    with pytest.raises(ValueError, match="too small for 5x5 patches"):
        F.exemplar_pca(np.zeros((2, 4, 4, 3), np.float32))
    with pytest.raises(ValueError, match="unknown fallback"):
        F.load_features("auto", fallback="sobel")
