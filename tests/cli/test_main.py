import json
import subprocess
import sys

import pytest

from hydromodal.cli import main
from tests.thesis_data import TABLE_2_3


def run(capsys, *argv):
    code = main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


def test_model_json_keys(capsys):
    code, out, _ = run(capsys, "model", "--load-mass", "450", "--json")
    assert code == 0
    d = json.loads(out)
    for key in ("omega_h_hz", "zeta_h", "omega_h1_hz", "omega_h2_hz", "omega_sv_hz",
                "poles_rad_s", "td_limit_sv_s", "td_limit_h1_s", "stability"):
        assert key in d
    assert d["omega_h_hz"] == pytest.approx(34.24, rel=0.005)
    assert d["stability"] == "marginal"
    assert len(d["poles_rad_s"]) == 5 and len(d["poles_rad_s"][0]) == 2


def test_model_plot(capsys, tmp_path):
    p = tmp_path / "model.png"
    code, _, _ = run(capsys, "model", "--plot", str(p))
    assert code == 0 and p.stat().st_size > 10000


def test_limits_json_is_table_2_3(capsys):
    code, out, _ = run(capsys, "limits", "--max-accel", "5", "--freqs", "2:10:0.5", "--json")
    assert code == 0
    rows = json.loads(out)["rows"]
    assert [r["frequency_hz"] for r in rows] == [r[0] for r in TABLE_2_3]
    for r, (_, a, sp) in zip(rows, TABLE_2_3, strict=True):
        assert r["amplitude_mm"] == pytest.approx(a, rel=0.005)
        assert r["sp_mm_s"] == pytest.approx(sp, rel=0.005)
        assert set(r) >= {"frequency_hz", "amplitude_mm", "sp_mm_s", "spc_mm_s"}


def test_simulate_step_json_csv_plot(capsys, tmp_path):
    csv, png = tmp_path / "s.csv", tmp_path / "s.png"
    code, out, _ = run(capsys, "simulate", "step", "--amplitude", "10", "--kp", "6",
                       "--json", "--out", str(csv), "--plot", str(png))
    assert code == 0
    d = json.loads(out)
    for key in ("rise_time_s", "response_speed_mm_s", "overshoot_pct", "settling_time_s",
                "steady_state_error_pct", "config", "sim_wall_s"):
        assert key in d
    assert d["config"]["controller"]["kp"] == 6.0
    assert d["config"]["controller"]["ti_s"] == "inf"
    assert d["response_speed_mm_s"] == pytest.approx(8.0 / d["rise_time_s"], rel=1e-9)
    assert csv.exists() and png.stat().st_size > 10000


def test_simulate_sine_json(capsys):
    code, out, _ = run(capsys, "simulate", "sine", "--frequency", "5", "--amplitude", "5.07",
                       "--kp", "6", "--load-mass", "450", "--model", "linear", "--json")
    assert code == 0
    d = json.loads(out)
    for key in ("main_harmonic_error_pct", "static_error_pct", "harmonics", "thd_pct"):
        assert key in d
    assert d["harmonics"][0]["order"] == 1
    assert d["load_mass_kg"] == 450.0


def test_gains_figure(capsys, tmp_path):
    png = tmp_path / "g.png"
    code, out, _ = run(capsys, "simulate", "gains", "--amplitude", "1.27", "--kp", "2,4,8",
                       "--duration", "0.3", "--plot", str(png), "--json")
    assert code == 0
    runs = json.loads(out)["runs"]
    assert len(runs) == 6 and {r["model"] for r in runs} == {"linear", "nonlinear"}
    assert png.stat().st_size > 10000


@pytest.mark.parametrize(
    ("argv", "needle"),
    [
        (["simulate", "step", "--amplitude", "200"], "stroke"),
        (["simulate", "sine", "--frequency", "2", "--amplitude", "5", "--kp", "-1"], "kp"),
        (["simulate", "sine", "--frequency", "nan", "--amplitude", "5"], "frequency"),
        (["simulate", "step", "--amplitude", "5", "--plot", "x.jpg"], ".png"),
        (["limits", "--freqs", "10:2:1"], "START"),
        (["model", "--config", "/nonexistent.toml"], "cannot read"),
        (["model", "--load-mass", "-3"], "load-mass"),
    ],
)
def test_bad_input_exit_2_without_traceback(argv, needle):
    p = subprocess.run([sys.executable, "-m", "hydromodal.cli", *argv],
                       capture_output=True, text=True)
    assert p.returncode == 2
    assert needle in p.stderr
    assert "Traceback" not in p.stderr


def test_bad_config_names_file_and_field(tmp_path):
    cfg = tmp_path / "rig.toml"
    cfg.write_text("[hydraulics]\nsupply_pressure_pa = 40e6\n")
    p = subprocess.run([sys.executable, "-m", "hydromodal.cli", "model", "--config", str(cfg)],
                       capture_output=True, text=True)
    assert p.returncode == 2
    assert "rig.toml" in p.stderr and "supply_pressure_pa" in p.stderr
    assert "Traceback" not in p.stderr


def test_config_dump_round_trips(capsys, tmp_path):
    code, out, _ = run(capsys, "config")
    assert code == 0
    f = tmp_path / "c.toml"
    f.write_text(out)
    code2, out2, _ = run(capsys, "config", "--config", str(f))
    assert code2 == 0 and out2 == out
