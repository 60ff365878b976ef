import math

import control as ct
import numpy as np
import pytest

from hydromodal.config import RigConfig, config_from_dict
from hydromodal.plant import linear
from tests.thesis_data import TABLE_2_4, TD_LIMIT_SV

TWO_PI = 2 * math.pi


@pytest.mark.parametrize("mass", sorted(TABLE_2_4))
def test_table_2_4_omega_h(mass):
    cfg = RigConfig().with_load_mass(mass)
    wh_hz = linear.omega_h(cfg) / TWO_PI
    assert wh_hz == pytest.approx(TABLE_2_4[mass][0], rel=0.005)


def test_omega_sv_and_table_2_5_limit():
    ps = linear.pole_summary(RigConfig())
    assert ps.omega_sv1 / TWO_PI == pytest.approx(70.0, rel=1e-9)
    assert ps.omega_sv2 / TWO_PI == pytest.approx(70.0, rel=1e-9)
    assert ps.td_limit_sv == pytest.approx(TD_LIMIT_SV, rel=0.005)


@pytest.mark.parametrize("mass", sorted(TABLE_2_4))
def test_thesis_table_2_4_is_self_consistent_only_with_half_its_damping(mass):
    """The decision of docs/model-notes.md: Table 2.4's omega_h1/omega_h2 imply a damping
    ratio of half its printed D_h row; product of the pole magnitudes is omega_h^2."""
    wh, dh, w1, w2 = TABLE_2_4[mass]
    assert w1 * w2 == pytest.approx(wh**2, rel=0.01)
    assert (w1 + w2) / (2 * wh) == pytest.approx(dh / 2, rel=0.01)


@pytest.mark.parametrize("mass", [0, 50, 100, 200, 450])
def test_our_poles_follow_eq_1_32_and_eq_1_48(mass):
    cfg = RigConfig().with_load_mass(mass)
    ps = linear.pole_summary(cfg)
    wh, dh = ps.omega_h, ps.delta_h
    s2 = wh * (dh - math.sqrt(dh * dh - 1))
    s3 = wh * (dh + math.sqrt(dh * dh - 1))
    assert ps.omega_h1 == pytest.approx(s2, rel=1e-9)
    assert ps.omega_h2 == pytest.approx(s3, rel=1e-9)
    # the sum of the two hydraulic poles is 2 C_H beta / V0, independent of the mass
    k = linear.coefficients(cfg)
    assert ps.omega_h1 + ps.omega_h2 == pytest.approx(k.c_h * k.beta2_v0, rel=1e-9)
    # td limit from omega_h1 (Table 2.5 row 2)
    assert ps.td_limit_h1 == pytest.approx(1 / ps.omega_h1)


def test_damping_grows_with_mass_and_lower_pole_moves_to_zero():
    masses = [0, 50, 100, 200, 450]
    s = [linear.pole_summary(RigConfig().with_load_mass(m)) for m in masses]
    assert all(a.delta_h < b.delta_h for a, b in zip(s, s[1:], strict=False))
    assert all(a.omega_h1 > b.omega_h1 for a, b in zip(s, s[1:], strict=False))


def test_g12_matches_closed_form_eq_1_41():
    cfg = RigConfig().with_load_mass(100)
    g = linear.transfer_functions(cfg)["G12"]
    g_cf = linear.g12_eq_1_41(cfg)
    w = np.logspace(-1, 4, 50)
    a = np.squeeze(ct.frequency_response(g, w).complex)
    b = np.squeeze(ct.frequency_response(g_cf, w).complex)
    np.testing.assert_allclose(a, b, rtol=1e-7)


def test_g12_low_frequency_is_integrator_with_velocity_gain():
    cfg = RigConfig()
    g = linear.transfer_functions(cfg)["G12"]
    w = 1e-3
    h = complex(np.squeeze(ct.frequency_response(g, [w]).complex))
    assert abs(h) * w == pytest.approx(linear.velocity_gain(cfg), rel=1e-4)
    assert linear.velocity_gain(cfg) == pytest.approx(
        0.018 / 5.9e-4 * cfg.servovalve.flow_gain_scale)  # measured loop gain (issue 13)


def test_g11_zero_for_symmetric_actuator_nonzero_otherwise():
    g11 = linear.transfer_functions(RigConfig())["G11"]
    assert np.all(np.asarray(g11.num[0][0]) == 0)
    asym = config_from_dict({"actuator": {"area_1_m2": 6.5e-4}})
    g11b = linear.transfer_functions(asym)["G11"]
    assert np.any(np.asarray(g11b.num[0][0]) != 0)


def test_g13_has_no_integrator_at_the_eq_1_23_point():
    """At eq. 1.23 (I = Isat, Pl = 2 Ps0/3) dQ_L/dQr = I/Isat - 3 Pl/(2 Ps0) = 0: a change
    of rating moves the piston by a finite amount only (docs/model-notes.md)."""
    g13 = linear.transfer_functions(RigConfig())["G13"]
    h = np.squeeze(ct.frequency_response(g13, [1e-4, 1e-3]).complex)
    assert np.all(np.isfinite(h))
    assert abs(h[0]) == pytest.approx(abs(h[1]), rel=1e-3)
    assert h[0].real < 0


def test_state_space_is_python_control_object():
    sys = linear.state_space(RigConfig())
    assert isinstance(sys, ct.StateSpace)
    assert sys.ninputs == 3 and sys.noutputs == 1 and sys.nstates == 5
    assert list(sys.input_labels) == ["Ps", "I", "Qr"]
    np.testing.assert_allclose(np.sort_complex(sys.poles()),
                               np.sort_complex(linear.pole_summary(RigConfig()).poles),
                               rtol=1e-9, atol=1e-6)


def test_stability_classes():
    assert linear.pole_summary(RigConfig()).stability == "marginal"
    stiff = config_from_dict({"load": {"stiffness_n_m": 1e6, "damping_n_s_m": 100.0}})
    assert linear.pole_summary(stiff).stability == "stable"
    assert linear.stability_class(np.array([-1.0, 0.5])) == "unstable"
    assert linear.stability_class(np.array([0.0, 0.0, -3.0])) == "unstable"
    assert linear.stability_class(np.array([1j, -1j, -2.0])) == "marginal"
    assert linear.stability_class(np.array([-1 + 1j, -1 - 1j])) == "stable"


def test_gain_margin_of_p_loop_is_finite_and_positive():
    cfg = RigConfig()
    ol = linear.open_loop_pd(cfg, kp=1.0)
    gm, pm, wcg, wcp = ct.margin(ol)
    assert gm > 1 and 0 < pm < 180


def test_hydraulic_damping_at_the_valve_null():
    """ζ_h with the leakage alone (the non-linear law at null, issue 13): at 450 kg
    (4.5e-12 / 5.9e-4) sqrt(459 * 1.8e9 / (2 * 5.9e-5)) = 0.638 — the order of the ~1.1
    the thesis's loaded tables imply — where eq. 1.32's slope gives 9.9."""
    import math

    from hydromodal.config import RigConfig
    from hydromodal.plant.linear import pole_summary

    ps = pole_summary(RigConfig().with_load_mass(450.0))
    want = 4.5e-12 / 5.9e-4 * math.sqrt(459.0 * 1.8e9 / (2 * 5.9e-5))
    assert ps.delta_h_null == pytest.approx(want, rel=1e-6)
    assert ps.delta_h == pytest.approx(9.888, rel=1e-3)
