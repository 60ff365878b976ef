import math

import numpy as np
import pytest

from hydromodal.analysis.modal import lsfd, mac, mac_matrix, mpc, mpd, real_shape
from hydromodal.analysis.modal.lscf import lscf
from hydromodal.analysis.modal.residual import unexplained_regions
from hydromodal.analysis.modal.stabilisation import StabilityCriteria, diagram, select

from .helpers import structure

F = np.sort(np.concatenate([np.arange(1.0, 10.0, 0.05), 3.0 + 0.002 * np.arange(-20, 21)]))


def test_mac_and_mpc():
    a = np.array([1.0, 0.5, -0.3])
    assert mac(a, -2 * a) == pytest.approx(1.0)
    assert mac(a, np.array([0.5, -1.0, 0.0])) == pytest.approx(0.0, abs=1e-12)
    assert mac_matrix(np.column_stack([a, a])) == pytest.approx(np.ones((2, 2)))
    assert mpc(a * np.exp(0.7j)) == pytest.approx(1.0)
    assert mpc(np.array([1.0, 1j])) == pytest.approx(0.0, abs=1e-12)


def test_real_shape_from_normal_mode_residues():
    phi, m, wd = np.array([0.4, -1.0, 0.7]), 2e4, 2 * math.pi * 3.0
    pole = complex(-0.05, wd)
    res = 0.8 * phi / (m * 2j * wd)
    shape, consts, p = real_shape(res, pole)
    assert shape == pytest.approx(-phi / np.linalg.norm(phi))  # largest entry positive
    assert consts == pytest.approx(0.8 * phi / m)
    assert p == pytest.approx(1.0)


def test_design_reproduces_the_modal_accelerance():
    st = structure([(3.0, 0.01, 2e4, [0.8, 1.0, -0.5]), (6.5, 0.02, 3e4, [0.6, 0.3, 1.0])])
    w = 2 * math.pi * F
    poles = np.array([complex(-z * 2 * math.pi * f, 2 * math.pi * f * math.sqrt(1 - z * z))
                      for f, z in ((3.0, 0.01), (6.5, 0.02))])
    h = st.accelerance(F)
    lin = lsfd.solve_linear(w, h, np.ones_like(h.real) * 1e6, poles, w[-1])
    assert lin.chi2 < 1e-12
    assert np.abs(lsfd.synthesise(w, poles, lin.coef, w[-1]) - h).max() < 1e-9 * np.abs(h).max()
    # residual terms vanish without out-of-band modes
    assert np.abs(lin.coef[:, -2:]).max() < 1e-8 * np.abs(lin.coef[:, :-2]).max()


def test_vp_refinement_moves_two_poles_jointly_and_its_jacobian_is_right():
    st = structure([(3.0, 0.01, 2e4, [0.8, 1.0, -0.5]), (3.06, 0.012, 3e4, [0.6, 0.3, 1.0])])
    w = 2 * math.pi * F
    h = st.accelerance(F)
    wt = np.full(h.shape, 1e7)
    p0 = np.array([complex(-0.25, 2 * math.pi * 2.99), complex(-0.2, 2 * math.pi * 3.08)])
    # analytic Kaufman Jacobian against finite differences (it neglects a term that
    # vanishes with the residual: compare close to the solution)
    near = np.array([complex(-0.1885, 2 * math.pi * 3.0002),
                     complex(-0.2307, 2 * math.pi * 3.0599)])
    x0 = lsfd.x_from_poles(near)
    lin = lsfd.solve_linear(w, h, wt, near, w[-1])
    jac = lsfd._jacobian(w, near, lin, wt)
    for i in range(x0.size):
        dx = np.zeros_like(x0)
        dx[i] = 1e-7
        r1 = lsfd.solve_linear(w, h, wt, lsfd.poles_from_x(x0 + dx), w[-1]).resid.ravel()
        r0 = lsfd.solve_linear(w, h, wt, lsfd.poles_from_x(x0 - dx), w[-1]).resid.ravel()
        fd = (r1 - r0) / 2e-7
        assert np.linalg.norm(jac[:, i] - fd) < 0.05 * np.linalg.norm(fd)
    fit = lsfd.refine_poles(w, h, wt, p0, w[-1], (0.5, 12.0))
    f = np.sort(np.abs(fit.poles) / (2 * math.pi))
    assert f == pytest.approx([3.0, 3.06], rel=1e-7)


def test_lscf_on_a_non_uniform_grid_and_stabilisation():
    st = structure([(3.0, 0.005, 2e4, [0.8, 1.0, -0.5, 0.2]),
                    (7.2, 0.02, 3e4, [0.6, 0.3, 1.0, -0.9])])
    w = 2 * math.pi * F
    rng = np.random.default_rng(0)
    h = st.accelerance(F)
    sig = 1e-4 * np.abs(h).max()
    h = h + sig * (rng.standard_normal(h.shape) + 1j * rng.standard_normal(h.shape))
    ops = lscf(w, h, np.full(h.shape, 1 / sig), list(range(4, 33, 2)), 1.1 * w[-1])
    assert [o.order for o in ops] == list(range(4, 33, 2))
    crit = StabilityCriteria()
    d = diagram(ops, 1.0, 10.0, crit)
    cands = select(d, crit)
    assert [round(c.frequency_hz, 3) for c in cands] == [3.0, 7.2]
    assert cands[0].damping_ratio == pytest.approx(0.005, rel=0.02)
    assert len(cands[0].orders) >= 8


def test_unexplained_regions_group_channels_and_ignore_noise():
    rng = np.random.default_rng(1)
    f = np.linspace(1, 10, 400)
    q = rng.exponential(1.0, (4, f.size))
    assert unexplained_regions(f, q, list("ABCD")) == []
    q[1:3, 200:206] += 40.0
    (u,) = unexplained_regions(f, q, list("ABCD"))
    assert u.sensors == ["B", "C"]
    assert f[199] <= u.f_center_hz <= f[206]
    assert u.excess > 4


def test_solve_linear_when_channels_equal_points():
    st = structure([(3.0, 0.01, 2e4, [0.8, 1.0, -0.5, 0.3, 0.9, 0.1])])
    f = np.array([2.9, 2.97, 3.0, 3.03, 3.1])  # 5 points, 5 channels
    w = 2 * math.pi * f
    pole = np.array([complex(-0.01 * 2 * math.pi * 3.0, 2 * math.pi * 3.0 * math.sqrt(1 - 1e-4))])
    lin = lsfd.solve_linear(w, st.accelerance(f), np.ones((5, 5)) * 1e6, pole, w[-1])
    assert lin.coef.shape == (5, 4)
    assert lin.chi2 < 1e-12


def test_mpd_mean_phase_deviation():
    # two equal components 40 degrees apart: the best line bisects them, 20 degrees each
    assert mpd(np.array([1.0, np.exp(1j * math.radians(40))])) == pytest.approx(20.0)
    # a real (normal) mode, also rotated and with opposite signs: no deviation
    assert mpd(np.array([0.4, -1.0, 0.7]) * np.exp(0.9j)) == pytest.approx(0.0, abs=1e-9)
    # weighted by magnitude: a small component 90 degrees off counts by its share
    v = np.array([1.0, 1.0, 0.1j])
    assert mpd(v) == pytest.approx(90.0 * 0.1 / 2.1, rel=1e-6)
    assert mpd(np.array([1.0, 1j])) == pytest.approx(45.0)
