"""What the benchmark scripts compute and which files they touch (their runs are too long for the suite)."""

import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
import relight  # noqa: E402


def test_relight_map_errors_are_per_map_mean_absolute_errors_over_frames():
    frames = 3
    diffuse = np.zeros((frames, 4, 4, 3), np.float32) + np.array([0.2, 0.4, 0.6], np.float32)
    specular = np.full((frames, 4, 4, 3), 0.04, np.float32)
    roughness = np.stack([np.full((4, 4, 2), r, np.float32) for r in (0.1, 0.3, 0.5)])
    means = relight.map_means(diffuse, specular, roughness)
    assert means.shape == (frames, 8)
    np.testing.assert_allclose(means[2], [0.2, 0.4, 0.6, 0.04, 0.04, 0.04, 0.5, 0.5], rtol=1e-6)
    truth = means.copy()
    truth[:, 0:3] += 0.1  # the diffuse off by 0.1 everywhere
    truth[-1, 6:8] = 0.2  # the last frame's roughness off by 0.3
    errors = relight.map_errors(means, truth)
    assert errors["diffuse_error"] == pytest.approx(0.1, abs=1e-6)
    assert errors["specular_error"] == pytest.approx(0.0, abs=1e-7)
    assert errors["roughness_error"] == pytest.approx(0.3 / frames, abs=1e-6)
    assert errors["roughness_first"] == [0.1, 0.1] and errors["roughness_last"] == [0.5, 0.5]


def test_relight_empties_its_own_folders_and_keeps_the_rest(tmp_path):
    for own in ("truth", "run", "framewise"):
        (tmp_path / own / "old").mkdir(parents=True)
        (tmp_path / own / "old" / "stale.json").write_text("{}")
    (tmp_path / "notes.txt").write_text("mine")
    (tmp_path / "runs").mkdir()
    (tmp_path / "runs" / "keep.json").write_text("{}")
    folders = relight.fresh_folders(tmp_path)
    assert folders == (tmp_path / "truth", tmp_path / "run", tmp_path / "framewise")
    assert not any(f.exists() for f in folders)
    assert (tmp_path / "notes.txt").read_text() == "mine" and (tmp_path / "runs" / "keep.json").read_text() == "{}"
    assert relight.fresh_folders(tmp_path / "new") == tuple(tmp_path / "new" / n for n in ("truth", "run", "framewise"))
