"""The tuned dwells: settled value from a few windows, phase-resonance check (issue 19)."""

import math

import numpy as np
import pytest

from hydromodal.analysis.modal import identify
from hydromodal.ema.run import (
    PHASE_TOLERANCE_DEG,
    dwell_check,
    dwell_windows,
    neighbour_settle,
    settled_phasor,
)
from hydromodal.plant.structure import Sensor, Structure, StructureMode
from hydromodal.rig.base import N_RECORD, RECORD_FIELDS, Block

FS = 1000.0


def test_settled_phasor_removes_two_decaying_transients_and_one_by_aitken():
    rng = np.random.default_rng(0)
    c = rng.standard_normal(4) + 1j * rng.standard_normal(4)
    a, b = (rng.standard_normal(4) + 1j * rng.standard_normal(4) for _ in range(2))
    q1, q2 = 0.7 * np.exp(0.2j), 0.3 * np.exp(-1.1j)
    noise = np.full(4, 1e-9)
    wins = [c + a * q1**n + b * q2**n for n in range(5)]
    got, sig, q = settled_phasor(wins, noise)
    assert got == pytest.approx(c, abs=1e-9)
    assert q == pytest.approx(q1, abs=1e-9)  # the slowest ratio
    assert sig[0] > noise[0]  # the extrapolation's gain is in the sigma
    got, _, q = settled_phasor([c + a * q1**n for n in range(3)], noise)
    assert got == pytest.approx(c, abs=1e-9) and q == pytest.approx(q1, abs=1e-9)
    # settled already: the last window stands
    got, sig, q = settled_phasor([c] * 5, noise)
    assert got == pytest.approx(c) and q == 0 and sig == pytest.approx(noise)


def _pair() -> Structure:
    """A lightly damped pair 4 % apart, as on the cable-stayed bridge of issue 19."""
    return Structure("pair", "X", (
        StructureMode("a", 1.00, 0.003, 1e6, {"X": 0.8, "A": 1.0, "B": 0.4}),
        StructureMode("b", 1.04, 0.003, 1e6, {"X": 0.6, "A": -0.5, "B": 1.0})),
        (Sensor("A", 1e-5, 20.0), Sensor("B", 1e-5, 20.0)))


def _fit(st):
    f = np.sort(np.concatenate([np.arange(0.5, 2.0, 0.01), np.linspace(0.98, 1.06, 81)]))
    h = st.accelerance(f)
    return identify(f, h, noise=1e-6 * np.abs(h).max() * np.ones(h.shape), f_lo=0.5,
                    f_hi=2.0, sensor_names=st.sensor_names)


def _steady_capture(st, f, seconds=40.0):
    """A settled sine dwell at ``f``: force 1 kN, accelerations from the true FRF."""
    t = np.arange(int(seconds * FS)) / FS
    h = st.accelerance(np.array([f]))[:, 0]
    data = np.zeros((N_RECORD + 1 + h.size, t.size))
    data[N_RECORD] = 1000.0 * np.cos(2 * math.pi * f * t)
    for k, v in enumerate(h):
        data[N_RECORD + 1 + k] = np.real(1000.0 * v * np.exp(2j * math.pi * f * t))
    return Block(data, RECORD_FIELDS + ("force",) + tuple(f"acc_{n}" for n in st.sensor_names))


def test_dwell_on_the_mode_passes_and_confirms_the_frequency():
    st = _pair()
    fit = _fit(st)
    m = fit.modes[0]
    d = dwell_check(_steady_capture(st, m.frequency_hz), 2, FS, m.frequency_hz, fit, m, 4)
    # the neighbour 4 % away shifts the phase at the reference sensor; removed, -90
    assert d["mode_phase_deg"] == pytest.approx(-90.0, abs=0.05)
    assert d["status"] in ("ok", "off-resonance")
    assert d["refined_frequency_hz"] == pytest.approx(m.frequency_hz, rel=1e-5)


@pytest.mark.parametrize("offset", [0.03, -0.05, 0.08])
def test_dwell_off_the_mode_is_flagged_and_publishes_no_refined_frequency(offset):
    """Issue 19: phases of +6, -5 and -56 degrees against -90 all ended "ok" and the
    refined frequency was then 3-8 % off the mode.  A dwell 3-8 % off a 0.3 %-damped mode
    reads a phase far from -90 degrees (even with the neighbour removed): flagged, with
    the reason, and no refined frequency."""
    st = _pair()
    fit = _fit(st)
    m = fit.modes[0]
    f = m.frequency_hz * (1 + offset)
    d = dwell_check(_steady_capture(st, f), 2, FS, f, fit, m, 4)
    assert abs(d["phase_deg"] + 90.0) > PHASE_TOLERANCE_DEG
    assert d["status"] == "phase-mismatch"
    assert "from -90°" in d["reason"] and "tolerance" in d["reason"]
    assert d["refined_frequency_hz"] is None and "not published" in d["refined_note"]


def test_dwell_length_and_settle_from_the_identified_poles():
    st = _pair()
    fit = _fit(st)
    m = fit.modes[0]
    tau = 1.0 / (2 * math.pi * m.frequency_hz * m.damping_ratio)
    cyc = dwell_windows(m, m.frequency_hz)
    assert cyc == math.ceil(0.25 * tau * m.frequency_hz)  # a quarter of tau a window
    # a noisier survey asks for longer windows
    assert dwell_windows(m, m.frequency_hz, noise_s=50 * tau) > cyc
    # the neighbour's transient is waited for (its tau times the log of its share)
    t = neighbour_settle(fit, m, m.frequency_hz)
    assert 0.0 < t < 8.0 * tau


def test_residual_pseudo_poles_do_not_ring_before_a_dwell():
    """Out-of-band poles that stand for residual terms are not waited for; a mode just
    outside the range is (model-notes §43: a 0.3 Hz pseudo-pole asked for an hour)."""
    import dataclasses

    st = _pair()
    fit = _fit(st)
    m = fit.modes[0]
    t0 = neighbour_settle(fit, m, m.frequency_hz)
    # a lightly damped pole at 0.3 Hz (outside 0.5-2 Hz) with a large residue
    lam = 2 * math.pi * 0.3 * (-0.008 + 1j * math.sqrt(1 - 0.008**2))
    big = 1e3 * np.abs(fit.coef).max()
    coef = np.hstack([fit.coef[:, :-2], np.full((fit.coef.shape[0], 2), big),
                      fit.coef[:, -2:]])
    extra = dataclasses.replace(fit, poles=np.append(fit.poles, lam), coef=coef,
                                residual_poles=[])
    # (its response at the dwell adds to the total, so the neighbour's share is smaller)
    assert neighbour_settle(extra, m, m.frequency_hz) <= t0 + 1e-9
    # the same pole taken for a mode just outside the range rings, and is waited for
    outside = dataclasses.replace(extra, residual_poles=[
        {"frequency_hz": abs(lam) / (2 * math.pi), "damping_ratio": 0.008,
         "mode_like": True}])
    assert neighbour_settle(outside, m, m.frequency_hz) > t0 + 20.0
