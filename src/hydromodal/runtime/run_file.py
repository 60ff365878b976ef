"""The run file's layout: what a recording holds and how each channel is stored.

Layout of a run file (``layout`` attribute ``hydromodal-run-2``)::

    /time                                                   float64 [s]
    /reference, /feedback, /feedback_raw, /error, /command, /valve_current,
    /supply_pressure, /compensation_ratio                   float32 (SI units)
    /manifold, /mode, /trip                                 uint8 (0/1, trip code)
    /position, /velocity, /acceleration, /load_pressure     float32 (simulated truth)
    /<extra channel>      float32, e.g. /force, /acc_<sensor> of the structure rig
    /events   table: time_s, kind, message, value1, value2, trip
    /modes    table: index, frequency_hz, amplitude_m, start_s, dwell_start_s,
              dwell_end_s, end_s, achieved_amplitude_m, main_harmonic_error_pct,
              static_error_pct, thd_pct, compensation_ratio, status
    /tables/<name>        tables added with ``Recorder.add_table``
    attributes: config (TOML), plan (text), rate_hz, created, software, units (JSON),
              meta (JSON), layout, samples (committed samples), complete (0 while
              recording or after a crash, 1 once closed), channels (JSON: name -> dtype)

Every channel is a 1-D dataset of the same length, chunked along time
(:data:`CHUNK_SAMPLES` samples).  Files of the first layout (hydromodal < 0.2: float64
channels written in SWMR mode, no ``channels``/``samples`` attributes) read as well.

The jobs around the file are one module each: the writer
(:mod:`hydromodal.runtime.recorder`), its filter pipeline
(:mod:`hydromodal.runtime.chunk_filters`), the reader (:mod:`hydromodal.runtime.run_reader`),
the CSV exporter (:mod:`hydromodal.runtime.csv_export`) and the recovery of a file left by
a killed SWMR writer (:mod:`hydromodal.runtime.run_recovery`).
"""

from __future__ import annotations

import numpy as np

EVENT_DTYPE = np.dtype([("time_s", "f8"), ("kind", "S32"), ("message", "S200"),
                        ("value1", "f8"), ("value2", "f8"), ("trip", "u1")])
MODE_DTYPE = np.dtype([
    ("index", "i4"), ("frequency_hz", "f8"), ("amplitude_m", "f8"), ("start_s", "f8"),
    ("dwell_start_s", "f8"), ("dwell_end_s", "f8"), ("end_s", "f8"),
    ("achieved_amplitude_m", "f8"), ("main_harmonic_error_pct", "f8"),
    ("static_error_pct", "f8"), ("thd_pct", "f8"), ("compensation_ratio", "f8"),
    ("status", "S16"),
])
#: Samples per HDF5 chunk along time (chosen by measurement: 2^16 compresses the Table 2.3
#: run 3.8x in float32 against 3.2x for 2^14 and 2.2x for 2^12).
CHUNK_SAMPLES = 65536
#: Storage type of each standard channel (all others, extra channels included: float32).
STORAGE = {"time": "f8", "manifold": "u1", "mode": "u1", "trip": "u1"}
LAYOUT = "hydromodal-run-2"
#: Units of the structure rig's extra channels (by name prefix).
EXTRA_UNITS = {"force": "N", "acc_": "m/s^2"}


def storage_dtype(name: str) -> np.dtype:
    """The stored type of channel ``name``."""
    return np.dtype(STORAGE.get(name, "f4"))


def extra_unit(name: str) -> str:
    """The unit of an extra channel, from its name's prefix (``""`` if none fits)."""
    for prefix, unit in EXTRA_UNITS.items():
        if name.startswith(prefix):
            return unit
    return ""


def decode(v) -> str:
    """A stored string (bytes) as text."""
    return v.decode("utf-8", "replace") if isinstance(v, bytes) else str(v)


def first_line(exc: BaseException) -> str:
    """The first line of an HDF5 error, for a one-line message."""
    text = str(exc).strip().splitlines()
    return text[0] if text else type(exc).__name__
