"""What the benchmark scripts compute and which files they touch (their runs are too long for the suite)."""

import json
import shutil
import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
import relight  # noqa: E402

from ndae.export.outdir import MARKER, OutputError  # noqa: E402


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


def _ndae_outputs(root: Path) -> None:
    """truth/ and framewise/ as ndae outputs (a marker), run/ as a run folder (its config names an ndae version)."""
    for own in ("truth", "framewise"):
        (root / own / "old").mkdir(parents=True)
        (root / own / "old" / "stale.json").write_text("{}")
        (root / own / MARKER).write_text(json.dumps({"format": "ndae-output", "written": ["old/stale.json"]}))
    (root / "run").mkdir()
    (root / "run" / "config.json").write_text(json.dumps({"ndae_version": "0"}))


def test_relight_empties_its_own_folders_and_keeps_the_rest(tmp_path):
    _ndae_outputs(tmp_path)
    (tmp_path / "notes.txt").write_text("mine")
    (tmp_path / "runs").mkdir()
    (tmp_path / "runs" / "keep.json").write_text("{}")
    folders = relight.fresh_folders(tmp_path)
    assert folders == (tmp_path / "truth", tmp_path / "run", tmp_path / "framewise")
    assert not any(f.exists() for f in folders)
    assert (tmp_path / "notes.txt").read_text() == "mine" and (tmp_path / "runs" / "keep.json").read_text() == "{}"
    assert relight.fresh_folders(tmp_path / "new") == tuple(tmp_path / "new" / n for n in ("truth", "run", "framewise"))
    (tmp_path / "run").mkdir()  # an empty folder of the name holds nothing to lose
    relight.fresh_folders(tmp_path)
    assert not (tmp_path / "run").exists()


@pytest.mark.parametrize("user_path", ["run/data.csv", "framewise"])
def test_relight_refuses_a_users_folder_or_file_of_its_names_and_removes_nothing(tmp_path, user_path):
    _ndae_outputs(tmp_path)
    target = tmp_path / user_path
    if target.name == "framewise":  # a user's file where the baseline's folder goes
        shutil.rmtree(target)
    else:  # a user's folder where the run goes
        shutil.rmtree(target.parent)
        target.parent.mkdir()
    target.write_text("mine")
    name = Path(user_path).parts[0]
    with pytest.raises(OutputError, match=rf"^--out {tmp_path}: '{name}' was not written by ndae; not removed"):
        relight.fresh_folders(tmp_path)
    assert target.read_text() == "mine"
    assert (tmp_path / "truth" / "old" / "stale.json").exists()  # checked before anything is removed
