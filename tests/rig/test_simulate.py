import math

import numpy as np
import pytest

from hydromodal.analysis.harmonics import harmonic_errors
from hydromodal.analysis.step import step_metrics
from hydromodal.config import load_config
from hydromodal.control.params import Signal
from hydromodal.errors import InputError
from hydromodal.rig.simulate import FIELDS, simulate, simulate_solve_ivp, with_gains


def _A1():
    """Appendix A-I as printed (``--config thesis-a1``): these tests check the simulator
    itself and their gains are in the physical units of eq. 2.10/2.11 (issue 13)."""
    return load_config("thesis-a1")


@pytest.mark.parametrize("model", ["linear", "nonlinear"])
@pytest.mark.parametrize("mass", [0.0, 450.0])
def test_simulator_within_one_micrometre_of_solve_ivp(model, mass):
    cfg = with_gains(_A1().with_load_mass(mass), kp=8.0, td=0.0)
    sig = Signal("step", 0.010)
    res = simulate(cfg, sig, 0.15, model)
    ref = simulate_solve_ivp(cfg, sig, 0.15, model)  # DOP853, rtol 1e-12
    assert np.max(np.abs(res.position - ref)) < 1e-6
    assert abs(res.position[-1]) > 0.009  # the step was actually made


@pytest.mark.parametrize("model", ["linear", "nonlinear"])
def test_table_4_1_shape_p_only(model):
    """P-only: rise time independent of amplitude, Sr proportional, OS < 1 %, ess = 0."""
    cfg = with_gains(_A1(), kp=1.0, td=0.0)
    metrics = []
    for a_mm in (5, 10, 20, 50):
        res = simulate(cfg, Signal("step", a_mm * 1e-3), 2.5, model)
        metrics.append((a_mm, step_metrics(res.time, res.position, a_mm * 1e-3)))
    tr0 = metrics[0][1].rise_time_s
    sr0 = metrics[0][1].response_speed_m_s
    for a_mm, m in metrics:
        assert m.rise_time_s == pytest.approx(tr0, rel=0.01)
        assert m.response_speed_m_s == pytest.approx(sr0 * a_mm / 5, rel=0.01)
        assert m.overshoot_pct < 1.0
        assert abs(m.steady_state_error_pct) < 0.01


def _discrete_closed_loop(cfg):
    """python-control model of the same sampled loop (runtime/loop_model.py)."""
    from hydromodal.runtime.loop_model import sampled_loop

    return sampled_loop(cfg).closed_loop


def _sine_matches_model(cfg, amp, f, duration, rel):
    """Linear twin's sine response (second half) against the sampled loop's X/R."""
    import control as ct

    res = simulate(cfg, Signal("sine", amp, f), duration, "linear")
    half = slice(res.time.size // 2, None)
    e = harmonic_errors(res.reference[half], res.position[half], 5000.0, f)
    h = complex(np.squeeze(ct.frequency_response(_discrete_closed_loop(cfg),
                                                 [2 * math.pi * f]).complex))
    assert e.response.fundamental / e.reference.fundamental == pytest.approx(abs(h), rel=rel)
    assert e.phase_lag_deg == pytest.approx(-math.degrees(np.angle(h)), abs=0.05)
    return e, res


def test_sampled_loop_p_only_is_the_textbook_feedback_loop():
    """K G / (1 + K G F) with the ZOH plant and the biquad built here by hand."""
    import control as ct

    from hydromodal.control.acquisition import lowpass_coefficients
    from hydromodal.plant.linear import transfer_functions

    cfg = with_gains(_A1(), kp=3.0, td=0.0)
    dt = 1.0 / cfg.controller.rate_hz
    gd = ct.c2d(transfer_functions(cfg)["G12"], dt, "zoh")
    c = lowpass_coefficients(cfg.transducer.filter_cutoff_hz, cfg.controller.rate_hz,
                             cfg.transducer.filter_order)
    fd = ct.tf(c[:3], [1.0, c[3], c[4]], dt)
    ref = ct.feedback(3.0 * cfg.kw_v_m * cfg.ksa_a_v * gd, fd)
    w = 2 * math.pi * np.array([0.5, 2.0, 8.0, 30.0])
    np.testing.assert_allclose(ct.frequency_response(_discrete_closed_loop(cfg), w).complex,
                               ct.frequency_response(ref, w).complex, rtol=1e-6)


@pytest.mark.parametrize("derivative_on", ["error", "measurement"])
def test_pid_loop_model_predicts_the_linear_twin(derivative_on):
    """Full PID (Ti, Td, filter) on either input: the model's X/R at 5 Hz is what the
    linear twin does (the controlled-system FRF used to ignore ``derivative_on``)."""
    import dataclasses

    cfg = with_gains(_A1().with_load_mass(450.0), kp=2.0, ti=0.5, td=0.01)
    cfg = dataclasses.replace(cfg, controller=dataclasses.replace(
        cfg.controller, derivative_on=derivative_on))
    _sine_matches_model(cfg, 0.005, 5.0, 6.0, rel=2e-4)


@pytest.mark.parametrize(("mass", "kp"), [(0.0, 2.0), (0.0, 8.0), (450.0, 1.0)])
def test_linear_loop_equals_python_control_discrete_closed_loop(mass, kp):
    import control as ct

    cfg = with_gains(_A1().with_load_mass(mass), kp=kp, td=0.0)
    res = simulate(cfg, Signal("step", 0.005), 1.0, "linear")
    _, y = ct.step_response(_discrete_closed_loop(cfg) * 0.005, res.time)
    assert np.max(np.abs(y - res.position)) < 1e-4 * 0.005


def test_sine_gain_and_phase_match_closed_loop_frequency_response():
    cfg = with_gains(_A1().with_load_mass(450.0), kp=4.0, td=0.0)
    e, res = _sine_matches_model(cfg, 0.01, 2.0, 8.0, rel=1e-4)
    assert e.main_harmonic_error_pct < -5  # 450 kg amplifies at 2 Hz (cf. Table 2.6 signs)
    assert np.max(np.abs(res.position)) < cfg.stroke_max_m


def test_linear_and_nonlinear_close_when_load_pressure_is_small():
    """At 0 kg the two flow laws differ only by the linearised slope 3 Qr / (2 Ps0) on a
    small Pl; the responses agree within 2 % of the amplitude."""
    cfg = with_gains(_A1(), kp=4.0, td=0.0)
    a = simulate(cfg, Signal("sine", 0.005, 2.0), 2.0, "linear")
    b = simulate(cfg, Signal("sine", 0.005, 2.0), 2.0, "nonlinear")
    assert np.max(np.abs(a.position - b.position)) < 0.02 * 0.005
    assert np.max(np.abs(a.position - b.position)) > 0  # the models do differ


def test_result_series_and_csv(tmp_path):
    res = simulate(_A1(), Signal("step", 0.001), 0.05)
    assert res.data.shape == (len(FIELDS), 250)
    assert res.time[1] - res.time[0] == pytest.approx(2e-4)
    np.testing.assert_allclose(res.error, res.reference - res.feedback)
    p = tmp_path / "run.csv"
    res.to_csv(p)
    lines = p.read_text().splitlines()
    assert lines[0].startswith("time_s,reference_m,feedback_m")
    assert len(lines) == 251
    assert res.sim_wall_s > 0


def test_bad_arguments_refused():
    with pytest.raises(InputError):
        simulate(_A1(), Signal("step", 0.001), -1.0)
    with pytest.raises(InputError):
        simulate(_A1(), Signal("step", 0.001), 1.0, "quadratic")
    with pytest.raises(InputError):
        simulate(_A1(), Signal("step", 0.5), 1.0)
