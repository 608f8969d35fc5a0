"""metrics.figures on closed-form cases: the exemplar itself passes every figure; the exemplar shuffled in time,
frame 0 repeated and a noisy copy fail the figures they should."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import RUSTING_STEEL

from ndae.metrics.figures import (
    change,
    colour_path,
    colour_stats,
    figures,
    gradient_energy,
    patch_score,
    structure,
    time_order,
)


@pytest.fixture(scope="module")
def steel() -> np.ndarray:
    from ndae.ode.exemplar import load_exemplar

    return load_exemplar(RUSTING_STEEL, 64, 99, 0.0, 1.0).frames.astype(np.float64)


def test_colour_stats_and_gradient_energy_closed_forms():
    grey = np.full((8, 8, 3), 0.3)
    s = colour_stats(grey)
    assert s.shape == (3 + 3 + 3 * 8,)
    np.testing.assert_allclose(s[:3], 0.3)
    np.testing.assert_allclose(s[3:6], 0.0, atol=1e-12)
    assert s[6:14].tolist() == [0, 0, 1, 0, 0, 0, 0, 0]  # 0.3 falls in the third of eight bins
    assert gradient_energy(grey) == 0.0
    stripes = np.zeros((8, 8, 3))
    stripes[:, ::2] = 1.0  # luminance alternates 0, 1 along x: every circular forward difference has magnitude 1
    assert gradient_energy(stripes) == pytest.approx(1.0)


def test_the_exemplar_itself_passes_every_figure(steel):
    f = figures(steel, steel)
    assert f.time_order == 1.0 and f.structure == 1.0
    assert f.first_patch == pytest.approx(0.0, abs=1e-9) and f.first_gradient_ratio == pytest.approx(1.0)
    assert f.first_frame_passes and f.change == pytest.approx(1.0) and f.colour_path == pytest.approx(0.0)


def test_time_shuffled_exemplar_fails_order_and_path(steel):
    shuffled = steel[np.random.default_rng(0).permutation(len(steel))]
    f = figures(shuffled, steel)
    assert 0.35 < f.time_order < 0.7  # chance, not order
    assert f.structure < 0.8  # clean-steel frames paired with rust frames and the other way round
    assert f.colour_path > 0.7  # about as far from the exemplar's colour path as standing still


def test_static_sequence_fails_change_and_path(steel):
    static = np.repeat(steel[:1], len(steel), axis=0)
    assert time_order(static, steel) == pytest.approx(0.5)  # right early, wrong late
    assert change(static, steel) == 0.0
    assert colour_path(static, steel) == pytest.approx(1.0)
    assert structure(static, steel) < 0.3  # clean steel does not look like late rust


def test_per_pixel_noise_fails_the_first_frame(steel):
    noisy = np.clip(steel + np.random.default_rng(1).normal(0, 0.1, steel.shape), 0, 1)
    f = figures(noisy, steel)
    assert not f.first_frame_passes and f.first_gradient_ratio > 2 and f.first_patch > 0.5
    assert f.structure < 0.5 and f.time_order > 0.9  # the colours still go the right way


def test_patch_score_scale(steel):
    frame = steel[60]
    shuffled = np.random.default_rng(0).permutation(frame.reshape(-1, 3)).reshape(frame.shape)
    assert patch_score(frame, frame) == pytest.approx(0.0, abs=1e-9)
    assert patch_score(shuffled, frame) == pytest.approx(1.0, abs=0.15)  # another shuffle of the same pixels
    flat = np.full((16, 16, 3), 0.5)
    assert patch_score(flat, flat) == pytest.approx(0.0, abs=1e-9)  # the minimum span keeps flat frames finite
    with pytest.raises(ValueError, match="at least 10 pixels"):
        patch_score(flat[:8, :8], flat[:8, :8])


def test_figures_reject_mismatched_sizes(steel):
    with pytest.raises(ValueError, match="shape"):
        figures(steel[:, :32, :32], steel)
