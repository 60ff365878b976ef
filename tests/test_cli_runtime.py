import json
import subprocess
import sys

import pytest

from hydromodal.cli import main
from hydromodal.runtime.recorder import read_run


def run(capsys, *argv):
    code = main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


def cli(*argv):
    return subprocess.run([sys.executable, "-m", "hydromodal.cli", *argv], capture_output=True,
                          text=True)


def test_plan_check_default_ok(capsys):
    code, out, _ = run(capsys, "plan", "check", "--json")
    d = json.loads(out)
    assert code == 0 and d["ok"] and len(d["modes"]) == 17
    assert {"frequency_hz", "amplitude_mm", "acceleration_m_s2", "sp_mm_s", "spc_mm_s",
            "estimated_s", "line"} <= set(d["modes"][0])


def test_plan_check_bad_names_lines_exit_2(tmp_path):
    p = tmp_path / "bad.txt"
    p.write_text("# header\n2 10\n3 abc\n4 100\n")
    r = cli("plan", "check", str(p))
    assert r.returncode == 2 and "Traceback" not in r.stderr
    assert f"{p}:line 3: not two numbers" in r.stderr
    assert f"{p}:line 4:" in r.stderr and "m/s^2" in r.stderr
    rj = cli("plan", "check", str(p), "--json")
    assert rj.returncode == 2
    d = json.loads(rj.stdout)
    assert not d["ok"] and [q["line"] for q in d["problems"]] == [3, 4, 4, 4]


def test_bad_plan_never_starts_motion(tmp_path):
    p = tmp_path / "bad.txt"
    p.write_text("2 500\n")
    out = tmp_path / "run.h5"
    r = cli("modal", "run", str(p), "--out", str(out))
    assert r.returncode == 2 and "line 1" in r.stderr
    assert not out.exists()


def test_modal_run_json_and_recording(capsys, tmp_path):
    p = tmp_path / "plan.txt"
    p.write_text("3 5\n8 1.5\n")
    out = tmp_path / "run.h5"
    code, stdout, stderr = run(capsys, "modal", "run", str(p), "--out", str(out), "--json")
    assert code == 0
    d = json.loads(stdout)
    assert d["n_modes"] == 2 and len(d["modes"]) == 2 and d["trips"] == []
    for m in d["modes"]:
        assert m["status"] == "ok"
        assert abs(m["main_harmonic_error_pct"]) <= 0.05
        for key in ("frequency_hz", "amplitude_mm", "achieved_amplitude_mm",
                    "static_error_pct", "thd_pct", "compensation_ratio", "duration_s"):
            assert key in m
    assert "[ 1/2]" in stderr and "compensate" in stderr  # progress display
    run_ = read_run(out)
    assert len(run_["modes"]) == 2 and run_["samples"] > 10000


def test_modal_run_with_fault_exit_1(capsys):
    code, stdout, _ = run(capsys, "modal", "run", "--fault", "lvdt-nan@3", "--json", "--quiet")
    assert code == 1
    d = json.loads(stdout)
    assert d["trips"][0]["kind"] == "lvdt-nan"
    assert d["modes"][0]["status"] == "tripped"
    assert all(m["status"] == "not-run" for m in d["modes"][1:])


@pytest.mark.parametrize("fault", ["bogus@1", "estop", "estop@-2"])
def test_bad_fault_spec_exit_2(fault):
    r = cli("modal", "run", "--fault", fault)
    assert r.returncode == 2 and "--fault" in r.stderr and "Traceback" not in r.stderr


def test_free_sine_and_step(capsys):
    code, out, _ = run(capsys, "free", "sine", "--frequency", "5", "--amplitude", "5",
                       "--duration", "6", "--compensator", "--json")
    assert code == 0
    d = json.loads(out)
    assert abs(d["main_harmonic_error_pct"]) < 0.05
    # a step is shaped to the limits (issue 11: a bare step always tripped at 5 m/s^2) ...
    code, out, _ = run(capsys, "free", "step", "--amplitude", "5", "--duration", "1", "--json")
    d = json.loads(out)
    assert code == 0 and d["trips"] == [] and abs(d["steady_state_error_pct"]) < 0.1
    # ... a no-load bench test raises the limit (Table 4.1 ran 50 mm steps): a faster step
    code, out, _ = run(capsys, "free", "step", "--amplitude", "5", "--duration", "1",
                       "--max-accel", "200", "--json")
    d = json.loads(out)
    assert code == 0 and d["rise_time_s"] > 0 and abs(d["steady_state_error_pct"]) < 0.1


def test_free_refuses_beyond_stroke():
    r = cli("free", "sine", "--frequency", "1", "--amplitude", "120")
    assert r.returncode == 2 and "stroke" in r.stderr


def test_export(capsys, tmp_path):
    p = tmp_path / "plan.txt"
    p.write_text("5 2\n")
    out = tmp_path / "r.h5"
    run(capsys, "modal", "run", str(p), "--out", str(out), "--quiet")
    code, stdout, _ = run(capsys, "export", str(out), "--csv", "--json")
    d = json.loads(stdout)
    assert code == 0 and d["samples"] > 0
    r = cli("export", str(tmp_path / "nope.h5"), "--csv")
    assert r.returncode == 2
