"""UFF exports read back by pyuff, and the FRFs by sdypy-EMA's own reader."""

import math

import numpy as np
import pytest

from hydromodal.analysis.modal import identify
from hydromodal.ema.uff import mass_normalised, write_uff
from hydromodal.plant.structure import Sensor, Structure, StructureMode


def _structure(driving=True):
    shape1 = {"X": 1.0, "D": 1.0, "A": 0.5, "B": -0.8}
    shape2 = {"X": 0.6, "D": 0.6, "A": -1.0, "B": 0.3}
    return Structure("two", "X", (StructureMode("m1", 2.0, 0.02, 3.0e4, shape1),
                                  StructureMode("m2", 5.0, 0.015, 2.0e4, shape2)),
                     (Sensor("D", 0.0, 50.0, 11, 3), Sensor("A", 0.0, 50.0, 12, 3),
                      Sensor("B", 0.0, 50.0, 13, -3)),
                     "D" if driving else None, 10, 3)


def _fit(st):
    f = np.linspace(1.0, 8.0, 400)
    h = st.accelerance(f)
    return f, h, identify(f, h, noise=1e-6 * np.max(np.abs(h)) * np.ones(h.shape),
                          f_lo=1.0, f_hi=8.0, sensor_names=st.sensor_names)


def test_uff_round_trip(tmp_path):
    import pyuff

    st = _structure()
    f, h, fit = _fit(st)
    assert len(fit.modes) == 2
    p = write_uff(tmp_path / "ema.uff", st, f, h, fit.modes)
    sets = pyuff.UFF(str(p)).read_sets()
    types = [s["type"] for s in sets]
    assert types == [15, 58, 58, 58, 55, 55]
    assert list(sets[0]["node_nums"]) == [11, 12, 13, 10]
    frf = sets[2]
    assert frf["rsp_node"] == 12 and frf["ref_node"] == 10 and frf["func_type"] == 4
    np.testing.assert_allclose(frf["x"], f, rtol=1e-5)  # header: 6 significant digits
    np.testing.assert_allclose(frf["data"], h[1], rtol=1e-9)
    m1 = sets[4]
    assert m1["freq"] == pytest.approx(2.0, rel=1e-6)
    assert m1["modal_damp_vis"] == pytest.approx(0.02, rel=1e-4)
    # mass-normalised from the driving point: phi_D = 1 / sqrt(m) for the file's shape
    assert m1["r3"][0] == pytest.approx(1.0 / math.sqrt(3.0e4), rel=1e-4)
    assert m1["r3"][2] == pytest.approx(0.8 / math.sqrt(3.0e4), rel=1e-4)  # -Z sensor
    # the modal mass of the unit-norm shape: m_r / |phi|^2 of the file's shape
    norm = np.linalg.norm([1.0, 0.5, -0.8])
    assert m1["modal_m"] == pytest.approx(3.0e4 / norm**2, rel=1e-3)


def test_uff_without_driving_point_has_unit_shapes(tmp_path):
    import pyuff

    st = _structure(driving=False)
    f, h, fit = _fit(st)
    assert mass_normalised(fit.modes, st) is None
    p = write_uff(tmp_path / "ema.uff", st, f, h, fit.modes)
    m = pyuff.UFF(str(p)).read_sets()[-1]
    assert m["modal_m"] == 0.0
    assert np.linalg.norm([m["r3"][0], m["r3"][1], -m["r3"][2]]) == pytest.approx(1.0)


def test_sdypy_reads_the_frfs(tmp_path):
    import sdypy.EMA as sdy

    st = _structure()
    f = np.arange(1.0, 8.0, 0.02)
    h = st.accelerance(f)
    _, _, fit = _fit(st)
    p = write_uff(tmp_path / "ema.uff", st, f, h, fit.modes)
    model = sdy.Model(lower=1.0, upper=10.0, pol_order_high=20)
    model.read_uff(str(p))
    assert model.frf_form == "accelerance"
    n = model.freq.size  # sdypy's cut-off at `upper` is exclusive of the last bin
    assert n >= f.size - 1
    np.testing.assert_allclose(model.freq, f[:n], rtol=1e-5)
    np.testing.assert_allclose(model.frf, h[:, :n], rtol=1e-9)
