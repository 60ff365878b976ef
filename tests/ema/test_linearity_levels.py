"""The homogeneity check: a second force level for every dwelled mode (model-notes §43)."""

import dataclasses
import math

import numpy as np
import pytest

from hydromodal.cli import main
from hydromodal.config import load_config
from hydromodal.ema import generator as gen
from hydromodal.ema.run import LOW_LEVEL, EmaSettings, run_ema
from hydromodal.plant import field as fld


def test_a_bad_linearity_budget_is_refused(capsys, tmp_path):
    with pytest.raises(SystemExit) as exc:  # argparse: usage line and exit 2
        main(["ema", "run", "--linearity-budget", "-1", "--out", str(tmp_path / "x")])
    assert exc.value.code == 2 and "--linearity-budget" in capsys.readouterr().err
    with pytest.raises(Exception, match="--linearity-budget 11"):
        EmaSettings(linearity_budget=11.0).validate()


def test_the_second_level_is_cut_to_the_kept_sensors_as_the_first():
    """A sensor left out of the fit (dead, clipped) is left out of both levels."""
    from hydromodal.ema.run import _kept_dwell

    d = {"frequency_hz": 2.0, "accelerance": [1j, 2j, 3j], "noise": [0.1, 0.2, 0.3],
         "low": {"frequency_hz": 2.0, "accelerance": [4j, 5j, 6j], "noise": [1.0, 2.0, 3.0]}}
    out = _kept_dwell(d, [0, 2])
    assert list(out["accelerance"]) == [1j, 3j] and list(out["low"]["accelerance"]) == [4j, 6j]
    assert list(out["low"]["noise"]) == [1.0, 3.0]
    assert list(d["low"]["accelerance"]) == [4j, 5j, 6j]  # the run's own record untouched


@pytest.fixture(scope="module")
def softening():
    """A softening, velocity-damped mode at 2.84 Hz (3.5 %) and a linear one at 8.3 Hz:
    the field generator's seed 24 without its ambient load, drift and sensor faults."""
    st = gen.random_structure(24, field=True)
    st = dataclasses.replace(st, field=None, sensors=tuple(
        dataclasses.replace(s, fault=None) for s in st.sensors))
    st = dataclasses.replace(st, modes=(st.modes[1], st.modes[3]))
    assert st.modes[0].cubic_stiffness_per_m2 < 0 and not st.modes[1].cubic_stiffness_per_m2
    res = run_ema(load_config("450kg"), st, 1.0, 10.0, EmaSettings(linearity_budget=0.5))
    return st, res


def _info(st, res, r):
    i = int(np.argmin([abs(m.frequency_hz - st.modes[r].frequency_hz) for m in res.modes]))
    return i, res.checks["linearity"][i]


@pytest.mark.slow
def test_both_levels_measure_the_change_the_truth_makes(softening):
    st, res = softening
    i, v = _info(st, res, 0)
    assert res.dwells[i]["low"]["level"] == pytest.approx(LOW_LEVEL)
    assert v["low_response_rms_m_s2"] < 0.5 * v["dwell_response_rms_m_s2"]
    # the truth at the two amplitudes the dwells measured (harmonic balance)
    k = int(np.argmax(np.abs(res.modes[i].shape)))
    phik = abs(st.shape_matrix()[k, 0])
    hi, lo = (fld.equivalent_linear(st.modes[0], v[key] * math.sqrt(2) / phik, "sine",
                                    "acceleration")
              for key in ("dwell_response_rms_m_s2", "low_response_rms_m_s2"))
    true_df, true_dz = hi[0] - lo[0], hi[1] - lo[1]
    assert true_df < -0.003 * st.modes[0].frequency_hz  # a real softening between them
    assert v["levels_df_hz"] == pytest.approx(true_df, rel=0.25)
    assert v["levels_dzeta"] == pytest.approx(true_dz, rel=0.3)
    assert abs(v["levels_df_hz"]) > 10 * v["levels_df_sigma_hz"]
    # the linear mode: no change between the levels that matters
    j, w = _info(st, res, 1)
    assert abs(w["levels_df_hz"]) < 0.002 * res.modes[j].frequency_hz
    assert not any(f.kind == "amplitude-dependent" and f.subject == f"mode {j + 1}"
                   for f in res.flags)
    # the report says what the second level measured
    from hydromodal.ema.checks import field_text

    line = [t for t in field_text(res) if t.startswith("frequency change from the second")]
    assert line and f"mode {i + 1} (-0." in line[0]
