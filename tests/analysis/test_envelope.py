import numpy as np
import pytest

from hydromodal.analysis.envelope import envelope, parse_range, spc
from hydromodal.errors import InputError
from tests.thesis_data import TABLE_2_3


def test_table_2_3_every_row_within_half_a_percent():
    rows = envelope(parse_range("2:10:0.5"), 5.0, 0.206)
    assert len(rows) == len(TABLE_2_3)
    for row, (f, a_mm, sp_mm_s) in zip(rows, TABLE_2_3, strict=True):
        assert row.frequency_hz == pytest.approx(f)
        assert row.amplitude_m * 1e3 == pytest.approx(a_mm, rel=0.005)
        assert row.sp_m_s * 1e3 == pytest.approx(sp_mm_s, rel=0.005)
        assert row.spc_m_s == pytest.approx(np.sqrt(3) * row.sp_m_s)


def test_stroke_caps_low_frequencies_fig_2_11():
    rows = envelope(np.array([0.5, 1.0, 1.2]), 5.0, 0.206)
    assert rows[0].amplitude_m == pytest.approx(0.103)
    assert rows[0].limited_by == "stroke"
    assert rows[2].limited_by == "acceleration"


def test_spc():
    assert spc(2.0, 0.03166) == pytest.approx(np.sqrt(3) * 2 * np.pi * 2 * 0.03166)


@pytest.mark.parametrize("text", ["10:2:1", "2:10", "a:b:c", "0,1", "2:10:0", "nan,1"])
def test_bad_ranges(text):
    with pytest.raises(InputError):
        parse_range(text)
