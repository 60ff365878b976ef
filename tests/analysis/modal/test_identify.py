import numpy as np
import pytest

from hydromodal.analysis.modal import identify, mac
from hydromodal.ema import generator as gen

from .helpers import match, structure, survey

COARSE = np.round(np.arange(1.0, 10.0 + 1e-9, 0.05), 6)


def grid_with_zoom(st):
    z = gen.zoom_grid([m.frequency_hz for m in st.modes], [m.damping_ratio for m in st.modes])
    return np.unique(np.concatenate([COARSE, z]))


def check(fit, st, f_tol=0.002, z_tol=0.05, mac_min=0.98):
    got = match(fit, st)
    shapes = st.shape_matrix()
    for r, (m, t) in enumerate(zip(got, st.modes, strict=True)):
        assert m is not None, f"mode at {t.frequency_hz} Hz not found"
        assert abs(m.frequency_hz / t.frequency_hz - 1) < f_tol
        assert abs(m.damping_ratio / t.damping_ratio - 1) < z_tol
        assert mac(m.shape, shapes[:, r]) >= mac_min
    assert len(fit.modes) == len(st.modes), [m.frequency_hz for m in fit.modes]


def test_single_mode_exact_recovery_without_noise():
    st = structure([(3.2, 0.012, 5e4, [0.9, 1.0, 0.5, -0.7])])
    f = grid_with_zoom(st)
    h = st.accelerance(f)
    sig = gen.noise_std(st, f)
    fit = identify(f, h, noise=sig, f_lo=1.0, f_hi=10.0)
    (m,) = fit.modes
    assert m.frequency_hz == pytest.approx(3.2, rel=1e-8)
    assert m.damping_ratio == pytest.approx(0.012, rel=1e-6)
    true = np.array([1.0, 0.5, -0.7])
    assert m.shape == pytest.approx(true / np.linalg.norm(true), abs=1e-8)
    assert m.modal_constants == pytest.approx(0.9 * true / 5e4, rel=1e-6)
    assert m.mpc == pytest.approx(1.0, abs=1e-9)
    assert fit.chi2 < 1e-6
    assert fit.unexplained == []


def test_single_mode_with_noise_errors_within_the_reported_std():
    st = structure([(3.2, 0.012, 5e4, [0.9, 1.0, 0.5, -0.7])])
    f = grid_with_zoom(st)
    h, sig = survey(st, f, seed=3, scale=300.0)
    fit = identify(f, h, noise=sig, f_lo=1.0, f_hi=10.0)
    (m,) = fit.modes
    assert abs(m.frequency_hz - 3.2) < 4 * m.frequency_std_hz
    assert abs(m.damping_ratio - 0.012) < 4 * m.damping_std
    assert 0 < m.frequency_std_hz < 1e-3 * 3.2
    assert fit.chi2_reduced == pytest.approx(1.0, abs=0.15)
    assert m.confidence == "high"


def test_close_pair_one_half_power_bandwidth_apart_is_fitted_jointly():
    z = 0.015
    f1 = 4.0
    f2 = f1 * (1 + 2 * z)  # one half-power bandwidth 2 zeta f
    st = structure([(f1, z, 4e4, [1.0, 1.0, 0.8, 0.3, -0.5, 0.9]),
                    (f2, 0.018, 6e4, [0.8, 0.2, -0.9, 1.0, 0.7, -0.4])])
    f = grid_with_zoom(st)
    h, sig = survey(st, f, seed=1, scale=30.0)
    fit = identify(f, h, noise=sig, f_lo=1.0, f_hi=10.0)
    check(fit, st)
    assert all(m.confidence in ("high", "medium") for m in fit.modes)


def test_weak_mount_participation():
    st = structure([(2.5, 0.04, 2e5, [0.2, 1.0, 0.6, -0.3, 0.8]),
                    (5.5, 0.01, 3e4, [1.0, 0.3, 1.0, 0.9, -0.6])])
    f = grid_with_zoom(st)
    h, sig = survey(st, f, seed=2, scale=10.0)
    fit = identify(f, h, noise=sig, f_lo=1.0, f_hi=10.0)
    check(fit, st)


def test_lightly_damped_mode_on_coarse_then_zoomed_grid():
    st = structure([(3.37, 0.003, 5e4, [0.7, 1.0, -0.4, 0.6]),
                    (6.1, 0.02, 5e4, [1.0, 0.5, 1.0, -0.8])])
    # coarse pass: the 0.3 % mode's half-power band (0.02 Hz) is below the 0.05 Hz step
    h0, s0 = survey(st, COARSE, seed=4)
    fit0 = identify(COARSE, h0, noise=s0, f_lo=1.0, f_hi=10.0)
    zoom = gen.zoom_grid([m.frequency_hz for m in fit0.modes],
                         [m.damping_ratio for m in fit0.modes])
    f = np.unique(np.concatenate([COARSE, zoom]))
    h, sig = survey(st, f, seed=5)
    fit = identify(f, h, noise=sig, f_lo=1.0, f_hi=10.0)
    check(fit, st, f_tol=2e-4, z_tol=0.01)


def test_mode_near_the_top_of_the_range_with_out_of_band_neighbours():
    shapes = [[0.9, 1.0, 0.4, -0.6, 0.2], [0.6, 0.3, 1.0, 0.8, -0.5],
              [1.0, -0.5, 0.7, 1.0, 0.9], [0.8, 0.9, -0.8, 0.1, 1.0]]
    st_all = structure([(0.6, 0.02, 3e4, shapes[0]), (4.0, 0.015, 5e4, shapes[1]),
                        (9.7, 0.01, 4e4, shapes[2]), (14.0, 0.02, 4e4, shapes[3])])
    f = np.unique(np.concatenate([COARSE, gen.zoom_grid([4.0, 9.7], [0.015, 0.01])]))
    h, sig = survey(st_all, f, seed=6)
    fit = identify(f, h, noise=sig, f_lo=1.0, f_hi=10.0)
    in_band = structure([(4.0, 0.015, 5e4, shapes[1]), (9.7, 0.01, 4e4, shapes[2])])
    check(fit, in_band)
    assert fit.chi2_reduced < 1.3
    assert fit.unexplained == []


def test_no_spurious_mode_on_noise_only_or_smooth_data():
    rng = np.random.default_rng(7)
    f = COARSE
    sig = np.full((6, f.size), 1e-7)
    noise = sig * (rng.standard_normal(sig.shape) + 1j * rng.standard_normal(sig.shape)) / 2**0.5
    fit = identify(f, noise, noise=sig, f_lo=1.0, f_hi=10.0)
    assert fit.modes == []
    assert fit.unexplained == []
    # smooth out-of-band response only (modes at 0.5 and 20 Hz)
    st = structure([(0.5, 0.02, 3e4, [1.0, 0.5, 1.0, -0.3]),
                    (20.0, 0.02, 3e4, [1.0, 1.0, -0.2, 0.7])])
    h, s = survey(st, f, seed=8)
    fit = identify(f, h, noise=s, f_lo=1.0, f_hi=10.0)
    assert fit.modes == []
    assert fit.chi2_reduced < 1.3


def test_unmodelled_mode_is_reported_as_unexplained():
    st = structure([(2.0, 0.01, 3e4, [1.0, 1.0, 0.5, 0.0]),
                    (8.4, 0.01, 3e4, [0.5, 0.0, 1.0, 0.8])])
    f = grid_with_zoom(st)
    h, sig = survey(st, f, seed=9, scale=300.0)
    fit = identify(f, h, noise=sig, f_lo=1.0, f_hi=10.0, sensor_names=["A", "B", "C"],
                   max_modes=1)
    assert len(fit.modes) == 1
    assert fit.unexplained
    u = max(fit.unexplained, key=lambda u: u.excess)
    assert u.f_lo_hz <= 8.4 <= u.f_hi_hz or abs(u.f_center_hz - 8.4) < 0.05
    assert "A" not in u.sensors and {"B", "C"} <= set(u.sensors)
    assert u.excess > 10
    assert "8.4 Hz on B, C" in str(u)


def test_noise_estimated_when_not_given_and_json():
    st = structure([(2.2, 0.02, 3e4, [1.0, 0.7, -0.5]), (5.0, 0.01, 6e4, [0.6, 0.4, 1.0])])
    f = grid_with_zoom(st)
    h, sig = survey(st, f, seed=10, scale=100.0)
    fit = identify(f, h, f_lo=1.0, f_hi=10.0)
    assert fit.noise_estimated
    check(fit, st)
    d = fit.to_json()
    import json

    json.dumps(d)
    assert {"frequency_hz", "damping_ratio", "frequency_std_hz", "damping_std", "shape",
            "confidence", "mpc"} <= set(d["modes"][0])
    assert len(d["stabilisation"]["order"]) == len(d["stabilisation"]["stable"])
    hs = fit.synthesise(f)
    assert hs.shape == h.shape
    assert np.max(np.abs(hs - h) / sig) < 100 * 5


def test_residual_check_adds_the_modes_the_stabilisation_missed():
    from hydromodal.analysis.modal import StabilityCriteria

    st = structure([(2.0, 0.01, 3e4, [1.0, 1.0, 0.5, 0.2]),
                    (2.04, 0.012, 4e4, [0.7, -0.3, 1.0, 0.8]),
                    (7.5, 0.02, 3e4, [0.5, 0.2, 1.0, -0.8])])
    f = grid_with_zoom(st)
    h, sig = survey(st, f, seed=11, scale=30.0)
    fit = identify(f, h, noise=sig[0], f_lo=1.0, f_hi=10.0,
                   criteria=StabilityCriteria(min_orders=1000))  # no stable candidate
    check(fit, st)
    assert all(m.source == "residual" and m.stable_orders == 0 for m in fit.modes)
    assert fit.unexplained == []
    assert sum("add pole" in line for line in fit.log) == 3


def test_settling_error_not_in_the_given_noise_is_estimated_not_fitted_as_modes():
    st = structure([(2.2, 0.01, 3e4, [1.0, 0.7, -0.5, 0.3]),
                    (5.0, 0.004, 6e4, [0.6, 0.4, 1.0, 0.9]),
                    (8.1, 0.02, 4e4, [0.9, 1.0, 0.2, -0.6])])
    f = grid_with_zoom(st)
    rng = np.random.default_rng(12)
    h = st.accelerance(f)
    sens = gen.noise_std(st, f)
    sig = np.hypot(sens, 0.003 * np.abs(h))
    h = h + sig * (rng.standard_normal(h.shape) + 1j * rng.standard_normal(h.shape)) / 2**0.5
    fit = identify(f, h, noise=sens, f_lo=1.0, f_hi=10.0)
    check(fit, st)
    assert fit.relative_error == pytest.approx(0.003, rel=0.3)
    assert fit.chi2_reduced < 1.5


def test_complex_modes_fitted_with_complex_residues_and_their_complexity_reported():
    """Non-proportional damping: modal constants with a phase spread (issue 19).

    The FRFs are synthesised from a pole-residue model whose second mode's constants
    carry phases of 0, 25 and -15 degrees; the fit returns the residues, MPC and MPD of
    that model, and a normal mode beside it stays real."""
    from hydromodal.analysis.modal import lsfd, mpc, mpd

    f = np.round(np.arange(1.0, 10.0 + 1e-9, 0.02), 6)
    w = 2 * np.pi * f
    modes = [(2.5, 0.01, np.array([2.0, 1.0, -1.5]) * 1e-5),
             (5.0, 0.015, np.array([1.0, 2.0 * np.exp(0.436j), -1.2 * np.exp(-0.262j)])
              * 1e-5)]
    poles = np.array([complex(-z * 2 * np.pi * fr, 2 * np.pi * fr * np.sqrt(1 - z * z))
                      for fr, z, _ in modes])
    coef = np.zeros((3, 2 * len(modes) + 2))
    for r, (_, _, v) in enumerate(modes):
        a = v / (2j * poles[r].imag)  # receptance residue of the modal constant v
        coef[:, 2 * r], coef[:, 2 * r + 1] = a.real, a.imag
    h = lsfd.synthesise(w, poles, coef, w[-1])
    sig = np.full(h.shape, 1e-6 * np.abs(h).max())
    fit = identify(f, h, noise=sig, f_lo=1.0, f_hi=10.0)
    assert len(fit.modes) == 2
    normal, cplx = fit.modes
    assert normal.mpc == pytest.approx(1.0, abs=1e-6)
    assert normal.mpd_deg == pytest.approx(0.0, abs=0.01)
    v = modes[1][2]
    assert mpd(v) > 10.0  # a clearly complex mode
    assert cplx.mpc == pytest.approx(mpc(v), abs=1e-4)
    assert cplx.mpd_deg == pytest.approx(mpd(v), abs=0.05)
    assert cplx.residues == pytest.approx(coef[:, 2] + 1j * coef[:, 3], rel=1e-4)
    assert cplx.to_json()["mpd_deg"] == pytest.approx(mpd(v), abs=0.05)


def test_mode_just_below_the_range_is_named_not_only_a_residual_term():
    """A 0.92 Hz lateral mode with 0.43 % damping below a 1-10 Hz range (issue 19): the
    fit carries it as an out-of-band pole and says that it is a mode; the broad
    pseudo-poles of residual terms are not."""
    st = structure([(0.92, 0.0043, 4e4, [0.5, 0.3, 1.0, 0.3]),
                    (1.85, 0.008, 3e4, [0.8, 0.7, 1.0, 0.7]),
                    (3.4, 0.012, 2.2e4, [0.8, 0.7, 1.0, -0.7]),
                    (6.9, 0.015, 3e4, [0.95, 1.0, 0.0, -1.0])])
    f = (np.arange(50, 500) + 0.5) * 0.02  # the multisine's odd-bin lines
    h, sig = survey(st, f, seed=1)
    fit = identify(f, h, noise=sig, f_lo=1.0, f_hi=10.0)
    assert [round(m.frequency_hz, 3) for m in fit.modes] == [1.85, 3.4, 6.9]
    (out,) = fit.outside_modes
    assert out["frequency_hz"] == pytest.approx(0.92, rel=2e-3)
    assert out["damping_ratio"] == pytest.approx(0.0043, rel=0.05)
    assert fit.to_json()["outside_range_modes"] == [out]
    # without the mode below the range nothing is named
    st2 = structure([(m.frequency_hz, m.damping_ratio, m.modal_mass_kg,
                      [m.shape["X"], *[m.shape[f"S{k}"] for k in (1, 2, 3)]])
                     for m in st.modes[1:]])
    h2, sig2 = survey(st2, f, seed=1)
    assert identify(f, h2, noise=sig2, f_lo=1.0, f_hi=10.0).outside_modes == []


@pytest.mark.parametrize(("args", "want"), [
    # f, zeta, fstd, zstd, stable orders, significance
    ((2.0, 0.01, 1e-3, 2e-4, 8, 50.0), "high"),
    ((2.0, 0.01, 3e-3, 2e-4, 8, 50.0), "medium"),  # stable but loose: medium
    ((2.0, 0.01, 1e-3, 2e-4, 0, 50.0), "medium"),  # precise, no diagram support
    # a residual-check pole under an ambient load: located, significant -> medium
    ((3.6, 0.031, 5.7e-3, 1.6e-3, 0, 10.8), "medium"),
    ((3.6, 0.031, 0.03, 1.6e-3, 0, 10.8), "low"),  # sigma_f 0.27 zeta f
    ((3.6, 0.031, 5.7e-3, 0.01, 0, 10.8), "low"),  # sigma_zeta a third of zeta
    ((3.6, 0.031, 5.7e-3, 1.6e-3, 0, 1.2), "low"),  # barely significant
    ((6.36, 2.8e-5, 2.6e-5, 4e-6, 0, 402.0), "low"),  # a tone, not a mode
])
def test_grade_of_a_pole(args, want):
    from hydromodal.analysis.modal.identify import grade

    assert grade(*args, min_orders=4) == want


def test_a_located_pole_in_a_confident_mode_s_band_is_its_shadow():
    """A pole without diagram support within one half-power half-width of a "high" mode
    is graded low; one further away, or one with the diagram's support, is not."""
    import dataclasses

    from hydromodal.analysis.modal.identify import FitMode, shadows

    base = FitMode(2.0, 0.03, np.ones(2), np.ones(2, complex), np.ones(2), 1e-3, 1e-4,
                   np.nan, np.nan, 10, 1.0, 100.0, "high", "stabilisation", 0.0)
    shadow = dataclasses.replace(base, frequency_hz=2.05, damping_ratio=0.004,
                                 frequency_std_hz=3e-3, damping_std=5e-4,
                                 stable_orders=0, confidence="medium")
    apart = dataclasses.replace(shadow, frequency_hz=2.07)  # 0.07 Hz > 0.03 * 2 Hz
    stable = dataclasses.replace(shadow, stable_orders=10)
    out = shadows([base, shadow, apart, stable], min_orders=4)
    assert [m.confidence for m in out] == ["high", "low", "medium", "medium"]
