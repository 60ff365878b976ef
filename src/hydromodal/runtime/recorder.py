"""Recording to HDF5 (h5py), crash-safe.

Layout of a run file::

    /time, /reference, /feedback, /error, /command, /valve_current, /supply_pressure
    /feedback_raw, /manifold, /mode, /trip, /compensation_ratio          (SI units)
    /position, /velocity, /acceleration, /load_pressure    (simulated rig only: truth)
    /events   table: time_s, kind, message, value1, value2, trip
    /modes    table: index, frequency_hz, amplitude_m, start_s, dwell_start_s,
              dwell_end_s, end_s, achieved_amplitude_m, main_harmonic_error_pct,
              static_error_pct, thd_pct, compensation_ratio, status
    attributes: config (TOML), plan (text), rate_hz, created, software, units (JSON)

The file is written in SWMR mode (single writer, multiple readers) with every dataset
chunked and resizable, and flushed at least once a second: a process killed with SIGKILL
leaves a file that h5py opens, holding everything up to the last flush.
"""

from __future__ import annotations

import datetime as _dt
import json
import math
import time
from pathlib import Path

import h5py
import numpy as np

from hydromodal import __version__
from hydromodal.config import RigConfig
from hydromodal.errors import InputError
from hydromodal.rig.base import RECORD_FIELDS, RECORD_UNITS

EVENT_DTYPE = np.dtype([("time_s", "f8"), ("kind", "S32"), ("message", "S200"),
                        ("value1", "f8"), ("value2", "f8"), ("trip", "u1")])
MODE_DTYPE = np.dtype([
    ("index", "i4"), ("frequency_hz", "f8"), ("amplitude_m", "f8"), ("start_s", "f8"),
    ("dwell_start_s", "f8"), ("dwell_end_s", "f8"), ("end_s", "f8"),
    ("achieved_amplitude_m", "f8"), ("main_harmonic_error_pct", "f8"),
    ("static_error_pct", "f8"), ("thd_pct", "f8"), ("compensation_ratio", "f8"),
    ("status", "S16"),
])
CHUNK = 5000


class Recorder:
    """Append-only HDF5 recording of a run.

    Parameters
    ----------
    path
        File to create (refused if its folder does not exist).
    cfg
        Configuration stored as an attribute.
    plan_text
        The plan, stored verbatim.
    flush_s
        Longest wall time between two flushes.
    """

    def __init__(self, path: str | Path, cfg: RigConfig, plan_text: str = "",
                 flush_s: float = 1.0, meta: dict | None = None,
                 extra_fields: tuple[str, ...] = ()) -> None:
        self.path = Path(path)
        if not self.path.parent.exists():
            raise InputError(f"--out {path}: folder {self.path.parent} does not exist")
        if self.path.suffix.lower() not in (".h5", ".hdf5"):
            raise InputError(f"--out {path}: give an .h5 file name")
        self.f = h5py.File(self.path, "w", libver="latest")
        f = self.f
        f.attrs["config"] = cfg.to_toml()
        f.attrs["plan"] = plan_text
        f.attrs["rate_hz"] = cfg.controller.rate_hz
        f.attrs["created"] = _dt.datetime.now(_dt.UTC).isoformat()
        f.attrs["software"] = f"hydromodal {__version__}"
        f.attrs["units"] = json.dumps(dict(zip(RECORD_FIELDS, RECORD_UNITS, strict=True)))
        f.attrs["meta"] = json.dumps(meta or {})
        self.ds = {}
        for name, unit in zip(RECORD_FIELDS, RECORD_UNITS, strict=True):
            d = f.create_dataset(name, shape=(0,), maxshape=(None,), dtype="f8",
                                 chunks=(CHUNK,))
            d.attrs["unit"] = unit
            self.ds[name] = d
        self.extra = tuple(extra_fields)
        for name in self.extra:
            self.ds[name] = f.create_dataset(name, shape=(0,), maxshape=(None,), dtype="f8",
                                             chunks=(CHUNK,))
        self.events = f.create_dataset("events", shape=(0,), maxshape=(None,),
                                       dtype=EVENT_DTYPE, chunks=(64,))
        self.modes = f.create_dataset("modes", shape=(0,), maxshape=(None,),
                                      dtype=MODE_DTYPE, chunks=(64,))
        f.swmr_mode = True
        self.flush_s = flush_s
        self._last_flush = time.monotonic()
        self.n = 0

    def append(self, block: np.ndarray) -> None:
        """Append a block (rows as :data:`RECORD_FIELDS`)."""
        m = block.shape[1]
        if m == 0:
            return
        names = RECORD_FIELDS + self.extra if block.shape[0] > len(RECORD_FIELDS) else \
            RECORD_FIELDS
        for k, name in enumerate(names):
            d = self.ds[name]
            d.resize((self.n + m,))
            d[self.n:] = block[k]
        self.n += m
        if time.monotonic() - self._last_flush >= self.flush_s:
            self.flush()

    def add_events(self, events) -> None:
        """Append events (``runtime.controller.Event``)."""
        if not events:
            return
        rows = np.array([(e.time_s, e.kind.encode()[:32], e.message.encode()[:200],
                          e.value1, e.value2, int(e.trip)) for e in events], dtype=EVENT_DTYPE)
        k = self.events.shape[0]
        self.events.resize((k + len(rows),))
        self.events[k:] = rows
        self.events.flush()

    def add_mode(self, row: dict) -> None:
        """Append one mode's boundaries and results."""
        rec = np.zeros(1, dtype=MODE_DTYPE)
        for name in MODE_DTYPE.names:
            v = row.get(name, math.nan if MODE_DTYPE[name].kind == "f" else 0)
            rec[name] = v.encode()[:16] if isinstance(v, str) else v
        k = self.modes.shape[0]
        self.modes.resize((k + 1,))
        self.modes[k:] = rec
        self.modes.flush()

    def flush(self) -> None:
        """Make everything appended so far durable and visible to readers."""
        for d in self.ds.values():
            d.flush()
        self.events.flush()
        self.modes.flush()
        self.f.flush()
        self._last_flush = time.monotonic()

    def close(self) -> None:
        """Flush and close."""
        if self.f.id.valid:
            self.flush()
            self.f.close()


def read_run(path: str | Path) -> dict:
    """Load a run file (complete or cut short) into plain arrays and lists."""
    p = Path(path)
    try:
        f = h5py.File(p, "r", libver="latest", swmr=True)
    except OSError as exc:
        raise InputError(f"{p}: not a readable hydromodal HDF5 file ({exc})") from None
    with f:
        if "time" not in f:
            raise InputError(f"{p}: not a hydromodal recording (no /time dataset)")
        n = min(f[name].shape[0] for name in RECORD_FIELDS if name in f)
        data = {name: f[name][:n] for name in RECORD_FIELDS if name in f}
        events = [{"time_s": float(r["time_s"]), "kind": r["kind"].decode(),
                   "message": r["message"].decode(), "value1": float(r["value1"]),
                   "value2": float(r["value2"]), "trip": bool(r["trip"])}
                  for r in f["events"][:]] if "events" in f else []
        modes = [{k: (r[k].decode() if isinstance(r[k], bytes) else r[k].item())
                  for k in MODE_DTYPE.names} for r in f["modes"][:]] if "modes" in f else []
        attrs = {k: (v.decode() if isinstance(v, bytes) else v) for k, v in f.attrs.items()}
    return {"data": data, "events": events, "modes": modes, "attrs": attrs, "samples": n}


def export_csv(path: str | Path, out: str | Path | None = None) -> tuple[Path, Path]:
    """Write ``RUN.csv`` (samples) and ``RUN-events.csv`` next to it (or at ``out``)."""
    run = read_run(path)
    src = Path(path)
    out_p = Path(out) if out else src.with_suffix(".csv")
    if not out_p.parent.exists():
        raise InputError(f"--out {out_p}: folder does not exist")
    units = json.loads(run["attrs"].get("units", "{}"))
    names = list(run["data"])
    cols = np.column_stack([run["data"][n] for n in names]) if names else np.empty((0, 0))
    header = ",".join(f"{n}_{units.get(n, '').replace('/', '_per_').replace('^', '')}"
                      for n in names)
    np.savetxt(out_p, cols, delimiter=",", header=header, comments="", fmt="%.9g")
    ev_p = out_p.with_name(out_p.stem + "-events.csv")
    with open(ev_p, "w") as fh:
        fh.write("time_s,kind,trip,value1,value2,message\n")
        for e in run["events"]:
            msg = e["message"].replace('"', "'")
            fh.write(f'{e["time_s"]:.6f},{e["kind"]},{int(e["trip"])},{e["value1"]:.9g},'
                     f'{e["value2"]:.9g},"{msg}"\n')
    return out_p, ev_p
