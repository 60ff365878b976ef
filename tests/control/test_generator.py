import math

import numpy as np
import pytest

from hydromodal.config import RigConfig
from hydromodal.control import layout as L
from hydromodal.control.generator import reference
from hydromodal.control.params import Signal, controller_params, controller_state
from hydromodal.errors import InputError


def _run(cp, n, cs=None):
    cs = controller_state() if cs is None else cs
    out = []
    for _ in range(n):
        out.append(reference(cs, cp))
        cs[L.S_T] += cp[L.C_DT]
    return np.array(out), cs


def test_sine_amplitude_offset_frequency():
    cfg = RigConfig()
    cp = controller_params(cfg, Signal("sine", 0.01, 2.0, offset_m=0.002))
    r, _ = _run(cp, 5000)
    t = np.arange(5000) / 5000.0
    np.testing.assert_allclose(r, 0.002 + 0.01 * np.sin(2 * math.pi * 2 * t), atol=1e-12)


def test_frequency_change_keeps_phase_continuous():
    cfg = RigConfig()
    cp = controller_params(cfg, Signal("sine", 0.01, 2.0))
    r1, cs = _run(cp, 1234)
    cp[L.C_GEN_FREQ] = 5.0
    r2, _ = _run(cp, 10, cs)
    jump = abs(r2[0] - r1[-1])
    assert jump < 0.01 * 2 * math.pi * 5.0 / 5000 * 1.01  # at most one tick of slope


def test_step_at_its_start_time():
    cp = controller_params(RigConfig(), Signal("step", 0.005, start_s=0.01))
    r, _ = _run(cp, 100)
    assert np.all(r[:50] == 0.0)
    assert np.all(r[50:] == 0.005)


@pytest.mark.parametrize(
    "sig",
    [
        Signal("sine", 0.1, 1.0, offset_m=0.01),  # 110 mm > 103 mm
        Signal("step", 0.2),
        Signal("sine", 0.0, 1.0),
        Signal("sine", 0.01, 0.0),
        Signal("sine", 0.01, float("nan")),
        Signal("ramp", 0.01),
    ],
)
def test_signals_beyond_limits_refused(sig):
    with pytest.raises(InputError):
        sig.validate(RigConfig())
