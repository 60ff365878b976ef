"""Calibration from recordings (issue 13): records of a perturbed twin, parameters
recovered; bad input is a one-line error with exit 2."""

from __future__ import annotations

import json

import numpy as np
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


@pytest.mark.slow
def test_calibrate_recovers_leakage_stiffness_and_loop_gain_issue_13(tmp_path, capsys):
    """Issue 13: a twin with leakage x0.3, piston stiffness 3e5 N/m and loop gain x1.3;
    from two steps and a sine ``calibrate`` recovers each within 5 % (inside its 95 %
    interval; 1 mV of LVDT noise on the records) starting from the default twin, and the
    calibrated twin reproduces the
    records' step metrics within 2 %."""
    d = RigConfig()
    true = {"servovalve.flow_gain_scale": 1.3 * d.servovalve.flow_gain_scale,
            "hydraulics.internal_leakage_m5_n_s": 0.3 * d.hydraulics.internal_leakage_m5_n_s,
            "hydraulics.external_leakage_m5_n_s": 0.3 * d.hydraulics.external_leakage_m5_n_s,
            "actuator.piston_stiffness_n_m": 3.0e5}
    toml = "\n".join(f"{k} = {v!r}" for k, v in true.items()) + \
        "\ncontroller.kp = 1.0\ncontroller.td_s = 0.0\n" \
        "simulated_rig.lvdt_noise_v = 0.001\n"  # 21 um rms: the intervals mean something
    runs = [_record(tmp_path, "s5", toml, "step", "--amplitude", "5", "--duration", "0.8"),
            _record(tmp_path, "s20", toml, "step", "--amplitude", "20", "--duration", "0.8"),
            _record(tmp_path, "sn", toml, "sine", "--frequency", "4", "--amplitude", "5",
                    "--duration", "1.5")]
    capsys.readouterr()
    out = tmp_path / "rig.toml"
    assert main(["calibrate", *map(str, runs), "--fit", *true, "--out", str(out),
                 "--json"]) == 0
    res = json.loads(capsys.readouterr().out)
    for name, v in true.items():
        p = res["parameters"][name]
        assert p["value"] == pytest.approx(v, rel=0.05), name
        assert p["ci95"][0] <= v * (1 + 1e-6) and v * (1 - 1e-6) <= p["ci95"][1], name
    assert res["residual_pct"] < 1.0  # the noise: 21 um on 5-20 mm
    # the calibrated twin's step metrics = those of the record's twin (noise removed)
    from hydromodal.analysis.step import step_metrics
    from hydromodal.config import load_config

    cal_cfg = load_config(out)
    for run in runs[:2]:
        rec = cal.load_record(run)
        t = np.arange(rec.reference.size) / cal_cfg.controller.rate_hz
        m = [step_metrics(t, cal.replay(cal.experiment_config(c, rec), rec)[1] - rec.offset_m,
                          rec.amplitude_m)
             for c in (cal_cfg, cal.with_values(RigConfig(), true))]
        assert m[0].rise_time_s == pytest.approx(m[1].rise_time_s, rel=0.02)
        assert m[0].final_value_m == pytest.approx(m[1].final_value_m, rel=0.02)
        assert m[0].steady_state_error_pct == pytest.approx(m[1].steady_state_error_pct,
                                                            rel=0.02)


def test_calibrate_recovers_a_servovalve_null_bias(tmp_path):
    """Table 4.1's Test-row error (model-notes §2a) is a null bias: found from one step
    within 5 % together with the loop gain (1 mV of LVDT noise on the record)."""
    bias = -2.14e-5
    rec = _record(tmp_path, "b", f"[servovalve]\nnull_bias_a = {bias}\n"
                  "[controller]\nkp = 1.0\ntd_s = 0.0\n"
                  "[simulated_rig]\nlvdt_noise_v = 0.001\n",  # the intervals mean something
                  "step", "--amplitude", "5", "--duration", "0.6")
    r = cal.calibrate([cal.load_record(rec)], RigConfig(),
                      ["servovalve.null_bias_a", "servovalve.flow_gain_scale"], max_nfev=12)
    p = r.parameters["servovalve.null_bias_a"]
    assert p["identified"] and p["value"] == pytest.approx(bias, rel=0.05)
    assert r.parameters["servovalve.flow_gain_scale"]["value"] == pytest.approx(5.53, rel=0.01)


@pytest.mark.slow  # ~10 s
def test_calibrate_from_an_frf_file(tmp_path, capsys):
    """Issue 13: "fits … to recorded steps, sines or FRFs".  An FRF of a twin with loop
    gain x1.3 and a 49 Hz servovalve, written by ``frf --out``, gives both back within 2 %."""
    d = RigConfig()
    true = {"servovalve.flow_gain_scale": 1.3 * d.servovalve.flow_gain_scale,
            "servovalve.natural_frequency_hz": 49.0}
    cfg = tmp_path / "true.toml"
    cfg.write_text("\n".join(f"{k} = {v!r}" for k, v in true.items()) + "\n")
    frf = tmp_path / "frf.json"
    assert main(["frf", "--config", str(cfg), "--freqs", "2,5,10,15,20", "--records", "1",
                 "--record-s", "1", "--out", str(frf), "--json"]) == 0
    capsys.readouterr()
    assert main(["calibrate", str(frf), "--fit", *true, "--json"]) == 0
    res = json.loads(capsys.readouterr().out)
    for name, v in true.items():
        assert res["parameters"][name]["value"] == pytest.approx(v, rel=0.02), name
    assert res["residual_pct"] < 0.5


def test_malformed_frf_file_is_a_one_line_error(tmp_path, capsys):
    bad = tmp_path / "frf.json"
    bad.write_text('{"controlled": [{"frequency_hz": 2}]}')
    assert main(["calibrate", str(bad)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "frf.json" in err[0] and "Traceback" not in err[0]


# ---- issue 24 (Low): "calibrate on a x3 record says 'reset it in CONFIGURE first'" ---------
# A record of a twin with 3x the loop gain (Kp 1, Td 0): the fit of all parameters passes
# candidates whose twin trips while the loop closes at rest; the controller's panel message
# ("trip ... latched: reset it in CONFIGURE first") ended the whole calibration.
X3 = "[servovalve]\nflow_gain_scale = 16.59\n[controller]\nkp = 1.0\ntd_s = 0.0\n"


def test_a_candidate_that_trips_before_the_replay_is_named_as_such(tmp_path):
    """The candidate the fit met on the x3 record (25.5 Hz, 0.12 servovalve): its twin
    trips closing the loop; the replay says so (a ReplayTrip, the fit's penalty), not the
    panel's 'reset it in CONFIGURE'."""
    rec = cal.load_record(_record(tmp_path, "x3", X3, "step", "--amplitude", "10",
                                  "--duration", "0.5"))
    cand = cal.with_values(RigConfig(), {
        "servovalve.flow_gain_scale": 15.645, "hydraulics.internal_leakage_m5_n_s": 2.71e-12,
        "hydraulics.external_leakage_m5_n_s": 2.71e-12, "actuator.piston_stiffness_n_m": 955.4,
        "actuator.piston_damping_n_s_m": 9.936, "servovalve.natural_frequency_hz": 25.52,
        "servovalve.damping_ratio": 0.1215, "servovalve.null_bias_a": -1.70e-07})
    with pytest.raises(cal.ReplayTrip) as err:
        cal.replay(cal.experiment_config(cand, rec), rec)
    assert err.value.trip == "acceleration"
    assert "CONFIGURE" not in str(err.value) and "x3.h5" in str(err.value)


def test_a_start_that_trips_before_the_replay_is_an_actionable_one_line_error(tmp_path,
                                                                               capsys):
    rec = _record(tmp_path, "x3", X3, "step", "--amplitude", "10", "--duration", "0.5")
    start = tmp_path / "start.toml"
    start.write_text("[servovalve]\nflow_gain_scale = 60\nnatural_frequency_hz = 25.5\n"
                     "damping_ratio = 0.12\n")
    capsys.readouterr()
    assert main(["calibrate", str(rec), "--config", str(start), "--fit",
                 "servovalve.flow_gain_scale"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1, err
    assert "x3.h5" in err[0] and "trips ('acceleration') while closing the loop" in err[0]
    assert "--config" in err[0] and "CONFIGURE" not in err[0]


@pytest.mark.slow  # ~40 s
def test_calibrate_all_parameters_on_a_x3_loop_gain_record(tmp_path, capsys):
    """The probe's case end to end: every parameter fitted on the x3 record; the loop gain
    recovered (the tripping candidates are penalties, not the end of the fit)."""
    rec = _record(tmp_path, "x3", X3, "step", "--amplitude", "10", "--duration", "0.5")
    capsys.readouterr()
    assert main(["calibrate", str(rec), "--json"]) == 0, capsys.readouterr().err
    res = json.loads(capsys.readouterr().out)
    assert res["parameters"]["servovalve.flow_gain_scale"]["value"] == pytest.approx(16.59,
                                                                                    rel=0.01)
    assert res["residual_pct"] < 0.1
