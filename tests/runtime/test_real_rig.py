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


def _noisy(noise_v, **sequencer):
    return config_from_dict({"simulated_rig": {"lvdt_noise_v": noise_v},
                             **({"sequencer": sequencer} if sequencer else {})})


def test_five_mv_of_lvdt_noise_cannot_trip_the_acceleration_estimate():
    """Held at rest in CONTROL for 20 s with 5 mV rms (0.1 % of span): the estimate's
    noise stays far below the 6.25 m/s^2 trip (it used to trip 0.28 s after start)."""
    cfg = _noisy(5e-3)
    ctl = Controller.on_twin(cfg)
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
    ctl = Controller.on_twin(cfg)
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
    ctl = Controller.on_twin(cfg)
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
    ctl = Controller.on_twin(cfg, on_block=blocks.append)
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


def _noisy_plan(noise_v, plan_text, **sequencer):
    cfg = _noisy(noise_v, **sequencer)
    ctl = Controller.on_twin(cfg)
    ctl.advance(0.1)
    ctl.start_motion()
    ctl.advance(0.3)
    seq = Sequencer(ctl)
    res = seq.run(parse_plan(plan_text, cfg))
    assert ctl.tripped is None
    return seq, res


@pytest.mark.parametrize("noise_v, tol_pct", [(5e-3, 0.05), (1e-3, 0.05), (1e-3, 0.01)])
def test_the_averaging_follows_the_operators_tolerance_under_the_measured_noise(noise_v,
                                                                               tol_pct):
    """Issues 11 and 24: the sequencer measures the noise at rest and chooses the
    compensator's and the dwell's averaging from it for `sequencer.tolerance_pct` (default
    0.05 % at 3 sigma; 0.01 % asked for explicitly), Table 2.3's two extreme rows; each mode
    reports the sigma it achieved, which the tolerance bounds."""
    extra = {} if tol_pct == 0.05 else {"tolerance_pct": tol_pct}
    seq, res = _noisy_plan(noise_v, "2 31.66\n10 1.27\n", **extra)
    assert seq.noise_m == pytest.approx(noise_v / RigConfig().kw_v_m, rel=0.1)
    for r in res:
        assert r.status == "ok", r
        assert abs(r.main_harmonic_error_pct) <= tol_pct, r
        assert abs(r.true_main_harmonic_error_pct) <= tol_pct, r
        assert 0 < r.sigma_pct <= tol_pct / 3 * 1.02, r
    # the small 10 Hz row needs much more averaging than the large 2 Hz one
    assert res[1].dwell_cycles > 10 * res[0].dwell_cycles / 5
    # rig time near the least this noise allows for the tolerance (issue 24, item 14)
    assert res[1].duration_s <= 2.0 * res[1].minimum_s


def test_without_noise_the_configured_averaging_stands():
    cfg = RigConfig()
    ctl = Controller.on_twin(cfg)
    ctl.advance(0.1)
    ctl.start_motion()
    ctl.advance(0.3)
    seq = Sequencer(ctl)
    res = seq.run(parse_plan("10 1.27\n", cfg))
    assert seq.noise_m == 0.0 and res[0].status == "ok"
    avg = seq.averaging(10.0, 1.27e-3)
    assert avg.cycles_per_update == cfg.compensator.cycles_per_update
    assert avg.dwell_cycles == max(cfg.sequencer.dwell_cycles,
                                      math.ceil(cfg.sequencer.dwell_min_s * 10.0))


@pytest.mark.parametrize("noise_v, tol_pct", [(5e-3, 0.05), (1e-3, 0.05)])
def test_table_2_3_plan_on_a_noisy_lvdt_with_default_settings(noise_v, tol_pct):
    from importlib.resources import files

    text = (files("hydromodal") / "data" / "plan-table-2-3.txt").read_text()
    _, res = _noisy_plan(noise_v, text)
    for r in res:
        assert r.status == "ok", r
        assert abs(r.true_main_harmonic_error_pct) <= tol_pct, r
        assert abs(r.main_harmonic_error_pct) <= tol_pct, r
