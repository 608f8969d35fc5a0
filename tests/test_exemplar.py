"""Exemplar loading: every container, every pixel format, and the one-line errors."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import RUSTING_STEEL, growing_spots
from PIL import Image

from ndae.ode.exemplar import ExemplarError, load_exemplar, resample_indices


def _write_folder(folder, frames, suffix=".png", mode=None):
    folder.mkdir()
    for i, f in enumerate(frames):
        img = Image.fromarray(f)
        if mode:
            img = img.convert(mode)
        img.save(folder / f"f_{i:03d}{suffix}")
    return folder


def test_gif_times_and_shape(spots_gif):
    ex = load_exemplar(spots_gif, 16, 100, 0.0, 5.0)
    assert ex.frames.shape == (12, 16, 16, 3) and ex.frames.dtype == np.float32
    assert ex.times[0] == 0.0 and ex.times[-1] == pytest.approx(5.0)
    np.testing.assert_allclose(np.diff(ex.times), 5.0 / 11, rtol=1e-5)
    # the spots grow: mean brightness falls over time
    assert ex.frames[0].mean() > ex.frames[-1].mean() + 0.05


def test_resample_keeps_first_and_last():
    idx = resample_indices(99, 10)
    assert idx[0] == 0 and idx[-1] == 98 and len(idx) == 10
    assert list(resample_indices(5, 100)) == [0, 1, 2, 3, 4]


def test_index_at_is_floor_of_time(spots_gif):
    ex = load_exemplar(spots_gif, 16, 100, 0.0, 5.0)
    dt = 5.0 / 11
    assert ex.index_at(0.0) == 0
    assert ex.index_at(dt * 3 + 0.01) == 3
    assert ex.index_at(dt * 3 - 0.01) == 2
    assert ex.index_at(99.0) == 11 and ex.index_at(-1.0) == 0


def test_real_webp_exemplar_resampled():
    ex = load_exemplar(RUSTING_STEEL, 32, 10, 0.0, 5.0)
    assert ex.frames.shape == (10, 32, 32, 3)
    assert 0.0 <= ex.frames.min() and ex.frames.max() <= 1.0


def test_center_crop_and_antialiased_resize(tmp_path):
    frames = growing_spots(3, 32)
    wide = np.concatenate([np.zeros((3, 32, 16, 3), np.uint8), frames, np.zeros((3, 32, 16, 3), np.uint8)], axis=2)
    ex = load_exemplar(_write_folder(tmp_path / "w", wide), 32, 10, 0, 1)
    np.testing.assert_allclose(ex.frames[0], frames[0] / 255.0, atol=1e-6)  # the black borders are cropped away
    small = load_exemplar(tmp_path / "w", 8, 10, 0, 1)
    # antialiased: the 8x8 version's mean equals the crop's mean (a point-sampled resize would not)
    assert abs(small.frames[0].mean() - frames[0].mean() / 255.0) < 0.02


@pytest.mark.parametrize("mode", ["L", "LA", "RGBA", "P", "I;16"])
def test_pixel_formats_are_converted(tmp_path, mode):
    frames = growing_spots(3, 16)
    folder = tmp_path / mode.replace(";", "")
    folder.mkdir()
    for i, f in enumerate(frames):
        if mode == "I;16":
            grey = (f.mean(-1) * 257).astype(np.uint16)
            Image.fromarray(grey).save(folder / f"{i}.png")
        else:
            Image.fromarray(f).convert(mode).save(folder / f"{i}.png")
    ex = load_exemplar(folder, 16, 10, 0, 1)
    assert ex.frames.shape == (3, 16, 16, 3)
    assert 0.3 < ex.frames[0].mean() < 1.0  # not black, not overflowing: scaled right (16-bit included)
    if mode in ("L", "LA", "I;16"):
        np.testing.assert_allclose(ex.frames[..., 0], ex.frames[..., 2])


def test_rgba_alpha_composited(tmp_path):
    folder = tmp_path / "a"
    folder.mkdir()
    for i in range(2):
        rgba = np.zeros((8, 8, 4), np.uint8)
        rgba[..., :3] = 200
        rgba[..., 3] = 0 if i == 0 else 255
        Image.fromarray(rgba, "RGBA").save(folder / f"{i}.png")
    ex = load_exemplar(folder, 8, 10, 0, 1)
    assert ex.frames[0].max() == 0.0 and ex.frames[1].mean() == pytest.approx(200 / 255, abs=1e-6)


def test_mp4(tmp_path):
    from ndae.export.media import write_mp4

    frames = growing_spots(6, 32)
    p = tmp_path / "v.mp4"
    write_mp4(frames / 255.0, p, fps=10)
    ex = load_exemplar(p, 16, 100, 0, 5)
    assert ex.frames.shape == (6, 16, 16, 3)
    assert ex.frames[0].mean() > ex.frames[-1].mean()


def test_exr_folder_and_timestamps(tmp_path):
    import OpenEXR

    folder = tmp_path / "exr"
    folder.mkdir()
    frames = growing_spots(5, 16).astype(np.float32) / 255
    for i, f in enumerate(frames):
        with OpenEXR.File({"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage}, {"RGB": f}) as out:
            out.write(str(folder / f"{i:02d}.exr"))
    (folder / "timestamps.txt").write_text("0\n1\n2\n6\n10\n")
    ex = load_exemplar(folder, 16, 100, 0.0, 5.0)
    np.testing.assert_allclose(ex.frames, frames, atol=1e-6)
    np.testing.assert_allclose(ex.times, [0, 0.5, 1.0, 3.0, 5.0], atol=1e-6)  # sparse key frames keep their times
    assert ex.index_at(2.9) == 2 and ex.index_at(3.0) == 3


def _one_line(excinfo, name):
    msg = str(excinfo.value)
    assert "\n" not in msg and name in msg, msg
    return msg


def test_missing_file(tmp_path):
    with pytest.raises(ExemplarError) as e:
        load_exemplar(tmp_path / "nope.gif", 16, 10, 0, 1)
    assert "no such file" in _one_line(e, "nope.gif")


def test_unreadable_file(tmp_path):
    p = tmp_path / "broken.gif"
    p.write_bytes(b"definitely not a gif")
    with pytest.raises(ExemplarError) as e:
        load_exemplar(p, 16, 10, 0, 1)
    _one_line(e, "broken.gif")


def test_too_few_frames(tmp_path):
    p = tmp_path / "single.gif"
    Image.fromarray(growing_spots(1, 16)[0]).save(p)
    with pytest.raises(ExemplarError) as e:
        load_exemplar(p, 16, 10, 0, 1)
    assert "at least 2" in _one_line(e, "single.gif")


def test_mixed_sizes_name_the_frame(tmp_path):
    folder = tmp_path / "mixed"
    folder.mkdir()
    Image.fromarray(growing_spots(1, 16)[0]).save(folder / "a.png")
    Image.fromarray(growing_spots(1, 24)[0]).save(folder / "b.png")
    with pytest.raises(ExemplarError) as e:
        load_exemplar(folder, 16, 10, 0, 1)
    assert "differs" in _one_line(e, "b.png")


def test_folder_without_frames(tmp_path):
    folder = tmp_path / "docs"
    folder.mkdir()
    (folder / "notes.txt").write_text("hello")
    with pytest.raises(ExemplarError) as e:
        load_exemplar(folder, 16, 10, 0, 1)
    _one_line(e, "docs")


def test_corrupt_frame_in_folder(tmp_path):
    folder = _write_folder(tmp_path / "f", growing_spots(3, 16))
    (folder / "f_001.png").write_bytes(b"\x89PNG broken")
    with pytest.raises(ExemplarError) as e:
        load_exemplar(folder, 16, 10, 0, 1)
    _one_line(e, "f_001.png")


def test_bad_timestamps(tmp_path):
    folder = _write_folder(tmp_path / "t", growing_spots(3, 16))
    (folder / "timestamps.txt").write_text("0\n2\n1\n")
    with pytest.raises(ExemplarError) as e:
        load_exemplar(folder, 16, 10, 0, 1)
    assert "increase" in _one_line(e, "timestamps.txt")
    (folder / "timestamps.txt").write_text("0\n1\n")
    with pytest.raises(ExemplarError) as e:
        load_exemplar(folder, 16, 10, 0, 1)
    assert "2 timestamps for 3 frames" in _one_line(e, "timestamps.txt")
