import json
import subprocess
import sys

import numpy as np
import pytest

from hydromodal.cli import main
from hydromodal.runtime.run_reader import read_run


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


# ---- nothing lost, nothing hangs (issue 11) ------------------------------------------------
def _recording(tmp_path, name="r.h5"):
    p = tmp_path / "plan.txt"
    p.write_text("5 2\n")
    out = tmp_path / name
    r = cli("modal", "run", str(p), "--out", str(out), "--quiet")
    assert r.returncode == 0, r.stderr
    return p, out


def _one_line_error(r):
    assert r.returncode == 2, r.stderr
    assert "Traceback" not in r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("hydromodal: error:"), r.stderr


@pytest.mark.parametrize("fault", ["bogus@1", "estop@abc"])
def test_bad_fault_leaves_an_existing_recording_untouched(tmp_path, fault):
    plan, out = _recording(tmp_path)
    before = out.read_bytes()
    for extra in ((), ("--overwrite",)):
        r = cli("modal", "run", str(plan), "--out", str(out), "--fault", fault, *extra)
        _one_line_error(r)
        assert "--fault" in r.stderr
        assert out.read_bytes() == before


def test_existing_recording_needs_overwrite(tmp_path):
    plan, out = _recording(tmp_path)
    before = out.read_bytes()
    r = cli("modal", "run", str(plan), "--out", str(out), "--quiet")
    _one_line_error(r)
    assert "--overwrite" in r.stderr and out.read_bytes() == before
    r = cli("free", "sine", "--frequency", "2", "--amplitude", "1", "--duration", "0.5",
            "--out", str(out))
    _one_line_error(r)
    assert out.read_bytes() == before
    r = cli("modal", "run", str(plan), "--out", str(out), "--quiet", "--overwrite")
    assert r.returncode == 0 and out.read_bytes() != before


def test_export_never_replaces_a_recording(tmp_path):
    _, out = _recording(tmp_path)
    other = tmp_path / "other.h5"
    other.write_bytes(out.read_bytes())
    before = out.read_bytes()
    for target in (out, other, tmp_path / "x.txt"):
        r = cli("export", str(out), "--csv", "--out", str(target))
        _one_line_error(r)
    assert out.read_bytes() == before and other.read_bytes() == before


def test_truncated_foreign_and_misplaced_files_are_one_line_errors(tmp_path):
    plan, out = _recording(tmp_path)
    cut = tmp_path / "cut.h5"
    cut.write_bytes(out.read_bytes()[: out.stat().st_size // 3])
    # a hang guard, not a timing test: the old SWMR reader looped for > 10 minutes here
    for argv in (("export", str(cut), "--csv"), ("frf", "--from", str(cut), "--frequency", "5")):
        r = subprocess.run([sys.executable, "-m", "hydromodal.cli", *argv], capture_output=True,
                           text=True, timeout=120)
        _one_line_error(r)
        assert "truncated" in r.stderr
    foreign = tmp_path / "foreign.h5"
    import h5py

    with h5py.File(foreign, "w") as f:
        f["data"] = [1.0, 2.0]
    r = cli("export", str(foreign), "--csv")
    _one_line_error(r)
    assert "not a hydromodal recording" in r.stderr
    afile = tmp_path / "afile"
    afile.write_text("x")
    for argv in (("export", str(out), "--csv", "--out", str(afile / "x.csv")),
                 ("modal", "run", str(plan), "--out", str(afile / "x.h5")),
                 ("modal", "run", str(plan), "--out", str(tmp_path / "nope" / "x.h5"))):
        r = cli(*argv)
        _one_line_error(r)
    assert not (tmp_path / "nope").exists()


def test_trip_at_the_end_keeps_a_second_after_it(tmp_path):
    p = tmp_path / "plan.txt"
    p.write_text("5 2\n")
    d = json.loads(cli("modal", "run", str(p), "--json", "--quiet").stdout)
    t_trip = round(d["simulated_s"] - 0.06, 2)  # during the shutdown after the last mode
    out = tmp_path / "end.h5"
    r = cli("modal", "run", str(p), "--out", str(out), "--quiet", "--fault", f"estop@{t_trip}")
    assert r.returncode == 1
    run = read_run(out)
    trip = next(e for e in run["events"] if e["trip"])
    t = run["data"]["time"]
    assert trip["time_s"] == pytest.approx(t_trip, abs=1e-3)
    assert t[-1] - trip["time_s"] >= 1.0
    after = run["data"]["manifold"][t > trip["time_s"] + 0.5]
    assert after.size and np.all(after == 0.0)  # the manifold closure is in the file


def test_recover_command(tmp_path):
    _, out = _recording(tmp_path)
    r = cli("recover", str(out), "--json")
    assert r.returncode == 0 and not json.loads(r.stdout)["flags_cleared"]
    _one_line_error(cli("recover", str(tmp_path / "absent.h5")))


def test_parser_imports_nothing_heavy():
    code = ("import sys\n"
            "from hydromodal.cli import build_parser\n"
            "build_parser().format_help()\n"
            "heavy = ('numpy', 'numba', 'scipy', 'h5py', 'matplotlib', 'control',\n"
            "         'hydromodal.runtime.controller')\n"
            "print(','.join(m for m in heavy if m in sys.modules))\n")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert r.returncode == 0 and r.stdout.strip() == "", r.stdout


def test_fault_names_for_help_match_the_runtime():
    from hydromodal.faults import FAULT_KINDS as light
    from hydromodal.runtime.faults import FAULT_KINDS

    assert light == FAULT_KINDS


@pytest.mark.parametrize("argv", [
    ("simulate", "step", "--amplitude", "5", "--out", "{f}/x.csv"),
    ("simulate", "step", "--amplitude", "5", "--plot", "{f}/x.png"),
    ("model", "--plot", "{f}/x.png"),
    ("ema", "run", "--out", "{f}/sub", "--range", "2:3"),
    ("tune", "--out", "{f}/sub", "--freqs", "2:3:1"),
    ("serve", "--runs-dir", "{f}/sub"),
    ("free", "sine", "--frequency", "2", "--amplitude", "1", "--out", "{f}/x.h5"),
])
def test_outputs_under_a_file_are_one_line_errors(tmp_path, argv):
    afile = tmp_path / "afile"
    afile.write_text("x")
    r = subprocess.run([sys.executable, "-m", "hydromodal.cli",
                        *[a.format(f=afile) for a in argv]],
                       capture_output=True, text=True, timeout=300)
    _one_line_error(r)
    assert "not a folder" in r.stderr and afile.read_text() == "x"


def test_unwritable_folders_are_refused(tmp_path, monkeypatch):
    import os

    from hydromodal.errors import InputError
    from hydromodal.paths import check_output, check_output_dir

    monkeypatch.setattr(os, "access", lambda *a, **k: False)  # root ignores chmod
    with pytest.raises(InputError, match="not writable"):
        check_output(tmp_path / "r.h5")
    with pytest.raises(InputError, match="not writable"):
        check_output_dir(tmp_path / "new" / "sub")


def test_a_mode_that_times_out_exits_3(capsys, tmp_path):
    """The plan ran without a trip, but a mode's compensator did not converge in time:
    the results are not all usable, so the exit status says so (0 only when all are ok)."""
    cfg = tmp_path / "slow-comp.toml"
    cfg.write_text("[compensator]\ncycles_per_update = 50\n"
                   "[sequencer]\ncompensate_timeout_s = 1.0\n")
    plan = tmp_path / "one.txt"
    plan.write_text("2 10\n")
    rc = main(["modal", "run", str(plan), "--config", str(cfg), "--json"])
    out = json.loads(capsys.readouterr().out)
    assert [m["status"] for m in out["modes"]] == ["timeout"]
    assert rc == 3
