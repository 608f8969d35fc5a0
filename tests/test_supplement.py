"""The paper's supplement: the zeroth-order model, training on sparse key frames (and a cut-short time range),
dynamics transfer, and the ablation table."""

from __future__ import annotations

import json

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from conftest import growing_spots, tiny_rgb_config
from PIL import Image

from ndae.ode.dynamics import ZerothOrder, make_dynamics
from ndae.ode.exemplar import Exemplar, load_exemplar, training_frames
from ndae.ode.sample import frame_times, load_run, sample_images, sample_latents
from ndae.ode.train import train
from ndae.ode.transfer import Encoding, transfer_latents
from ndae.pipeline.cli import main


def _cli(capsys, *argv):
    code = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return code, out, err.strip().splitlines()


@pytest.fixture(scope="module")
def zeroth_run(tmp_path_factory):
    root = tmp_path_factory.mktemp("zeroth")
    gif = root / "spots.gif"
    imgs = [Image.fromarray(f) for f in growing_spots()]
    imgs[0].save(gif, save_all=True, append_images=imgs[1:], duration=50, loop=0)
    train(gif, root / "run", tiny_rgb_config(order=0), progress=False)
    return root / "run", gif


# ---- the zeroth-order model ----


def test_zeroth_order_trajectory_is_the_network_at_each_time():
    from ndae.ode.unet import UNet, UNetConfig

    net = UNet(UNetConfig(channels=4, widths=(4, 8), attention=False), key=jax.random.PRNGKey(0))
    noise = jax.random.normal(jax.random.PRNGKey(1), (8, 8, 4))
    ts = jnp.asarray([0.0, 1.5, 5.0])
    zs, steps, ok = ZerothOrder().trajectory(net, noise, -1.0, ts, 16)
    assert zs.shape == (3, 8, 8, 4) and int(steps) == 0 and bool(ok)
    for t, z in zip(ts, zs):
        np.testing.assert_allclose(z, net(t, noise), atol=1e-6)
    # advance keeps the noise as the carry (the refresh cycle supervises one noise at R times), no solver steps
    t1 = jnp.float32(1.5)
    z1, carry, energy, steps, ok = ZerothOrder().advance(net, noise, jnp.float32(-1.0), t1)
    np.testing.assert_array_equal(carry, noise)
    np.testing.assert_allclose(z1, net(t1, noise), atol=1e-6)
    assert float(energy) == 0.0 and int(steps) == 0


def test_zeroth_order_run_trains_samples_and_refuses_what_it_cannot_do(zeroth_run, tmp_path, capsys):
    run, gif = zeroth_run
    cfg = json.loads((run / "config.json").read_text())
    assert cfg["order"] == 0 and cfg["keyframes"] == 0 and cfg["until"] == 1.0
    log = [json.loads(line) for line in (run / "log.jsonl").read_text().splitlines()]
    assert len(log) == 12 and all(r["steps"] == 0 for r in log)  # no integration
    assert all(np.isfinite(r["loss"]) for r in log)
    loaded = load_run(run)
    assert isinstance(make_dynamics(loaded.config), ZerothOrder)
    times = frame_times(loaded.config, 4)
    images, steps = sample_images(loaded, 16, times, seed=2)
    assert images.shape == (4, 16, 16, 3) and steps == 0
    # frame k is the network at t_k on the seed's noise: the same time gives the same frame, whatever else is asked
    again, _ = sample_images(loaded, 16, times[[2]], seed=2)
    np.testing.assert_allclose(again[0], images[2], atol=1e-6)
    assert not np.allclose(images[0], images[-1])
    code, _, err = _cli(capsys, "sample", run, "--out", tmp_path / "s", "--warmup")
    assert code == 2 and len(err) == 1 and "zeroth-order run" in err[0] and "no warm-up" in err[0], err
    code, _, err = _cli(capsys, "transfer", run, tmp_path / "x.png", "--out", tmp_path / "t")
    assert code == 2 and len(err) == 1, err
    Image.fromarray(growing_spots()[0]).save(tmp_path / "x.png")
    code, _, err = _cli(capsys, "transfer", run, tmp_path / "x.png", "--out", tmp_path / "t")
    assert code == 2 and len(err) == 1 and "zeroth-order run has no state" in err[0], err
    # resuming as another order is refused, with the option that would resume it
    code, _, err = _cli(capsys, "train", gif, "--out", run, "--resume", "--iters", "14")
    assert code == 2 and len(err) == 1 and "order 0, not 1" in err[0] and "--order 0" in err[0], err


def test_direct_preset_is_the_zeroth_order_model_and_resumes_as_one(spots_gif, tmp_path, capsys):
    from ndae.ode.config import configured

    rgb, svbrdf = configured("rgb", "direct"), configured("svbrdf", "direct")
    assert rgb.order == svbrdf.order == 0 and rgb.iters == 5400 and svbrdf.iters == 4800
    # a short init phase, then crops without the mean-colour term and whole frames with it
    assert [(p.loss, p.iters, p.crop, p.colour_weight) for p in svbrdf.phases] == [
        ("init", 120, 0, 0.0),
        ("local", 3480, 0, 0.0),
        ("local", 1200, 64, 1.0),
    ]
    assert svbrdf.colour_weight == 0 and svbrdf.crop == 32
    assert configured("rgb", "direct", order=1).order == 1 and configured("rgb", "quick").order == 1
    run = tmp_path / "run"
    args = ["train", spots_gif, "--out", run, "--preset", "direct", "--size", "16", "--iters", "6"]
    assert _cli(capsys, *args)[0] == 0
    cfg = json.loads((run / "config.json").read_text())
    assert cfg["preset"] == "direct" and cfg["order"] == 0 and len(cfg["phases"]) == 2
    assert _cli(capsys, *args[:-1], "8", "--resume")[0] == 0  # the preset's order, without --order
    assert len((run / "log.jsonl").read_text().splitlines()) == 8
    code, _, err = _cli(capsys, "train", spots_gif, "--out", run, "--resume", "--iters", "10")  # quick: order 1
    assert code == 2 and len(err) == 1 and "order 0, not 1" in err[0], err


def test_zeroth_order_key_frame_run_resumes_exactly(spots_gif, tmp_path):
    """The online state of a zeroth-order run is its noise, and a key-frame cycle is shorter than R: an interrupted
    run resumed from its checkpoint still equals an uninterrupted one."""
    import equinox as eqx

    cfg = tiny_rgb_config(order=0, keyframes=4, checkpoint_every=4)
    train(spots_gif, tmp_path / "straight", cfg, progress=False)
    train(spots_gif, tmp_path / "split", cfg, progress=False, stop_after=6)  # checkpoint of iteration 4 is left
    train(spots_gif, tmp_path / "split", cfg, progress=False, resume=True)
    leaves = lambda run: jax.tree_util.tree_leaves(eqx.filter(load_run(run).model, eqx.is_inexact_array))
    for a, b in zip(leaves(tmp_path / "straight"), leaves(tmp_path / "split")):
        np.testing.assert_array_equal(a, b)


# ---- key frames and a cut-short time range ----


def _exemplar(n: int, times=None) -> Exemplar:
    t = np.linspace(0.0, 5.0, n) if times is None else np.asarray(times)
    return Exemplar(np.arange(n, dtype=np.float32)[:, None, None, None] * np.ones((1, 2, 2, 3), np.float32), t, "x")


def test_training_frames_keep_key_frames_evenly_in_time_with_their_true_times():
    ex = _exemplar(100)
    keys = training_frames(ex, 5, 1.0, 0.0, 5.0)
    assert keys.frames[:, 0, 0, 0].tolist() == [0, 25, 49, 74, 99]  # nearest to 0, 1.25, 2.5 (a tie), 3.75, 5
    np.testing.assert_array_equal(keys.times, ex.times[[0, 25, 49, 74, 99]])
    cut = training_frames(ex, 5, 0.6, 0.0, 5.0)
    assert cut.frames[0, 0, 0, 0] == 0 and cut.times[-1] <= 3.0 + 1e-6 and cut.times[-1] > 2.9 and len(cut.times) == 5
    assert len(training_frames(ex, 0, 0.6, 0.0, 5.0).times) == 60  # every frame of the first 60%
    # uneven true times (a folder with timestamps.txt): even in time, not in index
    uneven = _exemplar(6, [0.0, 0.1, 0.2, 0.3, 2.5, 5.0])
    assert training_frames(uneven, 3, 1.0, 0.0, 5.0).times.tolist() == [0.0, 2.5, 5.0]
    with pytest.raises(ValueError, match="only 1 frame"):
        training_frames(_exemplar(3), 0, 0.1, 0.0, 5.0)


def test_key_frame_run_supervises_only_at_its_key_frames(tmp_path, capsys):
    frames = growing_spots(n=12)
    folder = tmp_path / "frames"
    folder.mkdir()
    for i, f in enumerate(frames):
        Image.fromarray(f).save(folder / f"f_{i:02d}.png")
    # timestamps: the last frames far apart, so even-in-time picks differ from even-in-index ones
    stamps = [0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 20, 40]
    (folder / "timestamps.txt").write_text("\n".join(map(str, stamps)) + "\n")
    run = tmp_path / "run"
    train(folder, run, tiny_rgb_config(keyframes=4, until=0.5), progress=False)
    meta = json.loads((run / "config.json").read_text())
    trained = np.asarray(meta["training_times"])
    # up to half of the range (raw time 20): frames at raw 0..9 and 20; 4 of them evenly in time: 0, 7, 13 -> 9, 20
    raw = np.asarray(stamps, float) / 40 * 5
    np.testing.assert_allclose(trained, raw[[0, 7, 9, 10]], atol=1e-5)
    assert len(meta["exemplar_times"]) == 12
    log = [json.loads(line) for line in (run / "log.jsonl").read_text().splitlines()]
    assert {round(r["t1"], 4) for r in log} <= {round(float(t), 4) for t in trained}  # exact key-frame times only
    assert len({round(r["t1"], 4) for r in log}) >= 3
    # evaluate reports the frames it did not train on apart from those it did
    code, out, err = _cli(capsys, "evaluate", run, "--exemplar", folder, "--out", tmp_path / "m.json")
    assert code == 0, err
    row = json.loads((tmp_path / "m.json").read_text())["rows"][0]
    split = row["frames_split"]
    assert set(split) == {"key", "between", "beyond"}
    assert split["key"]["frames"] + split["between"]["frames"] + split["beyond"]["frames"] == row["frames"]
    assert split["beyond"]["frames"] > 0 and all(np.isfinite(v["gram"]) for v in split.values())
    assert row["variant"] == "4 key frames, until 0.5"
    # resuming as another key-frame set is refused
    code, _, err = _cli(capsys, "train", folder, "--out", run, "--resume", "--keyframes", "5", "--until", "0.5")
    assert code == 2 and "keyframes 4, not 5" in err[0] and "--keyframes 4" in err[0], err


def test_bad_key_frame_options_are_usage_errors(tmp_path, capsys):
    for argv in (["--keyframes", "1"], ["--until", "0"], ["--until", "1.5"], ["--order", "2"]):
        with pytest.raises(SystemExit) as e:
            main(["train", "x.gif", "--out", str(tmp_path / "r"), *argv])
        assert e.value.code == 2
        assert len(capsys.readouterr().err.strip().splitlines()) == 1


# ---- dynamics transfer ----


def test_encoding_is_the_identity_for_a_constant_image():
    picture = jnp.broadcast_to(jnp.asarray([0.2, 0.7, 0.4]), (8, 8, 3))
    state = jax.random.uniform(jax.random.PRNGKey(0), (8, 8, 3))
    enc = Encoding.between(picture, state)
    encoded = enc.encode(picture)
    np.testing.assert_allclose(encoded, np.broadcast_to(enc.state_mean, (8, 8, 3)), atol=1e-6)
    np.testing.assert_allclose(enc.decode(encoded), picture, atol=1e-6)


def _own_start_picture(loaded, seed):
    zs, _ = sample_latents(loaded, 16, np.asarray([loaded.config.t_start], np.float32), seed)
    return loaded.variant.picture(zs[0])


def test_transfer_of_the_runs_own_start_frame_is_plain_sampling(trained_run):
    loaded = load_run(trained_run[0])
    times = frame_times(loaded.config, 5)
    plain, _ = sample_latents(loaded, 16, times, seed=3)
    moved, enc, _ = transfer_latents(loaded, _own_start_picture(loaded, 3), times, seed=3)
    np.testing.assert_allclose(enc.target_mean, enc.state_mean, atol=1e-6)
    np.testing.assert_allclose(moved, plain, atol=1e-4)


def test_transfer_keeps_the_targets_colour_offset(trained_run):
    """A target = the own start picture + delta has the same std: it encodes to the own picture exactly, so the
    trajectory is plain sampling and decoding adds delta back to every frame (float32 error ~1e-6 per op)."""
    loaded = load_run(trained_run[0])
    times = frame_times(loaded.config, 5)
    own = _own_start_picture(loaded, 3)
    delta = jnp.asarray([0.15, -0.1, 0.05])
    plain, _ = sample_latents(loaded, 16, times, seed=3)
    moved, enc, _ = transfer_latents(loaded, own + delta, times, seed=3)
    shift = loaded.variant.picture(moved[-1]) - loaded.variant.picture(plain[-1])
    np.testing.assert_allclose(shift, np.broadcast_to(delta, shift.shape), atol=1e-4)
    np.testing.assert_allclose(enc.target_mean - enc.state_mean, delta, atol=1e-5)
    # the untouched latent channels are those of plain sampling
    np.testing.assert_allclose(moved[..., 3:], plain[..., 3:], atol=1e-4)


def test_transfer_command_rgb_writes_the_sample_layout(trained_run, tmp_path, capsys):
    run, gif = trained_run
    gold = np.clip(load_exemplar(gif, 17, 12, 0.0, 1.0).frames[0] * [1.2, 0.9, 0.3], 0, 1)  # 17^2: cropped to 16
    Image.fromarray((gold * 255).astype(np.uint8)).save(tmp_path / "gold.png")
    code, out, err = _cli(capsys, "transfer", run, tmp_path / "gold.png", "--out", tmp_path / "t", "--frames", "4")
    assert code == 0, err
    info = json.loads((tmp_path / "t" / "transfer.json").read_text())
    assert info["size"] == 16 and len(info["times"]) == 4 and info["times"][0] == 0.0
    frames = [np.asarray(Image.open(tmp_path / "t" / "frames" / f"frame_{i:04d}.png")) / 255 for i in range(4)]
    target = np.asarray(Image.open(tmp_path / "t" / "target.png")) / 255
    assert target.shape == (16, 16, 3)
    # the first frame is the target (encoded and decoded at t_S), within 8-bit rounding
    np.testing.assert_allclose(frames[0], target, atol=2 / 255)
    np.testing.assert_allclose(info["encoding"]["target_mean"], target.reshape(-1, 3).mean(0), atol=2e-3)
    # a gold target stays gold: more red than blue in every frame
    assert all(f[..., 0].mean() > f[..., 2].mean() + 0.2 for f in frames)
    code, _, err = _cli(capsys, "transfer", run, gif.with_suffix(".nope"), "--out", tmp_path / "u")
    assert code == 2 and len(err) == 1 and "no such image" in err[0], err
    (tmp_path / "bad.png").write_bytes(b"not a png")
    code, _, err = _cli(capsys, "transfer", run, tmp_path / "bad.png", "--out", tmp_path / "u")
    assert code == 2 and len(err) == 1 and "bad.png" in err[0] and "not a readable image" in err[0], err


def test_transfer_command_svbrdf_replaces_the_diffuse_albedo(svbrdf_run, tmp_path, capsys):
    from ndae.export.exr import read_frame

    gold = np.broadcast_to(np.asarray([0.9, 0.7, 0.2], np.float32), (16, 16, 3))
    Image.fromarray((gold * 255).astype(np.uint8)).save(tmp_path / "gold.png")
    code, _, err = _cli(capsys, "transfer", svbrdf_run, tmp_path / "gold.png", "--out", tmp_path / "t", "--frames", "3")
    assert code == 0, err
    t = tmp_path / "t"
    for sub in ("centre", "maps", "relit/top", "relit/left", "relit/bottom-right"):
        assert len(list((t / sub).glob("frame_*.png"))) == 3, sub
    manifest = json.loads((t / "export" / "manifest.json").read_text())
    assert len(manifest["frames"]) == 3
    # a flat gold picture: the diffuse albedo of every frame is its linear colour (decoding a flat target is exact)
    for f in manifest["frames"]:
        maps = read_frame(t / "export" / f["file"])
        stored = np.asarray(Image.open(tmp_path / "gold.png"), np.float64) / 255  # the 8-bit picture
        np.testing.assert_allclose(maps.diffuse, stored**2.2, atol=1e-4)
    info = json.loads((t / "transfer.json").read_text())
    assert "diffuse albedo" in info["replaced"]


# ---- the ablation table ----


def test_ablation_table_orders_the_variants(trained_run, zeroth_run, tmp_path, capsys):
    code, out, err = _cli(
        capsys,
        "evaluate",
        trained_run[0],
        zeroth_run[0],
        "--exemplar",
        trained_run[1],
        "--out",
        tmp_path / "m.json",
        "--table",
        "ablation",
    )
    assert code == 0, err
    result = json.loads((tmp_path / "m.json").read_text())
    table = result["ablation_markdown"].splitlines()
    assert table[0].startswith("| | variant | Gram |")
    assert table[2].startswith("| RGB | zeroth order |") and table[3].startswith("|  | ours |")
    assert table[2] in out and table[3] in out
    zeroth = next(r for r in result["rows"] if r.get("variant") == "zeroth order")
    assert f"{zeroth['gram']:.3f}" in table[2]
