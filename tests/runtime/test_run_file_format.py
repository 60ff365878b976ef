"""The run file's format does not change under the recorder's refactorings (issue 21).

``data/run-2.h5`` was written by the recorder of layout ``hydromodal-run-2`` before it was
split into writer, filters, reader, exporter and recovery (model-notes §38.1).  The
reader must give back what it holds, and today's writer must write the same file: the
same datasets, types, chunks, filters, attributes and bytes of data.  Regenerate it only
when the layout changes on purpose (and name the new layout):
``PYTHONPATH=src python tests/runtime/test_run_file_format.py``.
"""

from __future__ import annotations

import json
import subprocess
import sys
import tomllib
from pathlib import Path

import h5py
import numpy as np
import pytest

from hydromodal.config import RigConfig, config_from_dict
from hydromodal.errors import InputError
from hydromodal.rig.base import RECORD_FIELDS
from hydromodal.runtime import recorder
from hydromodal.runtime.events import Event
from hydromodal.runtime.recorder import Recorder
from hydromodal.runtime.run_file import LAYOUT
from hydromodal.runtime.run_reader import RunData, read_run
from hydromodal.runtime.run_recovery import recover

FIXTURE = Path(__file__).parent / "data" / "run-2.h5"
EXTRA = ("force", "acc_s1")
N = 1000
#: attributes that differ between two writes of the same run (the configuration's TOML
#: follows today's defaults: it is checked to load, not compared)
VOLATILE = {"created", "software", "config"}


def fixture_block(n: int = N) -> np.ndarray:
    """The fixture's samples: rows RECORD_FIELDS + EXTRA, every stored type exercised."""
    t = np.arange(n) / 5000.0
    rows = [t] + [np.sin(2 * np.pi * (k + 1) * t) * 10.0 ** (-(k % 4))
                  for k in range(len(RECORD_FIELDS) + len(EXTRA) - 1)]
    block = np.array(rows)
    for name in ("manifold", "mode", "trip"):
        block[RECORD_FIELDS.index(name)] = (np.arange(n) // 300) % 3
    return block


def write_fixture(out: str | Path) -> None:
    rec = Recorder(out, RigConfig(), "3 5\n", extra_fields=EXTRA, threads=False)
    rec.add_events([Event(0.01, "manifold", "manifold open", 1.0),
                    Event(0.15, "trip", "over travel", 0.2, 0.15, trip=True)])
    rec.append(fixture_block())
    rec.add_mode({"index": 0, "frequency_hz": 3.0, "amplitude_m": 0.005, "start_s": 0.0,
                  "dwell_start_s": 0.05, "dwell_end_s": 0.15, "end_s": 0.19,
                  "achieved_amplitude_m": 0.00498, "status": "ok"})
    rec.add_table("points", [{"name": "a", "n": 1, "ok": True, "h": 1 + 2j, "x": 0.5},
                             {"name": "bb", "n": 2, "ok": False, "h": 3 - 1j, "x": None}],
                  attrs={"window": "hann", "levels": [1, 2]})
    rec.set_attrs(structure="footbridge", sensors=["s1"])
    rec.close()


def _describe(path: Path) -> dict:
    """Everything of a file that a reader can see, but the volatile attributes."""
    out = {"attrs": {k: v for k, v in h5py.File(path, "r").attrs.items()
                     if k not in VOLATILE}}
    with h5py.File(path, "r") as f:
        def visit(name, obj):
            if isinstance(obj, h5py.Dataset):
                out[name] = (obj.dtype.str if obj.dtype.names is None else obj.dtype.descr,
                             obj.shape, obj.maxshape, obj.chunks, obj.compression,
                             obj.compression_opts, obj.shuffle, dict(obj.attrs),
                             obj[()].tobytes())
        f.visititems(visit)
    return out


def test_the_old_file_reads_back_what_it_holds():
    run = read_run(FIXTURE)
    block = fixture_block()
    assert run["attrs"]["layout"] == LAYOUT and run["complete"] and run["samples"] == N
    names = RECORD_FIELDS + EXTRA
    assert list(run["data"]) == list(names)
    for i, name in enumerate(names):
        want = block[i].astype(run["storage"][name]).astype(np.float64)
        np.testing.assert_array_equal(run["data"][name], want, err_msg=name)
    assert run["storage"]["time"] == "<f8" and run["storage"]["trip"] == "|u1"
    assert run["storage"]["acc_s1"] == "<f4"
    assert json.loads(run["attrs"]["units"])["acc_s1"] == "m/s^2"
    assert [e["kind"] for e in run["events"]] == ["manifold", "trip"]
    assert run["events"][1]["trip"] and run["events"][1]["value2"] == 0.15
    assert np.isnan(run["events"][0]["value2"])
    (mode,) = run["modes"]
    assert mode["status"] == "ok" and mode["frequency_hz"] == 3.0
    assert np.isnan(mode["thd_pct"])
    pts = run["tables"]["points"]
    assert [p["name"] for p in pts] == ["a", "bb"] and pts[1]["h_im"] == -1.0
    assert pts[0]["ok"] == 1 and pts[1]["n"] == 2 and np.isnan(pts[1]["x"])
    assert run["table_attrs"]["points"] == {"window": "hann", "levels": "[1, 2]"}
    assert run["attrs"]["structure"] == "footbridge"
    cfg = config_from_dict(tomllib.loads(run["attrs"]["config"]), str(FIXTURE))
    assert cfg.controller.rate_hz == run["attrs"]["rate_hz"] == 5000.0
    assert json.loads(run["attrs"]["sensors"]) == ["s1"]


def test_todays_writer_writes_the_same_file(tmp_path):
    new = tmp_path / "run.h5"
    write_fixture(new)
    old_d, new_d = _describe(FIXTURE), _describe(new)
    assert sorted(old_d) == sorted(new_d)
    for key in old_d:
        assert old_d[key] == new_d[key], key


def test_a_file_of_the_first_layout_is_recovered_and_read(tmp_path):
    """hydromodal < 0.2 wrote float64 channels in SWMR mode, without the ``channels`` and
    ``samples`` attributes; killed, it left the superblock's write flags set."""
    p = tmp_path / "old.h5"
    code = (
        "import h5py, numpy as np, os, sys\n"
        "f = h5py.File(sys.argv[1], 'w', libver='latest')\n"
        "f.attrs['rate_hz'] = 5000.0; f.attrs['config'] = ''; f.attrs['plan'] = '3 5'\n"
        "for name in sys.argv[2:]:\n"
        "    f.create_dataset(name, shape=(0,), maxshape=(None,), dtype='f8', chunks=(5000,))\n"
        "ev = np.dtype([('time_s', 'f8'), ('kind', 'S32'), ('message', 'S200'),"
        " ('value1', 'f8'), ('value2', 'f8'), ('trip', 'u1')])\n"
        "e = f.create_dataset('events', shape=(0,), maxshape=(None,), dtype=ev, chunks=(64,))\n"
        "f.swmr_mode = True\n"
        "for name in sys.argv[2:]:\n"
        "    d = f[name]; d.resize((700,)); d[:] = np.arange(700) / 5000; d.flush()\n"
        "e.resize((1,)); e[0] = (0.1, b'trip', b'over travel', 1.0, 2.0, 1); e.flush()\n"
        "f.flush()\n"
        "os._exit(0)\n")
    subprocess.run([sys.executable, "-c", code, str(p), *RECORD_FIELDS], check=True)
    r = recover(p)
    assert r["flags_cleared"] and r["samples"] == 700
    run = read_run(p)
    assert list(run["data"]) == list(RECORD_FIELDS)
    np.testing.assert_array_equal(run["data"]["time"], np.arange(700) / 5000)
    assert run["events"][0]["kind"] == "trip" and run["events"][0]["trip"]
    with h5py.File(p, "r") as f:  # any reader opens it now
        assert f.attrs["plan"] == "3 5"


def test_a_file_left_open_without_swmr_is_not_touched(tmp_path):
    """The flag without SWMR was never hydromodal's: refused by name, the file unchanged."""
    p = tmp_path / "other.h5"
    with h5py.File(p, "w", libver="latest") as f:
        f["time"] = np.arange(3.0)
    raw = bytearray(p.read_bytes())
    assert raw[8] == 3  # a version-3 superblock
    raw[11] = 0x01
    p.write_bytes(bytes(raw))
    with pytest.raises(InputError, match="without SWMR"):
        recover(p)
    assert p.read_bytes() == bytes(raw)


def test_the_reader_returns_a_record_that_still_reads_as_the_old_dict():
    run = read_run(FIXTURE, channels=["feedback"])
    assert isinstance(run, RunData) and run.rate_hz == 5000.0 and run.path == FIXTURE
    assert list(run.data) == ["time", "feedback"] and run["data"] is run.data
    assert run["samples"] == run.samples == N and "events" in run and "nope" not in run
    assert run.get("complete") is True and run.get("nope", 3) == 3
    with pytest.raises(KeyError):
        run["nope"]


def test_the_recorder_module_is_the_writer_alone():
    """The reader, exporter, recovery and layout live in their own modules only (their
    callers import them from there, model-notes §38.7): the recorder module holds the
    writer and re-exports nothing."""
    assert recorder.__all__ == ["Recorder"]
    for name in ("read_run", "export_csv", "recover"):
        assert not hasattr(recorder, name), name


if __name__ == "__main__":
    write_fixture(FIXTURE)
