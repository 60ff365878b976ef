import math

import numpy as np
import pytest

from hydromodal.analysis.harmonics import harmonic_errors, harmonics, whole_periods_window
from hydromodal.errors import InputError


def test_exact_on_non_integer_samples_per_period():
    fs, f0 = 5000.0, 3.5  # 1428.57 samples per period
    t = np.arange(int(fs * 3.3)) / fs
    x = 0.4 + 2.0 * np.sin(2 * math.pi * f0 * t + 0.3) + 0.06 * np.sin(2 * math.pi * 2 * f0 * t)
    x += 0.02 * np.cos(2 * math.pi * 3 * f0 * t)
    h = harmonics(x, fs, f0)
    assert h.static == pytest.approx(0.4, abs=1e-9)
    assert h.fundamental == pytest.approx(2.0, rel=1e-9)
    assert h.phases_rad[0] == pytest.approx(0.3, abs=1e-9)
    assert h.amplitudes[1] == pytest.approx(0.06, rel=1e-7)
    assert h.amplitudes[2] == pytest.approx(0.02, rel=1e-7)
    sig = h.significant(0.02)
    assert [s["order"] for s in sig] == [1, 2]  # 3 % kept, 1 % dropped
    assert h.thd_pct == pytest.approx(math.hypot(0.06, 0.02) / 2 * 100, rel=1e-6)
    assert h.periods == 11


def test_errors_eq_2_21_and_2_22():
    fs, f0 = 5000.0, 2.0
    t = np.arange(int(fs * 5)) / fs
    ref = 0.001 + 0.03 * np.sin(2 * math.pi * f0 * t)
    res = 0.0009 + 0.0297 * np.sin(2 * math.pi * f0 * t - 0.2)
    e = harmonic_errors(ref, res, fs, f0)
    assert e.main_harmonic_error_pct == pytest.approx(1.0, rel=1e-8)
    assert e.static_error_pct == pytest.approx(0.0001 / 0.03 * 100, rel=1e-8)
    assert e.phase_lag_deg == pytest.approx(math.degrees(0.2), rel=1e-8)


def test_window_needs_a_whole_period():
    with pytest.raises(InputError):
        whole_periods_window(100, 5000.0, 2.0)
    w = whole_periods_window(10000, 5000.0, 3.0)
    assert (w.stop - w.start) == round(6 * 5000 / 3)


@pytest.mark.parametrize("fs, f0, m", [(5000, 2.0, 60_000), (5000, 3.5, 60_000),
                                       (5000, 7.3, 9_000), (1000, 0.37, 9_000),
                                       (5000, 2.0, 2_600)])
def test_fast_normal_equations_equal_lstsq_on_the_full_regressor_matrix(fs, f0, m):
    """Folding (a whole number of samples per period) and the closed-form Gram matrix
    (otherwise) give what an SVD least-squares fit on the explicit regressors gives."""
    rng = np.random.default_rng(7)
    t = np.arange(m) / fs
    x = (0.3 + 1.2 * np.sin(2 * np.pi * f0 * t + 0.4) + 0.05 * np.cos(6 * np.pi * f0 * t)
         + 0.01 * rng.standard_normal(m))
    h = harmonics(x, fs, f0)
    win = whole_periods_window(m, fs, f0)
    tt = (win.start + np.arange(win.stop - win.start)) / fs
    cols = [np.ones_like(tt)]
    for n in range(1, h.amplitudes.size + 1):
        cols += [np.sin(2 * np.pi * n * f0 * tt), np.cos(2 * np.pi * n * f0 * tt)]
    ref = np.linalg.lstsq(np.column_stack(cols), x[win], rcond=None)[0]
    assert h.static == pytest.approx(ref[0], abs=1e-12)
    np.testing.assert_allclose(h.amplitudes, np.hypot(ref[1::2], ref[2::2]), atol=1e-12)
    np.testing.assert_allclose(h.phases_rad[:3], np.arctan2(ref[2::2], ref[1::2])[:3],
                               atol=1e-9)
