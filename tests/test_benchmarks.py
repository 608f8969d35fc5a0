"""What the benchmark scripts compute and which files they touch (their runs are too long for the suite)."""

import json
import shutil
import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
import quality  # noqa: E402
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


def test_quality_means_every_figure_over_samples_and_keeps_the_spread():
    def row(gram, p0, g0, steps):
        figures = dict(time_order=1.0, structure=0.5, first_patch=p0, first_gradient_ratio=g0, change=1.0)
        return dict(
            figures,
            colour_path=0.2,
            first_frame_passes=True,
            gram=gram,
            swd=2 * gram,
            gram_by_time=[gram, 3 * gram],
            non_straightness=0.1,
            solver_steps=steps,
        )

    one = quality.mean_scores([row(0.01, 0.2, 1.2, 20)])
    assert one["gram"] == 0.01 and one["solver_steps"] == 20 and "gram_std" not in one and "samples" not in one
    # the first frame passes on each sample (gradient ratios 1.2 and 1.4), and so on their mean (1.3)
    two = quality.mean_scores([row(0.01, 0.2, 1.2, 20), row(0.03, 0.4, 1.4, 26)])
    assert two["samples"] == 2 and two["solver_steps"] == 26  # the most any sample took
    assert two["gram"] == pytest.approx(0.02) and two["swd"] == pytest.approx(0.04)
    assert two["gram_std"] == pytest.approx(0.01) and two["swd_std"] == pytest.approx(0.02)
    assert two["first_patch"] == pytest.approx(0.3) and two["gram_by_time"] == pytest.approx([0.02, 0.06])
    assert two["first_frame_passes"] is True
    assert [s["gram"] for s in two["per_sample"]] == [0.01, 0.03]
    # judged on the mean: ratios 1.2 and 2.0 average to 1.6, outside [0.5, 1.5], whatever the samples said
    assert quality.mean_scores([row(0.01, 0.2, 1.2, 20), row(0.01, 0.2, 2.0, 20)])["first_frame_passes"] is False


def test_quality_rescores_a_run_as_the_mean_of_its_samples(trained_run):
    from ndae.ode.features import load_features

    run, _ = trained_run
    features = load_features("random", seed=0, quiet=True)
    first, ex = quality.score_run(run, features, samples=1)
    both, ex2 = quality.score_run(run, features, samples=2)
    assert np.array_equal(ex, ex2) and ex.shape[1:3] == (16, 16)
    assert both["per_sample"][0]["gram"] == pytest.approx(first["gram"])  # sampling seed 1 comes first
    second = both["per_sample"][1]["gram"]
    assert second != pytest.approx(first["gram"], rel=1e-6)  # another noise, another sequence
    assert both["gram"] == pytest.approx((first["gram"] + second) / 2)
    rows = quality.rescore([str(run), str(run)], features, samples=1)
    assert [r["method"] for r in rows] == [f"run {run.name}"] * 2 + ["static (frame 0 repeated)"]
    assert rows[0]["gram"] == pytest.approx(first["gram"]) and rows[2]["change"] == 0.0


def test_quality_means_seeds_into_one_row_with_their_spread():
    def row(seed, gram, change, train_s, steps):
        per = dict(time_order=1.0, structure=0.9, first_patch=0.1, first_gradient_ratio=1.0, change=change)
        return dict(
            exemplar="rusting_steel",
            method="ndae rgb long",
            seed=seed,
            iters=7500,
            train_s=train_s,
            teacher_s=None,
            **per,
            colour_path=0.2,
            first_frame_passes=True,
            gram=gram,
            swd=2 * gram,
            gram_std=0.5,  # across samples: not a figure to average
            samples=6,
            per_sample=[{"gram": gram}],
            gram_by_time=[gram, 2 * gram],
            solver_steps=steps,
        )

    mean = quality.seed_mean([row(1, 0.01, 0.7, 2000.0, 20), row(2, 0.03, 0.9, 3000.0, 26)])
    assert mean["exemplar"] == "rusting_steel" and mean["seed"] == "1-2" and mean["seeds"] == 2
    assert mean["method"].startswith("ndae rgb long, mean of 2 seeds")
    assert mean["gram"] == pytest.approx(0.02) and mean["change"] == pytest.approx(0.8)
    assert mean["gram_std"] == pytest.approx(0.01) and mean["swd_std"] == pytest.approx(0.02)  # across the seeds
    assert mean["gram_by_time"] == pytest.approx([0.02, 0.04]) and mean["solver_steps"] == 26
    assert mean["train_s"] == pytest.approx(2500.0) and mean["train_spread"] == pytest.approx(1.5)
    assert [s["seed"] for s in mean["per_seed"]] == [1, 2] and mean["per_seed"][1]["gram"] == pytest.approx(0.03)
    assert "samples" not in mean and "teacher_s" not in mean and mean["first_frame_passes"] is True
