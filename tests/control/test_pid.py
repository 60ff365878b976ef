import math

import numpy as np
import pytest

from hydromodal.config import RigConfig
from hydromodal.control.params import controller_params
from hydromodal.control.pid import follow_gains, pid_update


def _cp(kp=2.0, ti=math.inf, td=0.0, on="error"):
    cfg = RigConfig()
    cfg.controller.kp, cfg.controller.ti_s, cfg.controller.td_s = kp, ti, td
    cfg.controller.derivative_on = on
    return controller_params(cfg)


def controller_state():
    from hydromodal.control.params import controller_state as fresh

    cs = fresh()
    cs.pid.ti = math.inf
    return cs


def _active(cp, cs):
    follow_gains(cs.pid, cp.pid, cp.dt, True)
    return cs


def test_proportional_only_is_kp_times_error():
    cp = _cp(kp=3.0)
    cs = _active(cp, controller_state())
    assert pid_update(cs.pid, cp.pid, cp.dt, 0.5, 0.0, True) == pytest.approx(1.5)
    assert pid_update(cs.pid, cp.pid, cp.dt, -0.25, 0.0, False) == pytest.approx(-0.75)


def test_integral_accumulates_kp_over_ti():
    cp = _cp(kp=2.0, ti=0.1)
    cs = _active(cp, controller_state())
    dt = cp.dt
    n = 1000
    for k in range(n):
        u = pid_update(cs.pid, cp.pid, cp.dt, 0.01, 0.0, k == 0)
    # u = Kp e + Kp/Ti * e * (n - 1) dt  (integral updated after the output)
    assert u == pytest.approx(2.0 * 0.01 * (1 + (n - 1) * dt / 0.1), rel=1e-9)


def test_filtered_derivative_of_a_ramp_converges_to_kp_td_slope():
    cp = _cp(kp=2.0, td=0.003)
    cs = _active(cp, controller_state())
    dt = cp.dt
    rate = 5.0  # V/s
    for k in range(2000):
        u = pid_update(cs.pid, cp.pid, cp.dt, rate * k * dt, 0.0, k == 0)
    e = rate * 1999 * dt
    assert u == pytest.approx(2.0 * (e + 0.003 * rate), rel=1e-6)


def test_derivative_on_measurement_has_no_kick_on_setpoint_step():
    cp = _cp(kp=1.0, td=0.01, on="measurement")
    cs = _active(cp, controller_state())
    pid_update(cs.pid, cp.pid, cp.dt, 0.0, 0.0, True)
    u = pid_update(cs.pid, cp.pid, cp.dt, 1.0, 0.0, False)  # reference stepped, measurement still
    assert u == pytest.approx(1.0)
    cp = _cp(kp=1.0, td=0.01, on="error")
    cs = _active(cp, controller_state())
    pid_update(cs.pid, cp.pid, cp.dt, 0.0, 0.0, True)
    assert pid_update(cs.pid, cp.pid, cp.dt, 1.0, 0.0, False) > 1.0 + 5.0


def test_output_clamped_to_ao_range_and_integral_does_not_wind_up():
    cp = _cp(kp=1.0, ti=0.01)
    cs = _active(cp, controller_state())
    for k in range(20000):  # 4 s of a large error
        u = pid_update(cs.pid, cp.pid, cp.dt, 50.0, 0.0, k == 0)
    assert u == cp.pid.u_max
    assert cs.pid.integral <= cp.pid.u_max
    # error reverses: the output leaves saturation within a few ticks, not seconds
    for _ in range(50):
        u = pid_update(cs.pid, cp.pid, cp.dt, -1.0, 0.0, False)
    assert u < cp.pid.u_max


def test_first_tick_has_no_derivative_kick():
    cp = _cp(kp=1.0, td=0.01)
    cs = _active(cp, controller_state())
    assert pid_update(cs.pid, cp.pid, cp.dt, 0.3, 0.0, True) == pytest.approx(0.3)
    assert np.isfinite(cs.pid.d)


def test_gain_change_is_bumpless():
    cfg = RigConfig()
    cfg.controller.kp = 2.0
    cfg.generator.gain_transition_s = 0.05
    cp = controller_params(cfg, runtime=True)
    cs = _active(cp, controller_state())
    u0 = pid_update(cs.pid, cp.pid, cp.dt, 0.5, 0.0, True)
    cp.pid.kp = 8.0
    us = []
    for _ in range(5000):
        follow_gains(cs.pid, cp.pid, cp.dt, False)
        us.append(pid_update(cs.pid, cp.pid, cp.dt, 0.5, 0.0, False))
    steps = np.diff(np.concatenate([[u0], us]))
    assert np.max(np.abs(steps)) < 0.05 * (4.0 - 1.0)  # no jump: at most 5 % per tick
    assert us[-1] == pytest.approx(4.0, rel=1e-6)


def test_integral_bleeds_out_when_ti_set_to_inf():
    cfg = RigConfig()
    cfg.controller.ti_s = 0.1
    cp = controller_params(cfg, runtime=True)
    cs = _active(cp, controller_state())
    for k in range(500):
        pid_update(cs.pid, cp.pid, cp.dt, 0.1, 0.0, k == 0)
    assert cs.pid.integral > 0
    cp.pid.ti = math.inf
    for _ in range(5000):
        follow_gains(cs.pid, cp.pid, cp.dt, False)
        pid_update(cs.pid, cp.pid, cp.dt, 0.0, 0.0, False)
    assert math.isinf(cs.pid.ti)
    assert abs(cs.pid.integral) < 1e-6
