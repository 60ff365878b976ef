import json
import os
import shutil
import signal
import subprocess
import sys
import time

import h5py
import numpy as np
import pytest

from hydromodal.config import RigConfig
from hydromodal.errors import InputError
from hydromodal.rig.base import N_RECORD, RECORD_FIELDS
from hydromodal.runtime.controller import Controller
from hydromodal.runtime.csv_export import export_csv
from hydromodal.runtime.plan import parse_plan
from hydromodal.runtime.recorder import Recorder
from hydromodal.runtime.run_file import LAYOUT
from hydromodal.runtime.run_reader import read_run
from hydromodal.runtime.run_recovery import recover
from hydromodal.runtime.sequencer import Sequencer

#: the row of each record field in a raw block
ROW = {n: i for i, n in enumerate(RECORD_FIELDS)}


def _record_plan(path, faults=(), plan_text="3 5\n"):
    cfg = RigConfig()
    plan = parse_plan(plan_text, cfg)
    rec = Recorder(path, cfg, plan.text)
    ctl = Controller.on_twin(cfg, faults=list(faults), on_block=rec.append)
    rec.watch_events(ctl.events)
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


def test_sigkill_mid_test_leaves_a_file_any_reader_opens(tmp_path):
    """Killed 0.8 s after an E-stop: samples up to the kill, the trip event, plain open."""
    out = tmp_path / "killed.h5"
    plan = tmp_path / "plan.txt"
    plan.write_text("2 10\n3 5\n")
    proc = subprocess.Popen(
        [sys.executable, "-m", "hydromodal.cli", "modal", "run", str(plan), "--out", str(out),
         "--realtime", "--quiet", "--fault", "estop@3"],
        stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    # the file is readable while it is written (no lock, no SWMR): follow the test time
    seen = 0.0
    t0 = time.monotonic()
    while time.monotonic() - t0 < 120 and seen < 3.3:
        if out.exists():
            try:
                t = read_run(out, channels=["time"])["data"]["time"]
                seen = float(t[-1]) if t.size else 0.0
            except InputError:
                pass
        time.sleep(0.05)
    assert seen >= 3.3, "the recording did not reach 3.3 s"
    time.sleep(0.3)  # about 0.8 s after the E-stop
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait(timeout=10)
    assert proc.returncode == -signal.SIGKILL
    with h5py.File(out, "r") as f:  # plain open: no SWMR flag, no h5clear needed
        n = int(f.attrs["samples"])
        assert f["time"].shape[0] == n and f["feedback"].shape[0] == n
        assert f.attrs["complete"] == 0
        kinds = [k.decode() for k in f["events"]["kind"]]
    assert "estop" in kinds
    run = read_run(out)
    t = run["data"]["time"]
    trip = next(e for e in run["events"] if e["trip"])
    assert trip["kind"] == "estop" and trip["time_s"] == pytest.approx(3.0, abs=0.01)
    # everything up to (at most) the last flush before the kill is there
    assert t[-1] >= seen and t[-1] > trip["time_s"]
    assert np.all(np.diff(t) > 0)
    assert np.all(np.isfinite(run["data"]["feedback"]))


def _blocks(n_blocks, rows=N_RECORD, m=50, t0=0.0):
    rng = np.random.default_rng(1)
    out = []
    for k in range(n_blocks):
        b = rng.normal(size=(rows, m))
        b[ROW["time"]] = t0 + (k * m + np.arange(m)) / 5000.0
        b[ROW["manifold"]] = 1.0
        b[ROW["mode"]] = k % 2
        b[ROW["trip"]] = 0.0
        out.append(b)
    return out


def test_storage_types_chunks_and_filters(tmp_path):
    p = tmp_path / "r.h5"
    rec = Recorder(p, RigConfig(), chunk_samples=1000)
    blocks = _blocks(50)
    for b in blocks:
        rec.append(b)
    rec.close()
    full = np.concatenate(blocks, axis=1)
    with h5py.File(p, "r") as f:
        assert f.attrs["layout"] == LAYOUT and f.attrs["complete"] == 1
        assert f["time"].dtype == np.float64 and f["feedback"].dtype == np.float32
        assert f["manifold"].dtype == np.uint8 and f["trip"].dtype == np.uint8
        assert f["feedback"].chunks == (1000,)
        assert f["feedback"].compression == "gzip" and f["feedback"].shuffle
        assert f["time"].shape == (2500,)
        # written with direct chunk writes: HDF5's own gzip/shuffle reads them back
        assert np.array_equal(f["feedback"][:], full[2].astype(np.float32))
        assert np.array_equal(f["time"][:], full[ROW["time"]])
        assert np.array_equal(f["mode"][:], full[ROW["mode"]].astype(np.uint8))
    run = read_run(p)
    assert run["storage"]["feedback"] == "<f4" and run["data"]["feedback"].dtype == np.float64
    assert run["samples"] == 2500 and run["complete"]


def test_flush_makes_partial_chunks_visible_to_a_plain_reader(tmp_path):
    p = tmp_path / "r.h5"
    rec = Recorder(p, RigConfig(), chunk_samples=1000, flush_s=1e9)
    blocks = _blocks(50)
    for b in blocks[:25]:  # 1250 samples: one whole chunk and a partial one
        rec.append(b)
    rec.flush()
    # while the recorder is still open (in this process HDF5 shares the open file, hence
    # the same locking flag; another process opens it plainly, as the SIGKILL test does)
    with h5py.File(p, "r", locking=False) as f:
        assert f["time"].shape == (1250,) and f.attrs["samples"] == 1250
        assert np.array_equal(f["time"][:], np.concatenate(blocks[:25], axis=1)[ROW["time"]])
        assert f.attrs["complete"] == 0
    for b in blocks[25:]:
        rec.append(b)
    rec.close()
    run = read_run(p)
    assert np.array_equal(run["data"]["time"], np.concatenate(blocks, axis=1)[ROW["time"]])


def test_events_are_written_when_a_trip_arrives(tmp_path):
    from hydromodal.runtime.controller import Event

    p = tmp_path / "r.h5"
    rec = Recorder(p, RigConfig(), flush_s=1e9)
    events = []
    rec.watch_events(events)
    blocks = _blocks(4)
    rec.append(blocks[0])
    events.append(Event(0.01, "state", "CONTROL requested"))
    rec.append(blocks[1])
    events.append(Event(0.02, "estop", "emergency stop", trip=True))
    rec.append(blocks[2])
    with h5py.File(p, "r", locking=False) as f:  # before close: the trip is in the file
        assert [k.decode() for k in f["events"]["kind"]] == ["state", "estop"]
        assert f.attrs["samples"] == 150
    rec.add_events(events)  # what the CLI does at the end: no duplicates
    rec.close()
    assert [e["kind"] for e in read_run(p)["events"]] == ["state", "estop"]


def test_extra_channels_tables_and_attributes(tmp_path):
    p = tmp_path / "survey.h5"
    extra = ("force", "acc_mid", "acc_quarter")
    rec = Recorder(p, RigConfig(), extra_fields=extra, meta={"command": "ema run"})
    full = _blocks(3, rows=N_RECORD + len(extra))
    for b in full:
        rec.append(b)
    rec.append(_blocks(1, t0=0.03)[0])  # a block without the extra rows: NaN there
    rows = [{"point": 1, "frequency_hz": 2.5, "window": "hann", "ok": True,
             "accelerance": 1 + 2j},
            {"point": 2, "frequency_hz": 2.55, "window": "hann-long", "ok": False,
             "accelerance": -1j}]
    rec.add_table("survey_points", rows, attrs={"step_hz": 0.05, "sensors": list(extra[1:])})
    rec.add_table("survey_points", [{"point": 3, "frequency_hz": 2.6, "window": "x",
                                     "ok": True, "accelerance": 0j}])
    arr = np.array([(1, 0.5), (2, 0.25)], dtype=[("mode", "i4"), ("mac", "f8")])
    rec.add_table("mac", arr)
    rec.set_attrs(structure="footbridge", survey={"start_hz": 1.0, "stop_hz": 10.0})
    with pytest.raises(InputError, match="columns"):
        rec.add_table("mac", [{"other": 1}])
    rec.close()
    run = read_run(p)
    assert list(run["data"])[-3:] == list(extra)
    assert run["storage"]["force"] == "<f4"
    got = run["data"]["acc_mid"]
    assert np.array_equal(got[:150], np.concatenate(full, axis=1)[N_RECORD + 1]
                          .astype(np.float32))
    assert np.all(np.isnan(got[150:])) and got.size == 200
    units = json.loads(run["attrs"]["units"])
    assert units["force"] == "N" and units["acc_mid"] == "m/s^2"
    t = run["tables"]["survey_points"]
    assert [r["point"] for r in t] == [1, 2, 3]
    assert t[1]["window"] == "hann-long" and t[1]["ok"] == 0
    assert t[0]["accelerance_re"] == 1.0 and t[0]["accelerance_im"] == 2.0
    assert run["table_attrs"]["survey_points"]["step_hz"] == 0.05
    assert json.loads(run["table_attrs"]["survey_points"]["sensors"]) == ["acc_mid",
                                                                         "acc_quarter"]
    assert run["tables"]["mac"] == [{"mode": 1, "mac": 0.5}, {"mode": 2, "mac": 0.25}]
    assert run["attrs"]["structure"] == "footbridge"
    assert json.loads(run["attrs"]["survey"])["stop_hz"] == 10.0


def test_bad_files_are_one_line_errors(tmp_path):
    p = tmp_path / "run.h5"
    rec = Recorder(p, RigConfig(), chunk_samples=1000)
    for b in _blocks(60):
        rec.append(b)
    rec.close()
    cut = tmp_path / "cut.h5"
    cut.write_bytes(p.read_bytes()[: p.stat().st_size // 2])
    with pytest.raises(InputError, match="truncated"):
        read_run(cut)
    other = tmp_path / "other.h5"
    with h5py.File(other, "w") as f:
        f["signal"] = np.arange(10.0)
    with pytest.raises(InputError, match="not a hydromodal recording"):
        read_run(other)
    with h5py.File(other, "w") as f:
        f["time"] = np.zeros((3, 3))
    with pytest.raises(InputError, match="not a hydromodal recording"):
        read_run(other)
    empty = tmp_path / "empty.h5"
    empty.write_bytes(b"")
    with pytest.raises(InputError, match="not a readable"):
        read_run(empty)
    with pytest.raises(InputError, match="no such file"):
        read_run(tmp_path / "absent.h5")


def test_existing_recordings_are_kept(tmp_path):
    p = tmp_path / "r.h5"
    p.write_bytes(b"precious")
    with pytest.raises(InputError, match="--overwrite"):
        Recorder(p, RigConfig(), overwrite=False)
    assert p.read_bytes() == b"precious"
    (tmp_path / "file").write_text("x")
    with pytest.raises(InputError, match="not a folder"):
        Recorder(tmp_path / "file" / "r.h5", RigConfig())
    with pytest.raises(InputError, match="give a .csv"):
        export_csv(p, tmp_path / "out.h5")


def test_recover_clears_the_flag_of_an_old_swmr_file(tmp_path):
    p = tmp_path / "old.h5"
    code = (
        "import h5py, numpy as np, os, sys\n"
        "f = h5py.File(sys.argv[1], 'w', libver='latest')\n"
        "f.attrs['rate_hz'] = 5000.0\n"
        "d = f.create_dataset('time', shape=(0,), maxshape=(None,), chunks=(100,))\n"
        "f.swmr_mode = True\n"
        "d.resize((500,)); d[:] = np.arange(500) / 5000; d.flush(); f.flush()\n"
        "os._exit(0)\n")
    subprocess.run([sys.executable, "-c", code, str(p)], check=True)
    p.chmod(0o640)
    with pytest.raises(OSError):
        h5py.File(p, "r")
    with pytest.raises(InputError, match="hydromodal recover"):
        read_run(p)
    r = recover(p)
    assert p.stat().st_mode & 0o777 == 0o640  # the copy keeps the file's permissions
    assert r["flags_cleared"] and r["samples"] == 500
    with h5py.File(p, "r") as f:
        assert f["time"].shape == (500,)
    assert not recover(p)["flags_cleared"]  # idempotent


def test_export_is_exact_to_the_stored_precision(tmp_path):
    p = tmp_path / "run.h5"
    _record_plan(p)
    run = read_run(p)
    csv, _ = export_csv(p)
    table = np.loadtxt(csv, delimiter=",", skiprows=1)
    for j, name in enumerate(run["data"]):
        dt = np.dtype(run["storage"][name])
        assert np.array_equal(table[:, j].astype(dt), run["data"][name].astype(dt),
                              equal_nan=True), name


def test_structure_rig_channels_are_recorded_compactly(tmp_path):
    from hydromodal.control.params import Signal
    from hydromodal.plant.structure import load_structure
    from hydromodal.rig.simulated import SimulatedRig

    cfg = RigConfig()
    rig = SimulatedRig(cfg, structure=load_structure(None))
    p = tmp_path / "structure.h5"
    rec = Recorder(p, cfg, extra_fields=rig.extra_fields)
    ctl = Controller(cfg, rig=rig, on_block=rec.append)
    rec.watch_events(ctl.events)
    ctl.advance(0.1)
    ctl.start_motion()
    ctl.advance(0.3)
    ctl.set_signal(Signal("sine", 1e-3, 3.0))
    ctl.start_signal()
    ctl.start_capture()
    ctl.advance(1.0)
    data = ctl.stop_capture()
    ctl.shutdown()
    rec.close()
    run = read_run(p)
    assert set(rig.extra_fields) <= set(run["data"])
    assert all(run["storage"][n] == "<f4" for n in rig.extra_fields)
    t = run["data"]["time"]
    k = np.searchsorted(t, data["time"][0])
    for j, name in enumerate(rig.extra_fields):
        got = run["data"][name][k:k + data.shape[1]]
        assert np.array_equal(got, data.extra[j].astype(np.float32)), name
    with h5py.File(p, "r") as f:
        assert f[rig.extra_fields[-1]].compression == "gzip"
        assert f[rig.extra_fields[-1]].attrs["unit"] == "m/s^2"
        assert f["force"].attrs["unit"] == "N"


@pytest.mark.skipif(shutil.which("h5dump") is None, reason="h5dump (hdf5-tools) not installed")
def test_another_hdf5_library_reads_live_and_closed_files(tmp_path):
    """h5dump (the C tools, e.g. Debian's HDF5 1.10) reads the raw partial chunk of a file
    still being written, and the compressed file once closed."""
    p = tmp_path / "r.h5"
    rec = Recorder(p, RigConfig(), chunk_samples=1000, flush_s=1e9)
    blocks = _blocks(30)
    for b in blocks:
        rec.append(b)
    rec.flush()
    t = np.concatenate(blocks, axis=1)[ROW["time"]]

    def last_time():
        out = subprocess.run(["h5dump", "-d", "/time", "-s", str(t.size - 1), "-c", "1",
                              "-p", "-m", "%.17g", str(p)], capture_output=True, text=True,
                             check=True).stdout
        return float(out.split("DATA {")[1].split(":")[1].split()[0].rstrip(","))

    assert last_time() == t[-1]  # the raw partial chunk, written with the filter mask
    rec.close()
    assert last_time() == t[-1]
    out = subprocess.run(["h5dump", "-H", "-p", "-d", "/feedback", str(p)],
                         capture_output=True, text=True, check=True).stdout
    assert "SHUFFLE" in out and "DEFLATE" in out
