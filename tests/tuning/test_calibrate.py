"""Calibration from recordings (issue 13): records of a perturbed twin, parameters
recovered; bad input is a one-line error with exit 2."""

from __future__ import annotations

import json

import pytest

from hydromodal.cli.main import main
from hydromodal.config import RigConfig
from hydromodal.tuning import calibrate as cal


def _record(tmp_path, name, toml, *args):
    cfg = tmp_path / f"{name}.toml"
    cfg.write_text(toml)
    out = tmp_path / f"{name}.h5"
    assert main(["free", *args, "--config", str(cfg), "--out", str(out), "--json"]) == 0
    return out


def test_calibrate_recovers_the_loop_gain_from_a_step(tmp_path, capsys):
    """Loop gain x1.3 on the twin: recovered within 1 %, inside its interval."""
    true = 5.53 * 1.3
    rec = _record(tmp_path, "k", f"[servovalve]\nflow_gain_scale = {true}\n"
                  "[controller]\nkp = 1.0\ntd_s = 0.0\n", "step", "--amplitude", "10",
                  "--duration", "0.5")
    capsys.readouterr()
    out = tmp_path / "rig.toml"
    assert main(["calibrate", str(rec), "--fit", "servovalve.flow_gain_scale", "--out",
                 str(out), "--json"]) == 0
    res = json.loads(capsys.readouterr().out)
    p = res["parameters"]["servovalve.flow_gain_scale"]
    assert p["value"] == pytest.approx(true, rel=0.01)
    assert res["residual_pct"] < 0.05
    from hydromodal.config import load_config

    assert load_config(out).servovalve.flow_gain_scale == pytest.approx(p["value"])


def test_leakages_of_a_double_rod_cylinder_are_not_separately_identified(tmp_path):
    rec = _record(tmp_path, "l", "[controller]\nkp = 1.0\ntd_s = 0.0\n"
                  "[actuator]\npiston_stiffness_n_m = 3e5\n", "step", "--amplitude", "10",
                  "--duration", "0.4")
    r = cal.calibrate([cal.load_record(rec)], RigConfig(),
                      ["hydraulics.internal_leakage_m5_n_s",
                       "hydraulics.external_leakage_m5_n_s"], max_nfev=8)
    assert r.notes and "C°_1" in r.notes[0]


def test_unknown_fit_name_is_a_one_line_error(tmp_path, capsys):
    assert main(["calibrate", str(tmp_path / "x.h5"), "--fit", "hydraulics.nope"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "hydraulics.nope" in err[0]


def test_malformed_recording_is_a_one_line_error(tmp_path, capsys):
    bad = tmp_path / "bad.h5"
    bad.write_text("not hdf5")
    assert main(["calibrate", str(bad)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "bad.h5" in err[0]
