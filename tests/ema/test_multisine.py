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


class _FakeController:
    """What :func:`run_multisine` uses of a Controller, with blocks of white noise plus
    the played waveform (no simulation: the survey's own memory is what is measured)."""

    def __init__(self, cfg, n_sensors: int, seed: int = 0) -> None:
        from hydromodal.rig.base import N_RECORD

        self.cfg, self.ns, self.rows = cfg, n_sensors, N_RECORD + 1 + n_sensors
        self.block_ticks, self.dt = 50, 1.0 / cfg.controller.rate_hz
        self.time_s, self.tripped, self.running = 0.0, None, False
        self.rng = np.random.default_rng(seed)
        self._capture, self.wave, self.k = None, None, 0

    def set_signal(self, sig):
        self.wave = np.asarray(sig.waveform)

    def start_signal(self):
        self.running = True

    def stop_signal(self):
        self.running = False

    def run_until(self, predicate, timeout_s):
        return predicate(self)

    def start_capture(self):
        self._capture = []

    def stop_capture(self):
        blocks, self._capture = self._capture, None
        return np.concatenate(blocks, axis=1)

    def advance(self, seconds):
        from hydromodal.rig.base import N_RECORD

        for _ in range(max(1, math.ceil(seconds / (self.block_ticks * self.dt) - 1e-9))):
            n = self.block_ticks
            idx = (self.k + np.arange(n)) % self.wave.size
            blk = self.rng.standard_normal((self.rows, n)) * 1e-3
            blk[N_RECORD] += 1e3 * self.wave[idx]
            blk[N_RECORD + 1:] += self.wave[idx][None, :]
            self.k += n
            self.time_s += n * self.dt
            if self._capture is not None:
                self._capture.append(blk)


def test_multisine_survey_memory_is_one_float32_period_issue_24():
    """Issue 24 (Low): 500 sensors took 12.3 GB.  The survey kept every period's whole
    spectrum of every channel (complex, M/2 + 1 bins) and copied float64 periods of every
    record row; now it holds one float32 period of force and accelerations and keeps
    only the FRF's bins.  100 sensors, 4 s periods at 5 kHz (0.5 Hz lines): the traced
    peak stays within twice the period buffer plus 16 MB (25 MB; it was 120 MB)."""
    import tracemalloc

    from hydromodal.ema.multisine import period_buffer_bytes

    cfg = load_config("450kg")
    design = design_multisine(cfg, 1.0, 10.0, 0.5)
    ns = 100
    ctl = _FakeController(cfg, ns)
    tracemalloc.start()
    try:
        ms = run_multisine(ctl, design, ns, min_average=3, max_periods=5)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    buf = period_buffer_bytes(design, ns)
    assert buf == 4 * 101 * design.samples
    assert peak <= 2 * buf + 16e6, f"peak {peak / 1e6:.1f} MB, period buffer {buf / 1e6:.1f} MB"
    # and the FRF is what was played: force 1e3 x waveform, responses 1 x waveform
    assert ms.periods_averaged >= 3
    np.testing.assert_allclose(ms.h, 1e-3, rtol=1e-2)
