import math

import numpy as np
import pytest

from hydromodal.analysis.step import step_metrics
from hydromodal.errors import InputError


def test_first_order_response():
    tau, a = 0.05, 0.01
    t = np.linspace(0, 1.0, 200001)
    y = a * (1 - np.exp(-t / tau))
    m = step_metrics(t, y, a)
    assert m.rise_time_s == pytest.approx(tau * math.log(9), rel=1e-4)
    assert m.settling_time_s == pytest.approx(tau * math.log(50), rel=1e-3)
    assert m.overshoot_pct == pytest.approx(0.0, abs=1e-5)
    assert math.isnan(m.decay_ratio)
    assert m.steady_state_error_pct == pytest.approx(0.0, abs=1e-6)
    assert m.response_speed_m_s == pytest.approx(0.8 * a / (tau * math.log(9)), rel=1e-4)


def test_second_order_overshoot_and_decay_ratio():
    zeta, wn, a = 0.3, 40.0, 0.005
    t = np.linspace(0, 2.0, 400001)
    wd = wn * math.sqrt(1 - zeta**2)
    phi = math.acos(zeta)
    y = a * (1 - np.exp(-zeta * wn * t) * np.sin(wd * t + phi) / math.sqrt(1 - zeta**2))
    m = step_metrics(t, y, a)
    os_expect = math.exp(-zeta * math.pi / math.sqrt(1 - zeta**2)) * 100
    assert m.overshoot_pct == pytest.approx(os_expect, rel=1e-4)
    decay_expect = math.exp(-2 * zeta * math.pi / math.sqrt(1 - zeta**2))
    assert m.decay_ratio == pytest.approx(decay_expect, rel=1e-3)


def test_steady_state_error_and_negative_step_and_start_time():
    t = np.linspace(0, 1, 10001)
    y = np.where(t >= 0.2, -0.0099 * (1 - np.exp(-(t - 0.2) / 0.02)), 0.0) + 0.003
    m = step_metrics(t, y, -0.01, start_s=0.2)
    assert m.steady_state_error_pct == pytest.approx(1.0, rel=1e-3)
    assert m.final_value_m == pytest.approx(0.003 - 0.0099, rel=1e-4)
    assert m.rise_time_s == pytest.approx(0.02 * math.log(9), rel=1e-3)


def test_not_settled_is_nan_and_json_null():
    t = np.linspace(0, 1, 1001)
    y = 0.01 * (1 + 0.1 * np.sin(50 * t))
    m = step_metrics(t, y, 0.01)
    assert math.isnan(m.settling_time_s)
    assert m.to_json()["settling_time_s"] is None


def test_bad_input():
    with pytest.raises(InputError):
        step_metrics(np.arange(5.0), np.arange(5.0), 1.0)
    with pytest.raises(InputError):
        step_metrics(np.arange(50.0), np.arange(50.0), 0.0)
