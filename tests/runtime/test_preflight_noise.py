"""Issue 24, item 13: the pre-flight judges the acceleration the supervision acts on."""

import math

import numpy as np
import pytest

from hydromodal.config import RigConfig, config_from_dict
from hydromodal.runtime.preflight import mode_prediction, supervised_acceleration


def test_the_supervised_estimate_of_a_sine_is_its_acceleration():
    cfg = RigConfig()
    fs = cfg.controller.rate_hz
    t = np.arange(int(4 * fs)) / fs
    f, a = 9.5, 1.4e-3
    est = supervised_acceleration(cfg, a * np.sin(2 * math.pi * f * t))
    peak = np.max(np.abs(est[est.size // 2:]))
    # the 25 Hz Butterworth passes 9.5 Hz at 0.9998; the second difference over 5 ms
    # reads (sin(w h / 2) / (w h / 2))^2 of w^2 A
    wh = 2 * math.pi * f * cfg.safety.acceleration_lag_s
    expect = (2 * math.pi * f) ** 2 * a * (math.sin(wh / 2) / (wh / 2)) ** 2
    assert peak == pytest.approx(expect, rel=0.005)


def test_a_noisy_lvdt_no_longer_predicts_a_trip_the_plan_never_meets():
    """Table 2.3's 9.5 Hz, 1.4 mm row at 5 mV rms: the true piston acceleration jitters
    to ~9.5 m/s^2 (the old prediction), the supervised estimate stays near w^2 A."""
    cfg = config_from_dict({"simulated_rig": {"lvdt_noise_v": 0.005}})
    c = cfg.controller
    p = mode_prediction(cfg, 9.5, 1.4e-3, c.kp, c.ti_s, c.td_s)
    trip = cfg.safety.acceleration_trip_factor * cfg.limits.max_acceleration_m_s2
    sine = (2 * math.pi * 9.5) ** 2 * 1.4e-3  # 4.99 m/s^2
    assert sine < p.acceleration_m_s2 < 1.15 * sine < trip
