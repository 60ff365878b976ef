"""Poly-reference identification (analysis/modal/polyref.py), CMIF and MIF (mif.py), and
the shape-matched stabilisation it uses (stabilisation.diagram(by_shape=True))."""

import dataclasses
import math

import numpy as np
import pytest

from hydromodal.analysis.modal import identify, mac
from hydromodal.analysis.modal.lscf import OrderPoles
from hydromodal.analysis.modal.mif import cmif, mif
from hydromodal.analysis.modal.polyref import (
    identify_polyref,
    plscf,
    solve_polyref,
    synthesise_polyref,
)
from hydromodal.analysis.modal.stabilisation import StabilityCriteria, diagram
from hydromodal.ema.generator import (
    mimo_accelerance,
    symmetric_structure,
    synthetic_mimo_survey,
)
from hydromodal.errors import InputError
from tests.analysis.modal.helpers import MIMO_GRID, footbridge_two

GRID = MIMO_GRID


def _pole(f, z):
    w = 2 * math.pi * f
    return complex(-z * w, w * math.sqrt(1 - z * z))


def test_lsfd_round_trip():
    """Synthesised poly-reference data: the LSFD returns its shapes and residuals."""
    rng = np.random.default_rng(2)
    w = 2 * math.pi * np.linspace(1, 10, 300)
    poles = np.array([_pole(3, 0.01), _pole(3, 0.013), _pole(7, 0.02)])
    part = rng.standard_normal((3, 2)) + 0.1j * rng.standard_normal((3, 2))
    psi = (rng.standard_normal((5, 3)) + 1j * rng.standard_normal((5, 3))) * 1e-5
    resid = rng.standard_normal((5, 2, 2)) * 1e-4
    h = synthesise_polyref(w, poles, part, psi, resid, w[-1])
    sol = solve_polyref(w, h, np.ones(h.shape), poles, part, w[-1])
    np.testing.assert_allclose(sol.psi, psi, rtol=1e-7)
    np.testing.assert_allclose(sol.residual, resid, rtol=1e-6, atol=1e-12)
    assert sol.chi2 < 1e-20


def test_plscf_participation_is_the_shape_at_the_exciters():
    """Noise-free footbridge, two exciters: at order 10 the pLSCF gives the four modes,
    with L_r proportional to the shapes at (X, XB) and psi_r to the sensors'."""
    st = footbridge_two()
    h = mimo_accelerance(st, ["X", "XB"], GRID)
    op = plscf(2 * math.pi * GRID, h, np.ones((6, GRID.size)), [10], 1.1 * 2 * math.pi * 10)[0]
    f = np.abs(op.poles) / (2 * math.pi)
    for m in st.modes:
        k = int(np.argmin(np.abs(f - m.frequency_hz)))
        assert f[k] == pytest.approx(m.frequency_hz, rel=1e-5)
        assert mac(op.participation[:, k], [m.shape["X"], m.shape["XB"]]) > 0.9999
        assert mac(op.psi[:, k], [m.shape[s.name] for s in st.sensors]) > 0.9999


def test_footbridge_two_exciters_noise_free():
    st = footbridge_two()
    h = mimo_accelerance(st, ["X", "XB"], GRID)
    fit = identify_polyref(GRID, h, 1e-9 * np.abs(h).max(axis=2, keepdims=True))
    assert len(fit.modes) == 4
    sh = st.shape_matrix()
    for m, t in zip(fit.modes, st.modes, strict=True):
        assert m.frequency_hz == pytest.approx(t.frequency_hz, rel=1e-6)
        assert m.damping_ratio == pytest.approx(t.damping_ratio, rel=1e-4)
        assert mac(m.shape, sh[:, st.modes.index(t)]) > 0.9999
    np.testing.assert_allclose(fit.synthesise(GRID), h, atol=1e-6 * np.abs(h).max())


@pytest.mark.parametrize("seed", [0, 1])  # a repeated pair, a 0.1 %-split pair
def test_the_pair_is_separated_where_one_reference_cannot(seed):
    """With the sensor noise of one stepped-sine point and a 1 % error per line: the
    poly-reference finds both modes of the pair (0.5 % f, 10 % zeta, MAC >= 0.95, MAC
    between them <= 0.1) and nothing spurious; of the repeated pair (seed 0) the
    one-reference identification of column 0 finds at most one (of the 0.1 %-split pair
    of seed 1 it finds both: docs/model-notes.md §42)."""
    c = symmetric_structure(seed)
    st = c.structure
    h, s = synthetic_mimo_survey(st, c.exciter_points, GRID, np.random.default_rng(seed),
                                 rel_error=0.01)
    fit = identify_polyref(GRID, h, s)
    sh = st.shape_matrix()

    def matched(modes):
        out = {}
        for r, t in enumerate(st.modes):
            for m in modes:
                if (abs(m.frequency_hz / t.frequency_hz - 1) <= 0.005
                        and abs(m.damping_ratio / t.damping_ratio - 1) <= 0.10
                        and mac(m.shape, sh[:, r]) >= 0.95):
                    out[r] = m
        return out

    got = matched(fit.modes)
    assert set(c.pair) <= set(got)
    assert mac(got[c.pair[0]].shape, got[c.pair[1]].shape) <= 0.1
    assert len(fit.modes) == len(st.modes)  # no spurious mode
    if c.kind == "repeated":
        one = identify(GRID, h[:, 0], s[:, 0])
        assert len(set(c.pair) & set(matched(one.modes))) <= 1


def test_cmif_shows_the_pair_and_mif_of_the_right_force():
    c = symmetric_structure(0)
    st = c.structure
    a, b = (st.modes[i] for i in c.pair)
    h = mimo_accelerance(st, c.exciter_points, GRID)
    sv = cmif(h)
    assert sv.shape == (2, GRID.size) and np.all(sv[0] >= sv[1])
    k = int(np.argmin(np.abs(GRID - a.frequency_hz)))
    single = [m for i, m in enumerate(st.modes) if i not in c.pair]
    j = [int(np.argmin(np.abs(GRID - m.frequency_hz))) for m in single]
    # the second curve rises with the first at the pair (two modes), not at a single mode
    assert sv[1, k] / sv[0, k] > 0.1 > np.max(sv[1, j] / sv[0, j])
    # one mode alone (a single-mode matrix): MIF of its participation vector is 1 at its
    # frequency, 0 far from it is not required; of the orthogonal force, nothing responds
    one = dataclasses.replace(st, modes=(a,))
    h1 = mimo_accelerance(one, c.exciter_points, np.array([a.frequency_hz]))
    assert mif(h1, [a.shape["X"], a.shape["X2"]])[0] == pytest.approx(1.0, abs=1e-12)


def test_diagram_by_shape_matches_the_pair_member():
    e1, e2 = np.array([[1.0], [0.0]]), np.array([[0.0], [1.0]])
    p = [_pole(5.0, 0.01), _pole(5.0005, 0.01)]
    prev = OrderPoles(2, np.array(p), np.hstack([e1, e2]))
    nxt = OrderPoles(4, np.array([_pole(5.0002, 0.01)]), e2)
    crit = StabilityCriteria()
    assert not diagram([prev, nxt], 1, 10, crit)["stable"][-1]  # nearest: the e1 pole
    assert diagram([prev, nxt], 1, 10, crit, by_shape=True)["stable"][-1]


def test_refusals():
    with pytest.raises(InputError, match=r"\(S, N, F\)"):
        identify_polyref(GRID, np.ones((3, GRID.size)), 1.0)
    with pytest.raises(InputError, match="noise"):
        identify_polyref(GRID, np.ones((3, 2, GRID.size)), None)


def test_vp_jacobian_matches_finite_differences():
    """Kaufman's Jacobian of the poly-reference residual (poles and free participation
    entries) against central differences, at the optimum of noise-free data (where
    Kaufman's dropped term vanishes): agreement to 1e-4."""
    from hydromodal.analysis.modal import lsfd
    from hydromodal.analysis.modal.polyref import _vp_jacobian

    rng = np.random.default_rng(0)
    w = 2 * math.pi * np.linspace(1, 10, 200)
    poles = np.array([_pole(3, 0.02), _pole(7, 0.03)])
    part = np.array([[1.0, 0.3 + 0.1j], [0.5 - 0.2j, 1.0]])
    psi = (rng.standard_normal((4, 2)) + 1j * rng.standard_normal((4, 2))) * 1e-4
    h = synthesise_polyref(w, poles, part, psi, np.zeros((4, 2, 2)), w[-1])
    weight = np.ones(h.shape) / (1e-3 * np.abs(h).max())
    free = np.array([[False, True], [True, False]])

    def unpack(x):
        lv = part.copy()
        lv[free] = x[4:6] + 1j * x[6:8]
        return lsfd.poles_from_x(x[:4]), lv

    def fun(x):
        return solve_polyref(w, h, weight, *unpack(x), w[-1]).resid.ravel()

    x0 = np.concatenate([lsfd.x_from_poles(poles), part[free].real, part[free].imag])
    jac = _vp_jacobian(w, weight, poles, part, free,
                       solve_polyref(w, h, weight, poles, part, w[-1]))
    for k in range(8):
        e = np.zeros(8)
        e[k] = 1e-6 * max(abs(x0[k]), 1e-2)
        num = (fun(x0 + e) - fun(x0 - e)) / (2 * e[k])
        assert np.linalg.norm(jac[:, k] - num) <= 1e-4 * np.linalg.norm(num)


def test_a_degenerate_pair_is_its_subspace_in_the_principal_basis():
    """Equal poles (symmetric seed 0, kind "degenerate"): two modes at the root, flagged
    ``repeated_root``, each shape inside the true pair's span (MAC with its projection
    >= 0.99), the two shapes orthogonal (the SVD basis), f and zeta within 0.5 % / 10 %;
    the poles of the other modes are not grouped."""
    from hydromodal.analysis.modal.polyref import repeated_roots

    c = symmetric_structure(0, "degenerate")
    st = c.structure
    a = st.modes[c.pair[0]]
    assert (a.frequency_hz, a.damping_ratio) == (st.modes[c.pair[1]].frequency_hz,
                                                 st.modes[c.pair[1]].damping_ratio)
    h, s = synthetic_mimo_survey(st, c.exciter_points, GRID, np.random.default_rng(0),
                                 rel_error=0.01)
    fit = identify_polyref(GRID, h, s)
    assert len(fit.modes) == len(st.modes)
    rr = [m for m in fit.modes if m.repeated_root]
    assert len(rr) == 2 and repeated_roots(fit.poles) == [[c.pair[0], c.pair[1]]]
    q = np.linalg.qr(st.shape_matrix()[:, list(c.pair)])[0]
    for m in rr:
        assert mac(m.shape, q @ (q.T @ m.shape)) >= 0.99
        assert abs(m.frequency_hz / a.frequency_hz - 1) <= 0.005
        assert abs(m.damping_ratio / a.damping_ratio - 1) <= 0.10
    assert mac(rr[0].shape, rr[1].shape) <= 0.01
