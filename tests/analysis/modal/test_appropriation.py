"""Force appropriation (analysis/modal/appropriation.py): the real-MIF eigenproblem on
measured FRFs and the model-based force that also keeps the other modes quiet."""

import dataclasses

import numpy as np
import pytest

from hydromodal.analysis.modal.appropriation import (
    appropriate,
    appropriate_modes,
    pure_force,
    real_force,
)
from hydromodal.analysis.modal.mif import mif
from hydromodal.analysis.modal.polyref import identify_polyref
from hydromodal.ema.generator import (
    mimo_accelerance,
    symmetric_structure,
    synthetic_mimo_survey,
)
from hydromodal.errors import InputError
from tests.analysis.modal.helpers import MIMO_GRID as GRID
from tests.analysis.modal.helpers import footbridge_two


def _purity(st, points, r, f_hz, force):
    ht = mimo_accelerance(st, points, [f_hz])[:, :, 0]
    hr = mimo_accelerance(dataclasses.replace(st, modes=(st.modes[r],)), points,
                          [f_hz])[:, :, 0]
    y, yo = ht @ force, (ht - hr) @ force
    return float(mif(ht[:, :, None], force)[0]), 1 - float(np.sum(abs(yo) ** 2)
                                                           / np.sum(abs(y) ** 2))


def test_footbridge_two_exciters_every_mode_mif_095():
    """The footbridge with exciters at X (edge A) and XB (edge B): the forces appropriated
    from the poly-reference fit of noisy FRFs (1 % error) reach MIF >= 0.95 and purity >=
    0.95 on the true FRFs at every mode; bending in phase, torsion in antiphase."""
    st = footbridge_two()
    h, s = synthetic_mimo_survey(st, ["X", "XB"], GRID, np.random.default_rng(1),
                                 rel_error=0.01)
    fit = identify_polyref(GRID, h, s)
    assert len(fit.modes) == 4
    for r, a in enumerate(appropriate_modes(fit)):
        m, p = _purity(st, ["X", "XB"], r, a.frequency_hz, a.force)
        assert m >= 0.95 and p >= 0.95
        assert a.frequency_hz == pytest.approx(st.modes[r].frequency_hz, rel=1e-3)
        torsion = st.modes[r].name.startswith("torsion")
        assert np.sign(a.force[0] * a.force[1]) == (-1 if torsion else 1)
        # from the measured (true) FRF matrix alone, Asher's real MIF
        f = st.modes[r].frequency_hz * (1 + st.modes[r].damping_ratio
                                        * np.linspace(-2, 2, 201))
        assert appropriate(f, mimo_accelerance(st, ["X", "XB"], f)).mif >= 0.95


def test_the_pair_members_get_their_own_forces():
    """Repeated pair (seed 0): each member's force makes it >= 95 % of the response on
    the true FRFs, and the two forces differ (the MIF alone cannot tell them apart)."""
    c = symmetric_structure(0)
    st = c.structure
    h, s = synthetic_mimo_survey(st, c.exciter_points, GRID, np.random.default_rng(0),
                                 rel_error=0.01)
    fit = identify_polyref(GRID, h, s)
    apps = appropriate_modes(fit)
    forces = []
    for r in c.pair:
        k = int(np.argmin([abs(m.damping_ratio - st.modes[r].damping_ratio)
                           + abs(m.frequency_hz - st.modes[r].frequency_hz)
                           for m in fit.modes]))
        mi, pu = _purity(st, c.exciter_points, r, apps[k].frequency_hz, apps[k].force)
        assert mi >= 0.95 and pu >= 0.95
        forces.append(apps[k].force)
    assert abs(forces[0] @ forces[1]) < 0.9


def test_real_force_of_one_mode_and_refusals():
    phi_s, phi_x = np.array([1.0, -0.5, 0.3]), np.array([0.8, -0.6])
    h = 1j * np.outer(phi_s, phi_x) + 0.02 * np.outer(phi_s, [1.0, 1.0])
    f, m = real_force(h)
    assert m > 0.99
    g, mi, pu = pure_force(1j * np.outer(phi_s, phi_x), np.zeros((3, 2)))
    assert mi == pytest.approx(1.0) and pu == pytest.approx(1.0)
    with pytest.raises(InputError, match="S >= N"):
        real_force(np.ones((1, 2), complex))
    with pytest.raises(InputError, match="no line"):
        appropriate(GRID, np.ones((3, 2, GRID.size)), 20.0, 30.0)


def test_dwell_mif_from_measured_phasors():
    """One dwell's MIF: the response's share in quadrature with the force vector's phase,
    whatever that common phase (the rig's lag), 0 for a response in phase with it."""
    from hydromodal.analysis.modal.mif import dwell_mif

    shape, ratio = np.array([1.0, -0.5, 0.3]), np.array([0.8, -0.6])
    for lag in (0.0, -1.7, 2.9):
        fm = 40.0 * ratio * np.exp(1j * lag)
        m, theta = dwell_mif(1j * shape * np.exp(1j * lag), fm, ratio)
        assert m == pytest.approx(1.0, abs=1e-12)
        assert theta == pytest.approx(lag, abs=1e-12)
        assert dwell_mif(shape * np.exp(1j * lag), fm, ratio)[0] == pytest.approx(0.0, abs=1e-12)
    # 10 % of the response in phase: MIF 1 - 0.1^2 / (1 + 0.1^2)
    m, _ = dwell_mif((1j + 0.1) * shape, 40.0 * ratio + 0j, ratio)
    assert m == pytest.approx(1 - 0.01 / 1.01, rel=1e-12)
