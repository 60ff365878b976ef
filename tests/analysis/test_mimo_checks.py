"""Reciprocity and driving-point phase of a multi-input FRF matrix
(analysis/mimo_checks.py), on the footbridge with two exciters that carry sensors."""

import dataclasses

import numpy as np
import pytest

from hydromodal.analysis.mimo_checks import (
    RECIPROCITY_LIMIT,
    driving_point_phase,
    reciprocity,
)
from hydromodal.ema.generator import synthetic_mimo_survey
from hydromodal.errors import InputError
from hydromodal.plant.structure import Sensor
from tests.analysis.modal.helpers import MIMO_GRID, footbridge_two


def _with_driving_sensors():
    """Sensors DX and DXB at the two exciter points (indices 6 and 7)."""
    st = footbridge_two()
    modes = tuple(dataclasses.replace(m, shape={**m.shape, "DX": m.shape["X"],
                                                "DXB": m.shape["XB"]}) for m in st.modes)
    sensors = st.sensors + (Sensor("DX", 1e-5, 50.0), Sensor("DXB", 1e-5, 50.0))
    return dataclasses.replace(st, modes=modes, sensors=sensors)


@pytest.fixture(scope="module")
def data():
    st = _with_driving_sensors()
    h, s = synthetic_mimo_survey(st, ["X", "XB"], MIMO_GRID, np.random.default_rng(4),
                                 rel_error=0.003)
    return st, h, s, [(m.frequency_hz, m.damping_ratio) for m in st.modes]


def test_reciprocal_structure_passes(data):
    st, h, s, modes = data
    checks = reciprocity(MIMO_GRID, h, [6, 7], modes, s)
    assert len(checks) == 4
    for c in checks:
        assert c.relative_difference < RECIPROCITY_LIMIT and c.ok
        assert c.relative_difference < 3 * c.expected  # the noise explains it
    for c in driving_point_phase(MIMO_GRID, h, [6, 7], modes, s):
        assert c.ok and c.share_in_range > 0.99
        assert all(abs(p - 90) < 10 for p in c.phase_at_modes_deg)


def test_a_wrong_sensitivity_and_a_flipped_sensor_are_seen(data):
    st, h, s, modes = data
    bad = h.copy()
    bad[7] *= 1.05  # DXB reads 5 % high
    checks = reciprocity(MIMO_GRID, bad, [6, 7], modes, s)
    assert all(c.relative_difference == pytest.approx(0.05, abs=0.01) and not c.ok
               for c in checks)
    flipped = h.copy()
    flipped[6] *= -1
    dp = driving_point_phase(MIMO_GRID, flipped, [6, 7], modes, s)
    assert not dp[0].ok and dp[0].worst_deg > 80 and dp[1].ok


def test_a_phase_just_past_180_degrees_is_not_an_excursion():
    """Below the first mode a driving point sits near 180 deg: noise takes lines just
    past it, which (-180, 180] would wrap to -179 deg, a 'worst' of 179 deg."""
    st = _with_driving_sensors()
    h, s = synthetic_mimo_survey(st, ["X", "XB"], MIMO_GRID, np.random.default_rng(4),
                                 rel_error=0.03)
    for c in driving_point_phase(MIMO_GRID, h, [6, 7], (), s):
        assert c.ok and c.share_in_range > 0.99 and c.worst_deg < 20.0


def test_refusals_and_missing_driving_points(data):
    st, h, s, modes = data
    assert reciprocity(MIMO_GRID, h, [6, None], modes) == []
    assert [c.ref for c in driving_point_phase(MIMO_GRID, h, [None, 7], modes)] == [1]
    with pytest.raises(InputError, match="2 exciters"):
        reciprocity(MIMO_GRID, h, [6], modes)
