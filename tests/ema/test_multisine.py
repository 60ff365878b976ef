"""The broadband survey: design inside the envelope, FRFs at the noise the theory gives."""

import math

import numpy as np
import pytest

from hydromodal.config import load_config
from hydromodal.ema.multisine import design_multisine, rig_limits, run_multisine
from hydromodal.plant.structure import Sensor, Structure, StructureMode
from hydromodal.rig.simulated import SimulatedRig
from hydromodal.runtime.controller import Controller


def test_design_stays_inside_the_envelope_with_a_low_crest_factor():
    cfg = load_config("450kg")
    d = design_multisine(cfg, 1.0, 10.0, 0.04, margin=0.7)
    x, v, a = rig_limits(cfg)
    assert d.peak_m <= 0.7 * x + 1e-12
    assert d.peak_velocity_m_s <= 0.7 * v + 1e-12
    assert d.peak_acceleration_m_s2 <= 0.7 * a + 1e-12
    # one of the three limits is reached (the scaling is not wasteful)
    assert max(d.peak_m / x, d.peak_velocity_m_s / v, d.peak_acceleration_m_s2 / a) == \
        pytest.approx(0.7)
    assert np.all(d.bins % 2 == 1)
    assert d.lines_hz[0] >= 1.0 and d.lines_hz[-1] <= 10.0
    assert np.allclose(np.diff(d.lines_hz), 0.04)
    assert d.crest_factor < 2.2
    assert np.max(np.abs(d.waveform)) == pytest.approx(1.0)


def _one_mode(noise=2e-5):
    return Structure("one", "X", (StructureMode("m", 3.0, 0.02, 20000.0,
                                                {"X": 1.0, "A": 1.0, "B": -0.5}),),
                     (Sensor("A", noise, 50.0), Sensor("B", noise, 50.0)))


def test_multisine_frf_matches_the_structure_within_its_noise():
    cfg = load_config("450kg")
    st = _one_mode()
    ctl = Controller(cfg, rig=SimulatedRig(cfg, structure=st))
    ctl.advance(0.05)
    ctl.start_motion()
    ctl.advance(0.1)
    d = design_multisine(cfg, 2.0, 4.0, 0.1)
    s = run_multisine(ctl, d, 2, min_average=4)
    assert ctl.tripped is None and not ctl.running
    truth = st.accelerance(s.freqs)
    z = np.abs(s.h - truth) / s.noise
    # |complex Gaussian| / sigma: median 0.83, 95th percentile 1.73
    assert 0.5 < np.median(z) < 1.3
    assert np.percentile(z, 95) < 3.0
    # the unexcited bins give the sensor noise: N_d * sqrt(2 / T) per period
    assert s.noise_floor == pytest.approx(2e-5 * math.sqrt(2 / d.period_s), rel=0.15)
    assert s.periods_averaged >= 4
