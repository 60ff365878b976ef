"""The default twin against the thesis's measured and simulated tables (issue 13)."""

from __future__ import annotations

import pytest
from scipy import optimize

from hydromodal.analysis.envelope import SQRT3, sp
from hydromodal.config import RigConfig, load_config
from hydromodal.tuning.procedure import Evaluator, table_2_3_conditions

#: Table 2.7 (0 kg, K_spc) and Table 2.8 (450 kg, K_sine), 2-8 Hz rows, thesis's Kp units
TABLE_2_7_KSPC = [1.046, 1.303, 1.558, 1.81, 2.055, 2.307, 2.54, 2.78, 3.08, 3.28, 3.39,
                  3.57, 3.96]
TABLE_2_8_KSINE = [0.932, 0.933, 0.933, 0.936, 0.942, 0.949, 0.96, 0.972, 0.986, 1.0, 1.015,
                   1.031, 1.048]
ROWS = table_2_3_conditions()[:13]  # 2.0 ... 8.0 Hz


#: Table 2.6 (450 kg, P only at the thesis's K_OS): (Kp, main-harmonic error [%])
TABLE_2_6 = [(1.04, -0.275), (1.23, -0.850), (1.34, -1.415), (1.3, -1.841), (1.26, -2.277),
             (1.24, -2.772), (1.22, -3.225), (1.22, -3.774), (1.21, -4.159), (1.21, -4.576),
             (1.21, -4.914), (1.21, -5.164), (1.2, -5.084)]


def _p_only(mass: float, preset: str | None = None) -> RigConfig:
    cfg = (load_config(preset) if preset else RigConfig()).with_load_mass(mass)
    cfg.controller.td_s = 0.0
    return cfg


def _k_sine(cfg: RigConfig, f: float, a: float) -> float:
    ev = Evaluator(cfg, "nonlinear", f, a)
    return optimize.brentq(lambda kp: ev.sine(kp)[0].main_harmonic_error_pct, 0.5, 2.0,
                           xtol=1e-4)


def _k_spc(cfg: RigConfig, f: float, a: float) -> float:
    ev = Evaluator(cfg, "nonlinear", f, a)
    target = SQRT3 * sp(f, a)
    return optimize.brentq(lambda kp: ev.step(kp)[0].response_speed_m_s - target, 0.5, 6.0,
                           xtol=1e-4)


@pytest.mark.parametrize("amplitude_mm", [5, 10, 20, 50])
def test_table_4_1_rise_time_at_the_thesis_kp_1(amplitude_mm):
    """Table 4.1: Tr = 0.039 s at Kp = 1 (0 kg, P only), overshoot < 2 %."""
    m, _ = Evaluator(_p_only(0.0), "nonlinear", 1.0, amplitude_mm * 1e-3).step(1.0)
    assert m.rise_time_s == pytest.approx(0.039, rel=0.10)
    assert m.overshoot_pct < 2.0


def test_table_4_1_response_speed_matches_the_simulated_rows():
    """Table 4.1's non-linear simulated Sr (102.36 ... 1041.83 mm/s) within 2 %."""
    thesis = {5: 102.36, 10: 205.14, 20: 412.14, 50: 1041.83}
    for a_mm, sr in thesis.items():
        m, _ = Evaluator(_p_only(0.0), "nonlinear", 1.0, a_mm * 1e-3).step(1.0)
        assert m.response_speed_m_s * 1e3 == pytest.approx(sr, rel=0.02)


@pytest.mark.slow  # row by row: ~1 s a row
@pytest.mark.parametrize("i", range(len(ROWS)))
def test_table_2_8_k_sine_450kg_within_10_percent_and_below_k_os(i):
    """Table 2.8: the P gain with zero main-harmonic error at 450 kg, row by row, on the
    default twin; it never exceeds K_OS (10 % step overshoot, §2.3.3)."""
    f, a = ROWS[i]
    cfg = _p_only(450.0)
    k = _k_sine(cfg, f, a)
    assert k == pytest.approx(TABLE_2_8_KSINE[i], rel=0.10)
    ev = Evaluator(cfg, "nonlinear", f, a)
    k_os = optimize.brentq(lambda kp: ev.step(kp)[0].overshoot_pct - 10.0, 0.5, 3.0,
                           xtol=1e-4)
    assert k < k_os


@pytest.mark.parametrize("i", [0, 1])
def test_table_2_7_k_spc_0kg_default_twin_low_rows(i):
    """Table 2.7: K_spc (Sr = sqrt(3) Sp) at 0 kg within 10 % for 2.0 and 2.5 Hz.

    Above 2.5 Hz the thesis's K_spc grows in proportion to the frequency (a first-order
    loop up to ~35 Hz of crossover); the default twin's 100 Hz LVDT filter and 70 Hz
    valve make its high-gain steps faster, so its K_spc falls short (-13 % at 3 Hz,
    -38 % at 8 Hz): docs/model-notes.md §2a.  ``thesis-sim`` (below) reproduces more.
    """
    f, a = ROWS[i]
    assert _k_spc(_p_only(0.0), f, a) == pytest.approx(TABLE_2_7_KSPC[i], rel=0.10)


@pytest.mark.slow  # row by row: ~1 s a row
@pytest.mark.parametrize("i", [0, 1, 2, 3, 4, 5, 6, 9, 10])
def test_table_2_7_k_spc_0kg_thesis_sim(i):
    """Table 2.7 on ``--config thesis-sim``: 2.0-5.0, 6.5 and 7.0 Hz within 10 % (5.5, 6.0,
    7.5 and 8.0 Hz are 12-23 % low: the lightly damped 0 kg hydraulic mode)."""
    f, a = ROWS[i]
    k = _k_spc(_p_only(0.0, "thesis-sim"), f, a)
    assert k == pytest.approx(TABLE_2_7_KSPC[i], rel=0.10)


@pytest.mark.slow  # row by row: ~1 s a row
@pytest.mark.parametrize("i", range(1, len(ROWS)))
def test_table_2_6_errors_thesis_sim_within_half_a_point(i):
    """Table 2.6 on ``--config thesis-sim``: the main-harmonic error at the thesis's K_OS
    within 0.5 percentage point, 2.5-8 Hz (2.0 Hz: -0.79 % for -0.275 %)."""
    f, a = ROWS[i]
    kp, err = TABLE_2_6[i]
    he, _ = Evaluator(_p_only(450.0, "thesis-sim"), "nonlinear", f, a).sine(kp)
    assert he.main_harmonic_error_pct == pytest.approx(err, abs=0.5)


@pytest.mark.slow  # row by row: ~1 s a row
@pytest.mark.parametrize("i", range(1, len(ROWS)))
def test_table_2_8_k_sine_thesis_sim(i):
    """Table 2.8 on ``--config thesis-sim``: within 10 % at 2.5-8 Hz (2.0 Hz: -14 %)."""
    f, a = ROWS[i]
    assert _k_sine(_p_only(450.0, "thesis-sim"), f, a) == pytest.approx(
        TABLE_2_8_KSINE[i], rel=0.10)


def test_thesis_a1_preset_keeps_appendix_a1():
    """The literal Appendix A-I set stays available as ``--config thesis-a1``."""
    cfg = load_config("thesis-a1")
    assert cfg.servovalve.flow_gain_scale == 1.0
    assert cfg.hydraulics.internal_leakage_m5_n_s == 2.11e-11
    assert cfg.hydraulics.external_leakage_m5_n_s == 2.11e-11
    a1 = load_config("thesis-a1")
    a1.controller.td_s = 0.0
    m, _ = Evaluator(a1, "nonlinear", 1.0, 0.01).step(1.0)
    assert m.rise_time_s == pytest.approx(0.28, rel=0.05)  # model-notes §7


def _off_fundamental_rms(cfg: RigConfig, kp: float) -> float:
    """rms of the piston position besides offset and fundamental, 10 Hz / 20 mm, last 1 s,
    with §4.2's Ti 0.01 s and Td 0.003 s."""
    import numpy as np

    from hydromodal.control.params import Signal
    from hydromodal.rig.simulate import simulate, with_gains

    res = simulate(with_gains(cfg, kp=kp, ti=0.01, td=0.003), Signal("sine", 0.02, 10.0), 4.0,
                   "nonlinear")
    sel = res.time > 3.0
    w = 2 * np.pi * 10.0 * res.time[sel]
    a = np.column_stack([np.ones(w.size), np.sin(w), np.cos(w)])
    coef, *_ = np.linalg.lstsq(a, res.position[sel], rcond=None)
    return float(np.sqrt(np.mean((res.position[sel] - a @ coef) ** 2)))


def test_section_4_2_measured_stability_limit():
    """§4.2 (measured, 0 kg): Kp 6 with Ti 0.01 s, Td 0.003 s is "the maximum gain at 10 Hz
    and 20 mm that assures a stable response".  The default twin puts its limit there
    (stable at 6, oscillating at 8); the lag-free ``thesis-sim`` loop of the simulated
    tables is still stable at 12, which is why the default keeps the rig's filter and valve
    lags (docs/model-notes.md §2a)."""
    cfg = _p_only(0.0)
    assert _off_fundamental_rms(cfg, 6.0) < 0.3e-3
    assert _off_fundamental_rms(cfg, 8.0) > 5e-3
    assert _off_fundamental_rms(_p_only(0.0, "thesis-sim"), 12.0) < 1.5e-3


#: Table 4.1, Test rows: mean steady-state error [%] at 5, 10, 20, 50 mm (Kp 1, 0 kg)
TABLE_4_1_TEST_ESS = {5: 1.793, 10: 0.794, 20: 0.519, 50: 0.097}
#: the null bias whose constant error -bias / (K_w K_sa) fits those rows best (0.088 mm)
TABLE_4_1_NULL_BIAS_A = -2.14e-5


def _ess(cfg: RigConfig, a_mm: float) -> float:
    m, _ = Evaluator(cfg, "nonlinear", 1.0, a_mm * 1e-3).step(1.0)
    return m.steady_state_error_pct


def test_table_4_1_test_rows_shape_from_a_servovalve_null_bias():
    """Table 4.1's Test rows: a mean steady-state error falling with the amplitude
    (1.79 … 0.10 %), i.e. a nearly constant *absolute* error.  A servovalve null bias gives
    exactly that (within 0.1 point per row); a piston stiffness alone gives a relative
    error that does not fall (constant for a linear valve, rising as the load pressure
    nears Ps on the square-root law): docs/model-notes.md §2a."""
    cfg = _p_only(0.0)
    cfg.servovalve.null_bias_a = TABLE_4_1_NULL_BIAS_A
    got = {a: _ess(cfg, a) for a in TABLE_4_1_TEST_ESS}
    assert list(got.values()) == sorted(got.values(), reverse=True)
    for a, e in TABLE_4_1_TEST_ESS.items():
        assert got[a] == pytest.approx(e, abs=0.1), (a, got)
    stiff = _p_only(0.0)
    stiff.actuator.piston_stiffness_n_m = 3e5
    e5, e50 = _ess(stiff, 5), _ess(stiff, 50)
    assert e5 > 5.0 and e50 > e5  # 9 % at 5 mm, rising: the valve nears Ps at 50 mm
    assert abs(_ess(_p_only(0.0), 5)) < 0.01  # the default twin: the simulated rows' 0 %
