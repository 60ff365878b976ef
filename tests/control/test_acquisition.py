import math

import numpy as np
import pytest

from hydromodal.config import RigConfig
from hydromodal.control.acquisition import (
    clamp_conditioner,
    lowpass,
    position_to_volts,
    volts_to_position,
)
from hydromodal.control.params import controller_params, controller_state


def test_volts_and_metres_are_inverse_eq_2_10():
    cp = controller_params(RigConfig())
    for x in (-0.103, -0.01, 0.0, 0.05, 0.103):
        v = position_to_volts(x, cp.acq)
        assert volts_to_position(v, cp.acq) == pytest.approx(x, abs=1e-15)
    assert position_to_volts(0.103, cp.acq) == pytest.approx(5.0)
    assert position_to_volts(-0.103, cp.acq) == pytest.approx(-5.0)


def test_conditioner_clamp():
    cp = controller_params(RigConfig())
    assert clamp_conditioner(7.0, cp.acq) == 5.0
    assert clamp_conditioner(-9.0, cp.acq) == -5.0


@pytest.mark.parametrize("order", [1, 2])
def test_lowpass_dc_gain_and_minus_3db_at_cutoff(order):
    cfg = RigConfig()
    cfg.transducer.filter_order = order
    cp = controller_params(cfg)
    fs = cfg.controller.rate_hz
    for f, expect in ((1.0, 1.0), (100.0, 1 / math.sqrt(2))):
        cs = controller_state()
        t = np.arange(int(fs * 2)) / fs
        x = np.sin(2 * math.pi * f * t)
        y = np.array([lowpass(v, cs, cp, k == 0) for k, v in enumerate(x)])
        tail = y[len(y) // 2 :]
        assert np.max(np.abs(tail)) == pytest.approx(expect, rel=2e-3)


def test_lowpass_starts_at_rest_on_first_sample():
    cp = controller_params(RigConfig())
    cs = controller_state()
    assert lowpass(2.5, cs, cp, True) == pytest.approx(2.5)
    assert lowpass(2.5, cs, cp, False) == pytest.approx(2.5)
    assert cs.acq.lowpass[2] == pytest.approx(2.5)


@pytest.mark.parametrize("order, fc, fs", [(1, 100.0, 5000.0), (2, 100.0, 5000.0),
                                           (4, 25.0, 5000.0), (2, 400.0, 1000.0),
                                           (3, 60.0, 2000.0)])
def test_butterworth_sections_are_scipys(order, fc, fs):
    """The hand-written sections (no scipy.signal at start-up) have scipy's response."""
    from scipy import signal

    from hydromodal.control.acquisition import butterworth_sections

    ours = butterworth_sections(order, fc, fs)
    sos = np.array([[s[0], s[1], s[2], 1.0, s[3], s[4]] for s in ours])
    ref = signal.butter(order, fc, btype="low", fs=fs, output="sos")
    w = np.linspace(0, np.pi, 64)
    _, h_ours = signal.sosfreqz(sos, worN=w)
    _, h_ref = signal.sosfreqz(ref, worN=w)
    np.testing.assert_allclose(h_ours, h_ref, rtol=1e-9, atol=1e-12)
    for s in ours:  # each section at unity DC gain (starts at rest on the reading)
        assert (s[0] + s[1] + s[2]) / (1 + s[3] + s[4]) == pytest.approx(1.0, rel=1e-12)
