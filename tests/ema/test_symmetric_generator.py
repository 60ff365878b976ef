"""The symmetric structures of issue 22 (ema/generator.py: symmetric_structure)."""

import numpy as np
import pytest

from hydromodal.analysis.modal import mac
from hydromodal.ema import generator as gen


@pytest.fixture(scope="module")
def cases():
    return [gen.symmetric_structure(s) for s in range(20)]


def test_seeded_and_both_kinds(cases):
    assert gen.symmetric_structure(3) == cases[3]
    assert gen.symmetric_structure(3) != cases[4]
    assert {c.kind for c in cases} == {"repeated", "split"}
    assert sum(c.kind == "repeated" for c in cases) == 10


def test_the_pair(cases):
    for c in cases:
        a, b = (c.structure.modes[i] for i in c.pair)
        if c.kind == "repeated":
            assert a.frequency_hz == b.frequency_hz
            assert 1.05 <= max(a.damping_ratio, b.damping_ratio) / min(
                a.damping_ratio, b.damping_ratio) <= 1.15
        else:
            assert b.frequency_hz / a.frequency_hz - 1 == pytest.approx(gen.PAIR_SPLIT,
                                                                        rel=1e-9)
        sh = c.structure.shape_matrix()
        assert mac(sh[:, c.pair[0]], sh[:, c.pair[1]]) < 1e-12  # orthogonal at the sensors
        part = np.array([[m.shape[p] for p in c.exciter_points]
                         for m in (a, b)])
        assert np.linalg.cond(part) < 4  # two exciters can separate it


def test_ranges_and_spacing(cases):
    for c in cases:
        ms = c.structure.modes
        assert 6 <= len(c.structure.sensors) <= 12 and 3 <= len(ms) <= 5
        for m in ms:
            assert 1.5 <= m.frequency_hz <= 9.0 * 1.001 and 0.005 <= m.damping_ratio <= 0.03
        others = [m for i, m in enumerate(ms) if i not in c.pair]
        for m in others:
            for o in ms:
                if o is not m:
                    assert abs(m.frequency_hz - o.frequency_hz) >= 3 * (
                        m.damping_ratio + o.damping_ratio) * max(m.frequency_hz,
                                                                 o.frequency_hz) * 0.999


def test_mimo_accelerance_columns_match_the_structure():
    c = gen.symmetric_structure(0)
    f = np.linspace(1, 10, 50)
    h = gen.mimo_accelerance(c.structure, c.exciter_points, f)
    np.testing.assert_allclose(h[:, 0], c.structure.accelerance(f), rtol=1e-12)
    assert h.shape == (len(c.structure.sensors), 2, 50)
    with pytest.raises(ValueError, match="no shape value"):
        gen.mimo_accelerance(c.structure, ["X", "nowhere"], f)


def test_degenerate_kind_has_equal_poles():
    c = gen.symmetric_structure(5, "degenerate")
    a, b = (c.structure.modes[i] for i in c.pair)
    assert c.kind == "degenerate"
    assert (a.frequency_hz, a.damping_ratio) == (b.frequency_hz, b.damping_ratio)
    with pytest.raises(ValueError, match="must be one of"):
        gen.symmetric_structure(5, "triple")
