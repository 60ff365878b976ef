"""Issue 11, real-rig conditions: LVDT noise cannot trip the acceleration supervision,
steps are shaped to the limits."""

import math

import numpy as np
import pytest

from hydromodal.config import RigConfig, config_from_dict
from hydromodal.control.params import Signal
from hydromodal.rig.base import RECORD_FIELDS
from hydromodal.runtime.controller import Controller
from hydromodal.runtime.plan import parse_plan
from hydromodal.runtime.sequencer import Sequencer

F = {name: k for k, name in enumerate(RECORD_FIELDS)}


def _noisy(noise_v):
    return config_from_dict({"simulated_rig": {"lvdt_noise_v": noise_v}})


def test_five_mv_of_lvdt_noise_cannot_trip_the_acceleration_estimate():
    """Held at rest in CONTROL for 20 s with 5 mV rms (0.1 % of span): the estimate's
    noise stays far below the 6.25 m/s^2 trip (it used to trip 0.28 s after start)."""
    cfg = _noisy(5e-3)
    ctl = Controller(cfg)
    ctl.advance(0.1)
    ctl.start_motion()
    est = []
    for _ in range(2000):
        ctl.advance(0.01)
        est.append(ctl.cs.safety.acc_est)
    assert ctl.tripped is None
    est = np.asarray(est[10:])
    trip = cfg.safety.acceleration_trip_factor * cfg.limits.max_acceleration_m_s2
    assert np.std(est) < 0.4 and np.max(np.abs(est)) < 0.3 * trip


@pytest.mark.parametrize("f, a_mm", [(2.0, 31.66), (10.0, 1.27)])
def test_noisy_plan_rows_at_the_acceleration_limit_run_without_trip(f, a_mm):
    cfg = _noisy(5e-3)
    ctl = Controller(cfg)
    ctl.advance(0.1)
    ctl.start_motion()
    ctl.advance(0.3)
    res = Sequencer(ctl).run(parse_plan(f"{f} {a_mm}\n", cfg))
    assert ctl.tripped is None and res[0].status == "ok"
    # noise-limited: the dwell's harmonic fit of 0.1 mm rms noise (see docs/safety.md)
    assert abs(res[0].main_harmonic_error_pct) < 0.5


def test_the_estimate_still_sees_real_acceleration():
    """A 2 Hz sine at 8 m/s^2 (raised limit 6.4, trip 8.0 ... ) trips; the filter's
    bandwidth passes the test band."""
    cfg = RigConfig()
    ctl = Controller(cfg)
    ctl.advance(0.1)
    ctl.start_motion()
    ctl.advance(0.2)
    ctl.set_signal(Signal("sine", 0.0075, 5.0))  # w^2 A = 7.40 m/s^2 > 6.25 trip
    ctl.start_signal()
    ctl.advance(3.0)
    assert ctl.tripped == "acceleration"
    ev = [e for e in ctl.events if e.trip][0]
    assert 6.25 <= ev.value1 < 7.5


def test_a_step_is_shaped_to_the_acceleration_limit_and_back():
    cfg = RigConfig()
    blocks = []
    ctl = Controller(cfg, on_block=blocks.append)
    ctl.advance(0.1)
    ctl.start_motion()
    ctl.advance(0.3)
    ctl.set_signal(Signal("step", 0.005))
    ctl.start_signal()
    ctl.advance(1.0)
    assert ctl.cs.ref == pytest.approx(0.005)
    ctl.stop_signal()  # back to the offset, shaped too
    ctl.advance(1.0)
    assert ctl.tripped is None and not ctl.running
    d = np.concatenate(blocks, axis=1)
    ref = d[F["reference"]]
    acc_ref = np.diff(ref, 2) * cfg.controller.rate_hz ** 2
    assert np.max(np.abs(acc_ref)) <= cfg.limits.max_acceleration_m_s2 * 1.01
    assert np.max(np.abs(d[F["acceleration"]])) < 1.25 * cfg.limits.max_acceleration_m_s2
    rise = math.sqrt(10 / math.sqrt(3) * 0.005 / cfg.limits.max_acceleration_m_s2)
    assert 0.07 < rise < 0.08 and abs(ref[-1]) < 1e-9


def test_noise_settings_reach_0_05_pct_at_5_mv():
    """docs/safety.md: longer compensator windows and dwells for a noisy LVDT."""
    cfg = config_from_dict({"simulated_rig": {"lvdt_noise_v": 5e-3},
                            "compensator": {"cycles_per_update": 20, "steady_tolerance": 0.05},
                            "sequencer": {"dwell_min_s": 20.0, "compensate_timeout_s": 300.0}})
    ctl = Controller(cfg)
    ctl.advance(0.1)
    ctl.start_motion()
    ctl.advance(0.3)
    res = Sequencer(ctl).run(parse_plan("2 31.66\n10 1.27\n", cfg))
    assert ctl.tripped is None
    for r in res:
        assert r.status == "ok" and abs(r.main_harmonic_error_pct) <= 0.05, r
        assert abs(r.true_main_harmonic_error_pct) <= 0.1, r
