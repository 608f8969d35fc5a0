"""Retiming (ode/clock.py): frame times spread by change, the run's clock, and sampling in the exemplar's clock."""

from __future__ import annotations

import json

import numpy as np
import pytest
from conftest import tiny_rgb_config

from ndae.metrics import realism
from ndae.ode.clock import Clock, change_times, frame_changes, retimed, running_median
from ndae.ode.config import ConfigError
from ndae.ode.exemplar import Exemplar, load_exemplar
from ndae.ode.features import random_multiscale
from ndae.ode.sample import frame_times, load_run, sample
from ndae.ode.train import train
from ndae.pipeline.cli import main
from ndae.pipeline.commands import sample_times
from ndae.pipeline.evaluation import evaluate_runs


def test_change_times_closed_forms():
    times = np.array([0.0, 1.0, 2.0, 3.0], np.float32)
    # every interval: half its third of the span, plus half its share of the change (all in the middle one)
    np.testing.assert_allclose(change_times(times, np.array([0.0, 3.0, 0.0]), 0.5), [0, 0.5, 2.5, 3], atol=1e-6)
    np.testing.assert_allclose(change_times(times, np.array([1.0, 1.0, 1.0]), 0.7), times, atol=1e-6)
    np.testing.assert_array_equal(change_times(times, np.array([0.0, 3.0, 0.0]), 0.0), times)
    # uneven own times (timestamps) keep their part; no change at all leaves them as they are
    own = np.array([0.0, 0.5, 3.0], np.float32)
    np.testing.assert_allclose(change_times(own, np.array([2.0, 0.0]), 0.5), [0, 0.25 * 3 / 3 + 1.5, 3], atol=1e-6)
    np.testing.assert_allclose(change_times(own, np.zeros(2), 0.5), own, atol=1e-6)
    # a cap: the middle interval (2.5 of 3) is bounded at twice its own third, the time above it goes to the others
    np.testing.assert_allclose(change_times(times, np.array([0.0, 3.0, 0.0]), 0.5, 2.0), [0, 0.5, 2.5, 3], atol=1e-6)
    np.testing.assert_allclose(change_times(times, np.array([0.0, 3.0, 0.0]), 0.9, 1.5), [0, 0.75, 2.25, 3], atol=1e-6)
    np.testing.assert_allclose(change_times(times, np.array([0.0, 3.0, 0.0]), 0.9, 1.0), times, atol=1e-6)
    # spread by the others' shares: a first jump (half the span) bounded at 2x its fifth, the rest keep their ratios
    cut = np.diff(change_times(np.arange(6.0, dtype=np.float32), np.array([20.0, 1.0, 3.0, 1.0, 0.0]), 0.5, 2.0))
    np.testing.assert_allclose(cut, [2.0, 0.72, 0.96, 0.72, 0.6], atol=1e-5)


def test_clock_maps_both_ways_and_is_absent_for_runs_on_their_own_times():
    c = Clock(real=np.array([0.0, 1.0, 2.0]), model=np.array([0.0, 1.5, 2.0]))
    np.testing.assert_allclose(c.to_model(np.array([0.5, 1.0, 1.5, 2.0])), [0.75, 1.5, 1.75, 2.0])
    np.testing.assert_allclose(c.to_real(c.to_model(np.linspace(0, 2, 9))), np.linspace(0, 2, 9), atol=1e-6)
    assert Clock.of_run({"exemplar_times": [0, 1]}) is None


def test_clock_leaves_times_outside_its_span_alone():
    """The warm-up's times (before t_S) are the same on both clocks; inside the span the knots apply."""
    c = Clock(real=np.array([0.0, 1.0, 2.0]), model=np.array([0.0, 1.5, 2.0]))
    np.testing.assert_allclose(c.to_real(np.array([-1.0, -0.25, 1.5, 2.0])), [-1.0, -0.25, 1.0, 2.0])
    np.testing.assert_allclose(c.to_model(np.array([-2.0, 0.5])), [-2.0, 0.75])


def test_retimed_gives_a_jump_in_appearance_its_share_of_the_time():
    """Five grey frames, then five white: all the change is in one interval, so with share 0.5 that interval
    takes half the span plus its ninth of the other half; capped at 3x, three ninths."""
    frames = np.concatenate([np.full((5, 16, 16, 3), 0.3), np.full((5, 16, 16, 3), 0.9)]).astype(np.float32)
    frames += np.random.default_rng(0).normal(0, 0.02, frames.shape).astype(np.float32)  # same texture, fresh noise
    ex = Exemplar(frames=frames, times=np.linspace(0, 5, 10, dtype=np.float32), source="test")
    d = frame_changes(random_multiscale(0), frames)
    assert d.shape == (9,) and d.argmax() == 4 and d[4] > 50 * np.delete(d, 4).max()
    r = retimed(ex, 0.5)
    assert r.times[0] == 0 and r.times[-1] == 5 and np.all(np.diff(r.times) > 0)
    assert r.times[5] - r.times[4] == pytest.approx(5 * (0.5 + 0.5 / 9), abs=0.02)
    np.testing.assert_array_equal(r.frames, ex.frames)
    capped = np.diff(retimed(ex, 0.5, cap=3.0).times)  # the jump at three times its ninth, the rest near even
    np.testing.assert_allclose(capped, np.where(np.arange(9) == 4, 3 * 5 / 9, 5 * (1 - 3 / 9) / 8), atol=1e-3)


def test_a_running_median_keeps_a_step_and_drops_a_flicker():
    """Retimed on the frames' running median over 3, a one-frame flash (frame 2, which the capture undoes) takes no
    share of the change, and the lasting jump (frames 4 -> 5) its share as without the flash; on the frames as
    captured the flash takes two intervals' worth."""
    frames = np.concatenate([np.full((5, 16, 16, 3), 0.3), np.full((5, 16, 16, 3), 0.9)]).astype(np.float32)
    frames += np.random.default_rng(0).normal(0, 0.02, frames.shape).astype(np.float32)
    frames[2] += 0.4
    ex = Exemplar(frames=frames, times=np.linspace(0, 5, 10, dtype=np.float32), source="test")
    med = running_median(frames, 3)
    np.testing.assert_array_equal(med[0], np.median(frames[[0, 0, 1]], axis=0))  # the ends repeat their frame
    assert med.dtype == frames.dtype and abs(float(med[2].mean()) - 0.3) < 0.02 and float(med[5].mean()) > 0.85
    steps = {w: np.diff(retimed(ex, 0.5, w).times) for w in (1, 3)}
    assert steps[1][1] > 2 * 5 * 0.5 / 9  # as captured, the flash is a change the clock gives time to
    assert steps[3][1] == pytest.approx(5 * 0.5 / 9, abs=0.02)  # on the median the flash is no change
    assert steps[3][4] == pytest.approx(5 * (0.5 + 0.5 / 9), abs=0.02)  # and the jump has all of it
    np.testing.assert_array_equal(running_median(frames, 1), frames)


def test_retime_needs_every_frame():
    with pytest.raises(ConfigError, match="^field 'retime' must be in \\[0, 1\\), got 1.0$"):
        tiny_rgb_config(retime=1.0).check()
    with pytest.raises(ConfigError, match="field 'retime' needs every frame"):
        tiny_rgb_config(retime=0.5, keyframes=4).check()
    with pytest.raises(ConfigError, match="^field 'retime_window' must be an odd number of frames, got 2$"):
        tiny_rgb_config(retime=0.5, retime_window=2).check()
    with pytest.raises(ConfigError, match="^field 'retime_window' is 3 but 'retime' is 0: the window is where"):
        tiny_rgb_config(retime=0.0, retime_window=3).check()


def test_a_retimed_run_samples_and_evaluates_in_the_exemplar_clock(trained_run, tmp_path):
    """The run keeps the frames' own times and its retimed ones; its sequences at the exemplar's frame times are
    sampled at the retimed times, and `ndae evaluate` pairs them with the frames they trained on."""
    _, gif = trained_run
    run = tmp_path / "run"
    train(gif, run, tiny_rgb_config(retime=0.5), progress=False)
    meta = json.loads((run / "config.json").read_text())
    own, model = np.array(meta["exemplar_clock"]), np.array(meta["exemplar_times"])
    np.testing.assert_allclose(own, np.linspace(0, 5, 12), atol=1e-6)  # the gif's frames, evenly spaced
    assert meta["retime"] == 0.5 and np.abs(model - own).max() > 0.05 and np.all(np.diff(model) > 0)
    loaded = load_run(run)
    np.testing.assert_allclose(sample_times(loaded, 16), model, atol=1e-5)  # the frames' times, in model time
    np.testing.assert_allclose(frame_times(loaded.config, 12), own, atol=1e-6)  # without the clock: uniform
    row = evaluate_runs([str(run)], str(gif), features="random")["rows"][0]
    frames = sample(loaded, 16, model, seed=0).images()
    truth = load_exemplar(gif, 16, 12, 0.0, 5.0).frames
    want = realism(random_multiscale(0), frames, truth)
    assert row["gram"] == pytest.approx(want["gram"], rel=1e-3)
    # paired in model time instead (each sampled frame against the frame whose retimed time it passed) would differ
    wrong = realism(random_multiscale(0), frames, truth[Exemplar(truth, model.astype(np.float32), "").index_at(own)])
    assert abs(wrong["gram"] - want["gram"]) > 10 * abs(row["gram"] - want["gram"]), (wrong["gram"], want["gram"])
    # what `ndae sample` records: the exemplar's clock as `times` (warm-up frames as they are), the run's as well
    assert main(["sample", str(run), "--out", str(tmp_path / "s"), "--size", "16", "--warmup"]) == 0
    info = json.loads((tmp_path / "s" / "sample.json").read_text())
    warm = int(round(1.0 / (5.0 / 11)))  # t_I = -1 at the frames' spacing
    assert len(info["times"]) == len(info["model_times"]) == 12 + warm
    np.testing.assert_allclose(info["times"][warm:], own, atol=1e-5)
    np.testing.assert_allclose(info["model_times"][warm:], model, atol=1e-5)
    assert info["times"][:warm] == info["model_times"][:warm] and info["times"][0] == pytest.approx(-1.0)
    # the RGB viewer's frames are listed on the exemplar's clock too
    assert main(["view", str(run), "--out", str(tmp_path / "v"), "--size", "16"]) == 0
    view = json.loads((tmp_path / "v" / "view.json").read_text())
    np.testing.assert_allclose([f["time"] for f in view["frames"]], own, atol=1e-5)


def test_the_rgb_quick_and_long_presets_retime_unless_the_frames_are_held_out():
    """RGB quick and long retime by half; key frames or ``until`` (which need the frames' own times) turn the preset's
    retiming off, and asking for it with them is refused."""
    from ndae.ode.config import configured

    assert configured("rgb", "quick").retime == 0.5 and configured("rgb", "long").retime == 0.5
    assert configured("rgb", "long", keyframes=9).retime == 0.0 and configured("svbrdf", "long").retime == 0.5
    assert configured("rgb", "quick", keyframes=5).retime == 0.0 and configured("rgb", "quick", until=0.6).retime == 0.0
    assert configured("rgb", "quick", retime=0.25).retime == 0.25 and configured("svbrdf", "quick").retime == 0.5
    assert configured("svbrdf", "quick", until=0.6).retime == 0.0 and configured("svbrdf", "direct").retime == 0.0
    assert configured("rgb", "paper").retime == 0.0 and configured("rgb", "direct").retime == 0.0
    with pytest.raises(ConfigError, match="field 'retime' needs every frame"):
        configured("rgb", "quick", keyframes=5, retime=0.5).check()


def test_the_retime_cap_goes_with_the_retiming():
    """The svBRDF quick and long presets bound their retiming at 4, no other preset does; ``--retime-cap`` sets a
    bound, key frames, ``until`` or ``--retime 0`` turn a cap off with the retiming, and a cap below 1 (no clock fits
    it) or one without retiming fails the config's check."""
    from ndae.ode.config import configured

    caps = {(k, p): configured(k, p).retime_cap for k in ("rgb", "svbrdf") for p in ("quick", "long", "direct")}
    assert caps.pop(("svbrdf", "quick")) == caps.pop(("svbrdf", "long")) == 4.0 and set(caps.values()) == {0.0}
    capped = configured("rgb", "quick", retime=0.5, retime_cap=4.0)
    assert (capped.retime, capped.retime_cap) == (0.5, 4.0)
    capped.check()
    assert (
        configured("svbrdf", "quick", retime=0.0).retime_cap,
        configured("svbrdf", "quick", keyframes=5).retime_cap,
    ) == (0.0, 0.0)
    for off in (configured("rgb", "quick", keyframes=5, retime_cap=None), configured("rgb", "quick", retime=0.0)):
        assert (off.retime, off.retime_cap) == (0.0, 0.0)
    for bad in (0.5, float("nan")):
        with pytest.raises(ConfigError, match="^field 'retime_cap' must be 0 .no bound., or at least 1"):
            configured("rgb", "quick", retime_cap=bad).check()
    with pytest.raises(ConfigError, match="^field 'retime_cap' must be 0 .no bound.*with retime 0.0"):
        configured("svbrdf", "direct", retime_cap=4.0).check()


def test_the_retime_window_is_the_presets_unless_asked_and_goes_with_the_retiming():
    """``--retime-window`` sets the window; key frames or ``until`` turn the retiming off and its window with it,
    and a window asked for beside them fails the config's check."""
    from ndae.ode.config import configured

    assert configured("rgb", "quick").retime_window == 1
    assert configured("rgb", "long", retime_window=5).retime_window == 5
    configured("rgb", "long", retime_window=3).check()
    held_out = configured("rgb", "quick", keyframes=5)
    assert (held_out.retime, held_out.retime_window) == (0.0, 1)
    held_out.check()
    with pytest.raises(ConfigError, match="^field 'retime_window' is 3 but 'retime' is 0"):
        configured("rgb", "quick", until=0.6, retime_window=3).check()


def test_train_passes_its_retime_window_and_cap_to_the_run(tmp_path, monkeypatch):
    import ndae.ode.train

    got, done = {}, {"iters_done": 0, "iters_total": 7500, "final_loss": None, "features": "exemplar-pca-v1"}
    monkeypatch.setattr(ndae.ode.train, "train", lambda ex, out, cfg, **kw: got.update(cfg=cfg) or done)
    assert main(["train", "x.gif", "--out", str(tmp_path / "r"), "--preset", "long", "--retime-window", "3"]) == 0
    assert (got["cfg"].preset, got["cfg"].retime, got["cfg"].retime_window) == ("long", 0.5, 3)
    args = ["train", "x.gif", "--out", str(tmp_path / "s"), "--retime-cap", "2.5"]
    assert main(args) == 0 and (got["cfg"].retime, got["cfg"].retime_cap) == (0.5, 2.5)


def test_a_retime_window_without_retiming_stops_train_in_one_line(trained_run, tmp_path, capsys):
    _, gif = trained_run
    out = tmp_path / "r"
    code = main(["train", str(gif), "--out", str(out), "--retime", "0", "--retime-window", "3", "--iters", "2"])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and err == [
        "ndae: error: field 'retime_window' is 3 but 'retime' is 0: the window is where the retiming measures change, "
        "so without retiming it would do nothing"
    ]
    assert not out.exists() or not any(out.iterdir())


@pytest.mark.parametrize(
    "option, value, message",
    [("--retime", v, f"must be a share in [0, 1), got {v}") for v in ("1", "-0.1", "nan")]
    + [("--retime-window", v, f"must be an odd number of frames (1, 3, 5, ...), got {v}") for v in ("2", "0", "-1")]
    + [("--retime-cap", v, f"must be 0 (no bound) or at least 1, got {v}") for v in ("0.5", "-1", "inf")],
)
def test_a_bad_retime_window_or_cap_is_a_one_line_usage_error(option, value, message, tmp_path, capsys):
    with pytest.raises(SystemExit) as e:
        main(["train", "x.gif", "--out", str(tmp_path / "r"), option, value])
    err = capsys.readouterr().err.strip().splitlines()
    assert e.value.code == 2 and len(err) == 1
    assert option in err[0] and message in err[0]
    assert not (tmp_path / "r").exists()
