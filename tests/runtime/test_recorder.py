import os
import signal
import subprocess
import sys
import time

import h5py
import numpy as np
import pytest

from hydromodal.config import RigConfig
from hydromodal.errors import InputError
from hydromodal.runtime.controller import Controller
from hydromodal.runtime.plan import parse_plan
from hydromodal.runtime.recorder import Recorder, export_csv, read_run
from hydromodal.runtime.sequencer import Sequencer


def _record_plan(path, faults=(), plan_text="3 5\n"):
    cfg = RigConfig()
    plan = parse_plan(plan_text, cfg)
    rec = Recorder(path, cfg, plan.text)
    ctl = Controller(cfg, faults=list(faults), on_block=rec.append)
    ctl.advance(0.1)
    ctl.start_motion()
    ctl.advance(0.3)
    Sequencer(ctl, on_mode=lambda r: rec.add_mode(r.recorder_row())).run(plan)
    if not ctl.tripped:
        ctl.shutdown()
    rec.add_events(ctl.events)
    rec.close()
    return ctl


def test_layout_units_attributes_and_modes(tmp_path):
    p = tmp_path / "run.h5"
    ctl = _record_plan(p)
    with h5py.File(p, "r") as f:
        for name in ("time", "reference", "feedback", "error", "command", "valve_current",
                     "supply_pressure"):
            assert f[name].shape == f["time"].shape
            assert f[name].chunks is not None
        assert f["feedback"].attrs["unit"] == "m"
        assert f["supply_pressure"].attrs["unit"] == "Pa"
        assert "[controller]" in f.attrs["config"]
        assert f.attrs["plan"].startswith("3 5")
        t = f["time"][:]
        assert np.all(np.diff(t) > 0)
        assert t[-1] == pytest.approx(ctl.time_s - 1 / 5000, abs=1e-9)
        modes = f["modes"][:]
        assert len(modes) == 1 and modes[0]["status"] == b"ok"
        assert modes[0]["frequency_hz"] == 3.0
        assert modes[0]["dwell_start_s"] < modes[0]["dwell_end_s"] <= modes[0]["end_s"]
        assert abs(modes[0]["main_harmonic_error_pct"]) < 0.05
        kinds = [k.decode() for k in f["events"]["kind"]]
        assert "state" in kinds and "manifold" in kinds


def test_trip_is_recorded_and_recording_continues_one_second(tmp_path):
    p = tmp_path / "trip.h5"
    _record_plan(p, faults=[("estop", 2.0)])
    run = read_run(p)
    trips = [e for e in run["events"] if e["trip"]]
    assert trips and trips[0]["kind"] == "estop"
    t = run["data"]["time"]
    assert t[-1] - trips[0]["time_s"] >= 1.0
    k = np.searchsorted(t, trips[0]["time_s"])
    assert np.all(run["data"]["command"][k:] == 0.0)
    assert run["modes"][0]["status"] == "tripped"


def test_export_csv(tmp_path):
    p = tmp_path / "run.h5"
    _record_plan(p)
    samples, events = export_csv(p)
    head = samples.read_text().splitlines()[:2]
    assert head[0].startswith("time_s,reference_m,feedback_m")
    assert len(samples.read_text().splitlines()) == read_run(p)["samples"] + 1
    assert "kind" in events.read_text().splitlines()[0]


def test_refuses_bad_paths(tmp_path):
    with pytest.raises(InputError, match="does not exist"):
        Recorder(tmp_path / "nope" / "r.h5", RigConfig())
    with pytest.raises(InputError, match=".h5"):
        Recorder(tmp_path / "r.csv", RigConfig())
    (tmp_path / "junk.h5").write_text("not hdf5")
    with pytest.raises(InputError, match="not a readable"):
        read_run(tmp_path / "junk.h5")


def test_sigkill_mid_test_leaves_a_readable_file(tmp_path):
    out = tmp_path / "killed.h5"
    plan = tmp_path / "plan.txt"
    plan.write_text("2 10\n3 5\n")
    proc = subprocess.Popen(
        [sys.executable, "-m", "hydromodal.cli", "modal", "run", str(plan), "--out", str(out),
         "--realtime", "--quiet"],
        stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    # wait until recording has visibly started, then let it run a little longer
    t0 = time.monotonic()
    while time.monotonic() - t0 < 60:
        if out.exists():
            try:
                if read_run(out)["samples"] > 5000:
                    break
            except InputError:
                pass
        time.sleep(0.2)
    time.sleep(2.5)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait(timeout=10)
    assert proc.returncode == -signal.SIGKILL
    run = read_run(out)
    t = run["data"]["time"]
    # everything but (at most) the last second of a >= 3 s recording is there
    assert t.size > 5000 and t[-1] > 2.0
    assert np.all(np.diff(t) > 0)
    assert np.all(np.isfinite(run["data"]["feedback"]))
