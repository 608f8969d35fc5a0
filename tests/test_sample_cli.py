"""Sampling and the command line: outputs, determinism, any size, seamless tiling, one-line errors."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest
from PIL import Image

from ndae.export.media import read_video_frames
from ndae.ode.sample import frame_times, load_run, sample_images
from ndae.pipeline.cli import main


def test_sample_any_size_and_deterministic(trained_run):
    run, _ = trained_run
    loaded = load_run(run)
    times = frame_times(loaded.config, 5)
    a, steps = sample_images(loaded, 32, times, seed=3)
    b, _ = sample_images(loaded, 32, times, seed=3)
    c, _ = sample_images(loaded, 32, times, seed=4)
    assert a.shape == (5, 32, 32, 3) and steps > 0
    np.testing.assert_array_equal(a, b)
    assert np.abs(a - c).mean() > 1e-3
    with pytest.raises(ValueError, match="multiple of 2"):
        sample_images(loaded, 33, times)


def test_warmup_frames_only_when_asked(trained_run):
    loaded = load_run(trained_run[0])
    cfg = loaded.config
    t = frame_times(cfg, 11)
    tw = frame_times(cfg, 11, warmup=True)
    assert t[0] == cfg.t_start and len(t) == 11
    assert tw[0] == cfg.t_warmup and len(tw) == 11 + 2 and np.all(np.diff(tw) > 0)  # dt = 0.5, warm-up of 1


def test_samples_tile_without_seam(trained_run):
    """Across the wrap-around edge the image changes no more than between neighbouring interior pixels."""
    loaded = load_run(trained_run[0])
    img, _ = sample_images(loaded, 32, frame_times(loaded.config, 2), seed=0)
    x = img[-1]
    interior = np.abs(np.diff(x, axis=1)).mean()
    seam = np.abs(x[:, -1] - x[:, 0]).mean()
    assert 0.7 < seam / interior < 1.4, (seam, interior)


def test_cli_sample_writes_frames_mp4_gif(trained_run, tmp_path):
    run, _ = trained_run
    out = tmp_path / "s"
    assert main(["sample", str(run), "--out", str(out), "--size", "32", "--frames", "7", "--seed", "2"]) == 0
    pngs = sorted((out / "frames").glob("frame_*.png"))
    assert [p.name for p in pngs] == [f"frame_{i:04d}.png" for i in range(7)]
    assert Image.open(pngs[0]).size == (32, 32)
    mp4 = read_video_frames(out / "sample.mp4")
    gif = read_video_frames(out / "sample.gif")
    assert mp4.shape[0] == 7 and gif.shape[0] == 7
    info = json.loads((out / "sample.json").read_text())
    assert info["size"] == 32 and len(info["times"]) == 7 and info["solver_steps"] > 0
    # the PNGs hold exactly the sampled frames
    loaded = load_run(run)
    ref, _ = sample_images(loaded, 32, np.asarray(info["times"], np.float32), seed=2)
    np.testing.assert_array_equal(np.asarray(Image.open(pngs[3])), (ref[3] * 255 + 0.5).astype(np.uint8))


def test_cli_default_frame_count_is_the_exemplars(trained_run, tmp_path):
    out = tmp_path / "d"
    assert main(["sample", str(trained_run[0]), "--out", str(out)]) == 0
    assert len(list((out / "frames").glob("*.png"))) == 12
    # sampling again with fewer frames leaves exactly one sequence in the folder
    assert main(["sample", str(trained_run[0]), "--out", str(out), "--frames", "4"]) == 0
    assert sorted(p.name for p in (out / "frames").glob("*.png")) == [f"frame_{i:04d}.png" for i in range(4)]


def _cli(args, tmp_path):
    r = subprocess.run(
        [sys.executable, "-m", "ndae.pipeline.cli", *args],
        capture_output=True,
        text=True,
        cwd=tmp_path,
        env={**__import__("os").environ, "NDAE_OFFLINE": "1"},
    )
    return r.returncode, r.stderr.strip().splitlines()


@pytest.mark.parametrize("case", ["missing", "broken", "single", "not_a_run"])
def test_cli_errors_are_one_line(tmp_path, case):
    if case == "missing":
        args = ["train", str(tmp_path / "nope.webp"), "--out", str(tmp_path / "r")]
    elif case == "broken":
        (tmp_path / "bad.gif").write_bytes(b"GIF89a broken")
        args = ["train", str(tmp_path / "bad.gif"), "--out", str(tmp_path / "r")]
    elif case == "single":
        Image.new("RGB", (16, 16)).save(tmp_path / "one.png")
        args = ["train", str(tmp_path / "one.png"), "--out", str(tmp_path / "r")]
    else:
        (tmp_path / "empty").mkdir()
        args = ["sample", str(tmp_path / "empty"), "--out", str(tmp_path / "s")]
    code, err = _cli(args, tmp_path)
    assert code == 2, err
    assert len(err) == 1 and err[0].startswith("ndae: error: "), err


def test_cli_resume_of_other_kind_and_corrupt_checkpoint(trained_run, tmp_path):
    import shutil

    run = tmp_path / "copy"
    shutil.copytree(trained_run[0], run)
    code, err = _cli(["train", str(trained_run[1]), "--kind", "svbrdf", "--out", str(run), "--resume"], tmp_path)
    assert code == 2 and len(err) == 1 and "of kind 'rgb'" in err[0], err
    (run / "checkpoint.ndae").write_bytes(b"NDAE-CKPT-1\n\x00\x00")
    code, err = _cli(["sample", str(run), "--out", str(tmp_path / "s")], tmp_path)
    assert code == 2 and len(err) == 1 and "corrupt" in err[0], err


def test_demo_end_to_end_small(tmp_path, capsys):
    """The demo's whole path at a tiny size: train, sample at twice the size, side-by-side video, tiling, summary."""
    out = tmp_path / "demo"
    assert main(["demo", "--out", str(out), "--iters", "6", "--size", "16"]) == 0
    summary = json.loads((out / "demo.json").read_text())
    assert summary["sample_size"] == 32 and summary["features"] == "exemplar-pca-v1"  # the quick fallback
    frames = sorted((out / "sample" / "frames").glob("*.png"))
    assert len(frames) == 99 and Image.open(frames[0]).size == (32, 32)  # as many frames as the exemplar
    video = read_video_frames(out / "side_by_side.mp4")
    assert video.shape[0] == 99 and video.shape[2] > 2 * video.shape[1] - 16  # two panels side by side
    printed = capsys.readouterr().out
    assert "side_by_side.mp4" in printed and str(out / "run") in printed
