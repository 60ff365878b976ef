"""Recording to HDF5 (h5py): chunked, compact, crash-safe, readable everywhere.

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
    /tables/<name>        tables added with :meth:`Recorder.add_table`
    attributes: config (TOML), plan (text), rate_hz, created, software, units (JSON),
              meta (JSON), layout, samples (committed samples), complete (0 while
              recording or after a crash, 1 once closed), channels (JSON: name -> dtype)

Every channel is a 1-D dataset of the same length, chunked along time
(:data:`CHUNK_SAMPLES` samples, 13 s at 5 kHz) and stored with the byte-shuffle and
deflate (gzip, level 1) filters that every HDF5 reader has built in (h5py, HDFView,
MATLAB ``h5read``, h5dump); the compression runs in a worker thread and the chunks are
written whole.  The other filters (:data:`FILTERS`) are for comparison
(``benchmarks/bench_recording.py``); ``lzf`` is readable by h5py only, ``zstd`` and
``blosc-lz4`` need the ``hdf5plugin`` filters (or ``HDF5_PLUGIN_PATH``) in every reader.

Crash safety.  Blocks are buffered in memory and written at most every ``flush_s`` of
wall time (0.5 s): complete chunks compressed, the incomplete last chunk raw (HDF5's
per-chunk filter mask says so; every reader understands it), then the file is flushed.
The file uses the oldest superblock (no "file open for write" flag) and no SWMR, so a
process killed with SIGKILL leaves a file that any HDF5 reader opens, holding
everything up to the last flush (at most ``flush_s`` lost).  Events are written at every
flush, and at once when a trip arrives.  Files left by older versions (SWMR, flag set)
are fixed with ``hydromodal recover FILE`` (:func:`recover`).

Reading.  :func:`read_run` is the one reader (``export``, ``frf --from``, the tests): it
returns float64 arrays for every channel, the events, modes and tables.
"""

from __future__ import annotations

import datetime as _dt
import json
import math
import os
import struct
import time
import zlib
from collections.abc import Mapping, Sequence
from concurrent.futures import Future, ThreadPoolExecutor
from pathlib import Path

import h5py
import numpy as np

from hydromodal import __version__
from hydromodal.config import RigConfig
from hydromodal.errors import InputError
from hydromodal.paths import HDF5_SIGNATURE as _HDF5_SIGNATURE
from hydromodal.paths import OutputLock, check_output, is_hdf5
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
#: Samples per HDF5 chunk along time (chosen by measurement: 2^16 compresses the Table 2.3
#: run 3.8x in float32 against 3.2x for 2^14 and 2.2x for 2^12).
CHUNK_SAMPLES = 65536
#: Storage type of each standard channel (all others, extra channels included: float32).
STORAGE = {"time": "f8", "manifold": "u1", "mode": "u1", "trip": "u1"}
FILTERS = ("gzip", "lzf", "zstd", "blosc-lz4", "none")
LAYOUT = "hydromodal-run-2"
#: Units of the structure rig's extra channels (by name prefix).
EXTRA_UNITS = {"force": "N", "acc_": "m/s^2"}
__all__ = ["Recorder", "read_run", "export_csv", "recover", "check_output", "is_hdf5"]


def storage_dtype(name: str) -> np.dtype:
    """The stored type of channel ``name``."""
    return np.dtype(STORAGE.get(name, "f4"))


def _extra_unit(name: str) -> str:
    for prefix, unit in EXTRA_UNITS.items():
        if name.startswith(prefix):
            return unit
    return ""


def _filter_kwargs(compression: str) -> dict:
    if compression == "gzip":
        return {"compression": "gzip", "compression_opts": 1, "shuffle": True}
    if compression == "lzf":
        return {"compression": "lzf", "shuffle": True}
    if compression in ("zstd", "blosc-lz4"):
        try:
            import hdf5plugin
        except ImportError:
            raise InputError(f"compression {compression!r} needs the hdf5plugin package "
                             "(pip install hdf5plugin)") from None
        if compression == "zstd":
            return {**hdf5plugin.Zstd(clevel=1), "shuffle": True}
        return dict(hdf5plugin.Blosc(cname="lz4", clevel=5, shuffle=hdf5plugin.Blosc.SHUFFLE))
    if compression == "none":
        return {}
    raise InputError(f"compression {compression!r}: use one of {', '.join(FILTERS)}")


try:  # Intel ISA-L: the same zlib stream 4-6x faster than zlib level 1 (measured)
    from isal.isal_zlib import compress as _isal_compress

    def _deflate(data: bytes) -> bytes:
        return _isal_compress(data, 0)
except ImportError:  # pragma: no cover - isal is a dependency; zlib is the fallback
    def _deflate(data: bytes) -> bytes:
        return zlib.compress(data, 1)


def _shuffle_deflate(raw: np.ndarray) -> bytes:
    """HDF5 shuffle + deflate of one chunk (a zlib stream any inflater reads; the
    compressor releases the GIL)."""
    b = raw.view(np.uint8)
    if raw.dtype.itemsize > 1:
        b = b.reshape(-1, raw.dtype.itemsize).T
    return _deflate(b.tobytes())


def _to_storage(x: np.ndarray, dt: np.dtype) -> np.ndarray:
    if dt.kind == "u":
        return np.nan_to_num(np.rint(x), nan=0.0, posinf=0.0, neginf=0.0).astype(dt)
    return x.astype(dt)


def _decode(v) -> str:
    return v.decode("utf-8", "replace") if isinstance(v, bytes) else str(v)


class Recorder:
    """Append-only HDF5 recording of a run (see the module docstring for the layout).

    Parameters
    ----------
    path
        File to create (``.h5``/``.hdf5``; its folder must exist and be writable).
    cfg
        Configuration stored as an attribute (and the sample rate).
    plan_text
        The plan, stored verbatim.
    flush_s
        Longest wall time between two writes to the file (what a kill can lose).
    meta
        JSON-able dict stored as the ``meta`` attribute.
    extra_fields
        Channels after the :data:`RECORD_FIELDS` rows of a block, e.g.
        ``Rig.extra_fields`` (``force``, ``acc_<sensor>``); stored float32 with
        units from ``extra_units`` (default: ``force`` N, ``acc_*`` m/s^2).  Blocks with
        only the standard rows get NaN in the extra channels (the columns stay aligned).
    overwrite
        Replace an existing file (otherwise refused).
    compression
        One of :data:`FILTERS` (default gzip: every HDF5 reader has it).

    Use::

        rec = Recorder("run.h5", cfg, plan.text, extra_fields=rig.extra_fields)
        rec.watch_events(ctl.events)           # events written as they happen
        ctl.on_block = rec.append              # blocks (rows: RECORD_FIELDS + extras)
        rec.add_mode(result.recorder_row())    # one row of /modes
        rec.add_table("survey_points", rows,   # list of dicts or a structured array
                      attrs={"window": "hann"})
        rec.set_attrs(structure="footbridge")  # root attributes (JSON if not scalar)
        rec.close()

    and ``read_run("run.h5")["tables"]["survey_points"]`` gives the rows back.
    """

    def __init__(self, path: str | Path, cfg: RigConfig, plan_text: str = "",
                 flush_s: float = 0.5, meta: dict | None = None,
                 extra_fields: Sequence[str] = (), extra_units: Mapping[str, str] | None = None,
                 *, overwrite: bool = True, compression: str = "gzip",
                 chunk_samples: int = CHUNK_SAMPLES, threads: bool = True) -> None:
        self.path = check_output(path, overwrite=overwrite)
        fkw = _filter_kwargs(compression)
        self.compression = compression
        self.chunk = int(chunk_samples)
        self.extra = tuple(extra_fields)
        self.names = RECORD_FIELDS + self.extra
        units = dict(zip(RECORD_FIELDS, RECORD_UNITS, strict=True))
        for name in self.extra:
            units[name] = (extra_units or {}).get(name, _extra_unit(name))
        self.units = units
        self.dtypes = {n: storage_dtype(n) for n in self.names}
        # before the file is truncated: one writer at a time (a second --overwrite run
        # into the same file is refused, not both "recorded")
        self._lock = OutputLock(self.path)
        try:
            self.f = h5py.File(self.path, "w", libver="earliest", locking=False)
        except OSError as exc:
            self._lock.release()
            raise InputError(f"--out {path}: cannot create ({_first_line(exc)})") from None
        f = self.f
        f.attrs["layout"] = LAYOUT
        f.attrs["config"] = cfg.to_toml()
        f.attrs["plan"] = plan_text
        f.attrs["rate_hz"] = cfg.controller.rate_hz
        f.attrs["created"] = _dt.datetime.now(_dt.UTC).isoformat()
        f.attrs["software"] = f"hydromodal {__version__}"
        f.attrs["units"] = json.dumps(units)
        f.attrs["channels"] = json.dumps({n: self.dtypes[n].str for n in self.names})
        f.attrs["compression"] = compression
        f.attrs["meta"] = json.dumps(meta or {})
        f.attrs["samples"] = 0
        f.attrs["complete"] = 0
        self.ds: dict[str, h5py.Dataset] = {}
        for name in self.names:
            d = f.create_dataset(name, shape=(0,), maxshape=(None,), dtype=self.dtypes[name],
                                 chunks=(self.chunk,), **fkw)
            d.attrs["unit"] = units[name]
            self.ds[name] = d
        self.events = f.create_dataset("events", shape=(0,), maxshape=(None,),
                                       dtype=EVENT_DTYPE, chunks=(64,))
        self.modes = f.create_dataset("modes", shape=(0,), maxshape=(None,),
                                      dtype=MODE_DTYPE, chunks=(64,))
        f.flush()
        self.flush_s = flush_s
        self._direct = compression == "gzip"
        self._pool = ThreadPoolExecutor(1) if threads and self._direct else None
        self._cbuf = np.empty((len(self.names), self.chunk))  # the chunk being filled
        self._nbuf = 0  # samples in it
        self._pending: list[tuple[int, dict]] = []  # (chunk index, name -> bytes/Future)
        self.n_chunks = 0  # complete chunks handed to the writer
        self.n = 0  # samples appended
        self._committed = 0
        self._tail_n = (0, 0)  # (chunk, samples) of the raw partial chunk last written
        self._written_events: dict[int, object] = {}
        self._watched: list | None = None
        self._watched_n = self._checked_n = 0
        self._last_flush = time.monotonic()

    # ---- samples -------------------------------------------------------------------------
    def append(self, block: np.ndarray) -> None:
        """Append a block (rows :data:`RECORD_FIELDS`, then the extra channels)."""
        m = block.shape[1]
        if m == 0:
            return
        rows = len(self.names)
        have = min(block.shape[0], rows)
        buf, chunk = self._cbuf, self.chunk
        k = 0
        while k < m:  # copy into the chunk buffer; a full chunk goes to the compressor
            take = min(m - k, chunk - self._nbuf)
            dst = buf[:, self._nbuf:self._nbuf + take]
            dst[:have] = block[:have, k:k + take]
            if have < rows:
                dst[have:] = math.nan
            self._nbuf += take
            k += take
            if self._nbuf == chunk:
                self._pending.append((self.n_chunks, self._encode(buf)))
                self.n_chunks += 1
                self._nbuf = 0
        self.n += m
        trip = False
        w = self._watched
        if w is not None and len(w) > self._checked_n:
            trip = any(getattr(e, "trip", False) for e in w[self._checked_n:])
            self._checked_n = len(w)
        if trip or time.monotonic() - self._last_flush >= self.flush_s:
            self.flush()
        elif len(self._pending) >= 8:  # bound the memory of an unpaced run
            self._write_pending()
            self._commit()

    def _encode(self, part: np.ndarray) -> dict:
        out = {}
        for i, name in enumerate(self.names):
            raw = _to_storage(part[i], self.dtypes[name])
            if self._direct:
                out[name] = self._pool.submit(_shuffle_deflate, raw) if self._pool else \
                    _shuffle_deflate(raw)
            else:
                out[name] = raw
        return out

    def _write_pending(self) -> None:
        if not self._pending:
            return
        last = self._pending[-1][0]
        size = (last + 1) * self.chunk
        for d in self.ds.values():
            if d.shape[0] < size:
                d.resize((size,))
        for c, parts in self._pending:
            for name, v in parts.items():
                d = self.ds[name]
                if self._direct:
                    d.id.write_direct_chunk((c * self.chunk,),
                                            v.result() if isinstance(v, Future) else v, 0)
                else:
                    d[c * self.chunk:(c + 1) * self.chunk] = v
        self._committed = size
        self._pending = []

    def _write_tail(self, final: bool) -> None:
        """The incomplete last chunk: raw (filter mask) while recording, compressed at close."""
        n_tail = self._nbuf
        if n_tail == 0 or (not final and self._tail_n == (self.n_chunks, n_tail)):
            return
        data = self._cbuf[:, :n_tail]
        c = self.n_chunks
        size = c * self.chunk + n_tail
        for d in self.ds.values():
            d.resize((size,))
        for i, name in enumerate(self.names):
            dt = self.dtypes[name]
            full = np.zeros(self.chunk, dtype=dt)
            full[:n_tail] = _to_storage(data[i], dt)
            d = self.ds[name]
            if final and self._direct:
                d.id.write_direct_chunk((c * self.chunk,), _shuffle_deflate(full), 0)
            elif final:
                d[c * self.chunk:size] = full[:n_tail]
            else:
                # every filter of the pipeline skipped for this chunk (the mask bits)
                d.id.write_direct_chunk((c * self.chunk,), full.tobytes(), 0xFFFFFFFF)
        self._tail_n = (c, n_tail)
        self._committed = size

    # ---- events, modes, tables, attributes ------------------------------------------------
    def watch_events(self, events: list, start: int = 0) -> None:
        """Write the events of this (growing) list as they appear (e.g. ``ctl.events``),
        from index ``start`` on."""
        self._watched = events
        self._watched_n = self._checked_n = start

    def add_events(self, events) -> None:
        """Append events (``runtime.controller.Event``) not written yet."""
        new = [e for e in events if self._written_events.get(id(e)) is not e]
        if not new:
            return
        rows = np.array([(e.time_s, e.kind.encode()[:32], e.message.encode()[:200],
                          e.value1, e.value2, int(e.trip)) for e in new], dtype=EVENT_DTYPE)
        k = self.events.shape[0]
        self.events.resize((k + len(rows),))
        self.events[k:] = rows
        for e in new:
            self._written_events[id(e)] = e

    def _pull_events(self) -> None:
        if self._watched is not None and len(self._watched) > self._watched_n:
            n = len(self._watched)
            self.add_events(self._watched[self._watched_n:n])
            self._watched_n = n

    def add_mode(self, row: dict) -> None:
        """Append one mode's boundaries and results (written and flushed at once)."""
        rec = np.zeros(1, dtype=MODE_DTYPE)
        for name in MODE_DTYPE.names:
            v = row.get(name, math.nan if MODE_DTYPE[name].kind == "f" else 0)
            rec[name] = v.encode()[:16] if isinstance(v, str) else v
        k = self.modes.shape[0]
        self.modes.resize((k + 1,))
        self.modes[k:] = rec
        self._commit()

    def add_table(self, name: str, rows, attrs: Mapping | None = None) -> None:
        """Store (or extend) the table ``/tables/<name>``.

        ``rows`` is a list of dicts with the same keys (floats, ints, bools, strings;
        complex values become ``<key>_re``/``<key>_im``) or a numpy structured array.
        Calling again with the same name appends rows (same columns).  ``attrs`` are
        stored on the table (JSON if not scalar).  Read back with
        ``read_run(path)["tables"][name]`` (a list of dicts) and
        ``read_run(path)["table_attrs"][name]``.
        """
        if not name or "/" in name:
            raise InputError(f"table name {name!r}: give a plain name")
        arr = _structured(rows)
        g = self.f.require_group("tables")
        if name in g:
            d = g[name]
            if d.dtype.names != arr.dtype.names:
                raise InputError(f"table {name}: columns {arr.dtype.names} differ from "
                                 f"{d.dtype.names}")
            arr = arr.astype(d.dtype)
            k = d.shape[0]
            d.resize((k + arr.shape[0],))
            d[k:] = arr
        else:
            d = g.create_dataset(name, data=arr, maxshape=(None,),
                                 chunks=(max(1, min(1024, arr.shape[0] or 1)),))
        for k, v in (attrs or {}).items():
            d.attrs[k] = _attr_value(v)
        self._commit()

    def set_attrs(self, **attrs) -> None:
        """Root attributes (numbers and strings as such, anything else as JSON)."""
        for k, v in attrs.items():
            self.f.attrs[k] = _attr_value(v)

    # ---- durability ------------------------------------------------------------------------
    def flush(self) -> None:
        """Write everything appended so far and flush the file (what a kill keeps)."""
        if not self.f.id.valid:
            return
        self._write_pending()
        self._write_tail(final=False)
        self._commit()
        self._last_flush = time.monotonic()

    def _commit(self) -> None:
        """New events, the committed sample count, then the file flushed (consistent)."""
        self._pull_events()
        self.f.attrs["samples"] = self._committed
        self.f.flush()

    def close(self) -> None:
        """Write the last chunk compressed, mark the file complete and close it."""
        if not self.f.id.valid:
            return
        try:
            try:
                self._write_pending()
                self._write_tail(final=True)
                self._pull_events()
                self.f.attrs["samples"] = self._committed
                self.f.attrs["complete"] = 1
            finally:
                if self._pool is not None:
                    self._pool.shutdown(wait=True)
                used = sum(d.id.get_storage_size() for d in self.ds.values())
                self.f.close()
            self._repack_if_sparse(used)
        finally:
            self._lock.release()

    def _repack_if_sparse(self, used: int) -> None:
        """Copy the file afresh when the raw partial chunks of a paced run left much dead
        space (more than a quarter of the file and 1 MB): a short paced run's file."""
        size = self.path.stat().st_size
        if size - used < max(1 << 20, size // 4):
            return
        tmp = self.path.with_name(f".{self.path.name}.repack")
        try:
            with h5py.File(self.path, "r", locking=False) as src, \
                    h5py.File(tmp, "w", libver="earliest", locking=False) as dst:
                for k, v in src.attrs.items():
                    dst.attrs[k] = v
                for name in src:
                    src.copy(src[name], dst, name=name)
            os.replace(tmp, self.path)
        except OSError:
            pass  # the original stays; it is complete, only larger
        finally:
            if tmp.exists():
                tmp.unlink()


def _attr_value(v):
    if isinstance(v, str | bytes | int | float | bool | np.number):
        return v
    return json.dumps(v)


def _structured(rows) -> np.ndarray:
    if isinstance(rows, np.ndarray) and rows.dtype.names:
        fields = []
        for n in rows.dtype.names:
            dt = rows.dtype[n]
            fields.append((n, np.dtype(f"S{dt.itemsize // 4 or 1}") if dt.kind == "U" else dt))
        out = np.zeros(rows.shape[0], dtype=fields)
        for n in rows.dtype.names:
            out[n] = np.char.encode(rows[n], "utf-8") if rows.dtype[n].kind == "U" else rows[n]
        return out
    rows = list(rows)
    if not rows:
        raise InputError("add_table: give at least one row")
    keys = list(rows[0])
    fields, cols = [], {}
    for k in keys:
        vals = [r.get(k) for r in rows]
        if any(isinstance(v, str) for v in vals):
            enc = [("" if v is None else str(v)).encode("utf-8") for v in vals]
            fields.append((k, f"S{max(1, max(len(e) for e in enc))}"))
            cols[k] = enc
        elif any(isinstance(v, complex | np.complexfloating) for v in vals):
            c = np.array([complex(math.nan, math.nan) if v is None else v for v in vals])
            fields += [(f"{k}_re", "f8"), (f"{k}_im", "f8")]
            cols[f"{k}_re"], cols[f"{k}_im"] = c.real, c.imag
        elif all(isinstance(v, bool | np.bool_) for v in vals):
            fields.append((k, "u1"))
            cols[k] = [int(v) for v in vals]
        elif all(isinstance(v, int | np.integer) and not isinstance(v, bool) for v in vals):
            fields.append((k, "i8"))
            cols[k] = vals
        else:
            fields.append((k, "f8"))
            cols[k] = [math.nan if v is None else float(v) for v in vals]
    out = np.zeros(len(rows), dtype=fields)
    for k, v in cols.items():
        out[k] = v
    return out


# ---- reading -------------------------------------------------------------------------------
def _first_line(exc: BaseException) -> str:
    text = str(exc).strip().splitlines()
    return text[0] if text else type(exc).__name__


def _superblock_flags(path: Path) -> int:
    """File consistency flags of a version-3 superblock (0 for older superblocks)."""
    with open(path, "rb") as fh:
        head = fh.read(16)
    if len(head) >= 12 and head[:8] == _HDF5_SIGNATURE and head[8] >= 3:
        return head[11]
    return 0


def _open_for_reading(path: str | Path) -> h5py.File:
    p = Path(path)
    if not p.exists():
        raise InputError(f"{p}: no such file")
    if not p.is_file():
        raise InputError(f"{p}: not a file")
    if not is_hdf5(p):
        raise InputError(f"{p}: not a readable hydromodal HDF5 file (no HDF5 signature)")
    if _superblock_flags(p):
        raise InputError(f"{p}: left open for writing by a process that was killed; run "
                         f"'hydromodal recover {p}' first")
    try:
        return h5py.File(p, "r", locking=False)
    except OSError as exc:
        msg = _first_line(exc)
        if "truncated" in msg:
            raise InputError(f"{p}: truncated file (cut short: {msg})") from None
        raise InputError(f"{p}: not a readable hydromodal HDF5 file ({msg})") from None


def read_run(path: str | Path, channels: Sequence[str] | None = None,
             samples: slice | None = None) -> dict:
    """Load a run file (complete, or left by a crash) into plain arrays and lists.

    Returns ``{"data": {channel: float64 array}, "events": [dict], "modes": [dict],
    "tables": {name: [dict]}, "table_attrs": {name: dict}, "attrs": dict,
    "samples": int, "storage": {channel: dtype string}, "complete": bool}``.
    ``channels`` limits what is loaded, ``samples`` (a slice) which samples (``"samples"``
    stays the file's count; ``slice(0, 0)`` loads none, for the metadata alone).  Any
    problem is an :class:`InputError` naming the file (not HDF5, truncated, not a
    hydromodal recording, unreadable).
    """
    p = Path(path)
    f = _open_for_reading(p)
    try:
        with f:
            return _read(f, p, channels, samples)
    except InputError:
        raise
    except (OSError, KeyError, ValueError, TypeError, RuntimeError) as exc:
        raise InputError(f"{p}: cannot read the recording ({_first_line(exc)})") from None


def _read(f: h5py.File, p: Path, channels, samples=None) -> dict:
    if not isinstance(f.get("time"), h5py.Dataset) or f["time"].ndim != 1:
        raise InputError(f"{p}: not a hydromodal recording (no /time dataset)")
    attrs = {k: _decode(v) if isinstance(v, bytes) else v for k, v in f.attrs.items()}
    if "rate_hz" not in attrs:
        raise InputError(f"{p}: not a hydromodal recording (no rate_hz attribute)")
    try:
        names = list(json.loads(attrs["channels"])) if "channels" in attrs else \
            [n for n in RECORD_FIELDS if n in f]
    except (ValueError, TypeError):
        raise InputError(f"{p}: not a hydromodal recording (bad channels attribute)") from None
    names = [n for n in names if isinstance(f.get(n), h5py.Dataset) and f[n].ndim == 1]
    if channels is not None:
        unknown = [c for c in channels if c not in names]
        if unknown:
            raise InputError(f"{p}: no channel {unknown[0]!r} (has {', '.join(names)})")
        names = [n for n in names if n in channels or n == "time"]
    n = min(f[name].shape[0] for name in names)
    if "samples" in attrs and attrs.get("layout") == LAYOUT:
        n = min(n, int(attrs["samples"]))
    sel = slice(*slice(0, n).indices(n)) if samples is None else \
        slice(*slice(samples.start, samples.stop).indices(n))
    data = {name: f[name][sel].astype(np.float64) for name in names}
    storage = {name: f[name].dtype.str for name in names}
    events = []
    if isinstance(f.get("events"), h5py.Dataset):
        for r in f["events"][:]:
            events.append({"time_s": float(r["time_s"]), "kind": _decode(r["kind"]),
                           "message": _decode(r["message"]), "value1": float(r["value1"]),
                           "value2": float(r["value2"]), "trip": bool(r["trip"])})
    modes = []
    if isinstance(f.get("modes"), h5py.Dataset):
        modes = [{k: (_decode(r[k]) if isinstance(r[k], bytes) else r[k].item())
                  for k in MODE_DTYPE.names} for r in f["modes"][:]]
    tables, table_attrs = {}, {}
    if isinstance(f.get("tables"), h5py.Group):
        for name, d in f["tables"].items():
            if isinstance(d, h5py.Dataset) and d.dtype.names:
                tables[name] = [{k: (_decode(r[k]) if isinstance(r[k], bytes) else r[k].item())
                                 for k in d.dtype.names} for r in d[:]]
                table_attrs[name] = {k: _decode(v) if isinstance(v, bytes) else v
                                     for k, v in d.attrs.items()}
    return {"data": data, "events": events, "modes": modes, "tables": tables,
            "table_attrs": table_attrs, "attrs": attrs, "samples": n, "storage": storage,
            "complete": bool(attrs.get("complete", 1))}


# ---- export --------------------------------------------------------------------------------
def _csv_format(dtype_str: str) -> str:
    dt = np.dtype(dtype_str)
    if dt.kind in "iu":
        return "%d"
    return "%.17g" if dt.itemsize >= 8 else "%.9g"  # shortest exact round trip per type


def export_csv(path: str | Path, out: str | Path | None = None,
               overwrite: bool = False) -> tuple[Path, Path]:
    """Write ``RUN.csv`` (samples) and ``RUN-events.csv`` next to it (or at ``out``).

    Each column is printed with the digits that give its stored value back exactly
    (float32 9, float64 17 significant digits, integers as such).  The default files next
    to the run are replaced (they are derived from it); an existing ``out`` only with
    ``overwrite``; an HDF5 file, the source itself or a folder never.  A file whose
    channels have unequal lengths (edited or damaged) is refused, not cut.
    """
    src = Path(path)
    out_p = Path(out) if out else src.with_suffix(".csv")
    ev_p = out_p.with_name(out_p.stem + "-events.csv")
    for q, what in ((out_p, "--out"), (ev_p, "events file")):
        check_output(q, what, suffixes=(".csv",), overwrite=overwrite or not out, source=src)
        if q.exists() and is_hdf5(q):
            raise InputError(f"{what} {q}: is an HDF5 file, not replaced")
    run = read_run(src, samples=slice(0, 0))  # metadata; the samples are streamed
    lengths = _channel_lengths(src, list(run["data"]))
    if len(set(lengths.values())) > 1:
        shown = ", ".join(f"{k} {v}" for k, v in lengths.items())
        raise InputError(f"{src}: channels of unequal length ({shown}): an edited or damaged "
                         "recording; nothing exported")
    units = json.loads(run["attrs"].get("units", "{}"))
    names = list(run["data"])
    header = ",".join(f"{n}_{units.get(n, '').replace('/', '_per_').replace('^', '')}"
                      for n in names)
    fmt = [_csv_format(run["storage"][n]) for n in names]
    row_fmt = ",".join(fmt) + "\n"
    tmp = out_p.with_name(f".{out_p.name}.part")
    try:
        with open(tmp, "w") as fh:
            fh.write(header + "\n")
            step = CHUNK_SAMPLES
            for k in range(0, run["samples"], step):
                part = read_run(src, samples=slice(k, k + step))["data"]
                cols = [part[n].astype(np.int64) if f_ == "%d" else part[n]
                        for n, f_ in zip(names, fmt, strict=True)]
                fh.write("".join(row_fmt % r for r in zip(*cols, strict=True)))
        os.replace(tmp, out_p)
    finally:
        if tmp.exists():
            tmp.unlink()
    with open(ev_p, "w") as fh:
        fh.write("time_s,kind,trip,value1,value2,message\n")
        for e in run["events"]:
            msg = e["message"].replace('"', "'")
            fh.write(f'{e["time_s"]:.6f},{e["kind"]},{int(e["trip"])},{e["value1"]:.9g},'
                     f'{e["value2"]:.9g},"{msg}"\n')
    return out_p, ev_p


def _channel_lengths(src: Path, names: list[str]) -> dict[str, int]:
    """Stored samples per channel, each bounded by the committed count (a run left by a
    crash has its datasets resized together beyond it)."""
    with _open_for_reading(src) as f:
        n = int(f.attrs.get("samples", -1))
        return {name: (min(f[name].shape[0], n) if n >= 0 else f[name].shape[0])
                for name in names}


# ---- recovery ------------------------------------------------------------------------------
def _rot(x: int, k: int) -> int:
    return ((x << k) | (x >> (32 - k))) & 0xFFFFFFFF


#: lookup3's mix() and final() as (target, source, other, rotation) steps on [a, b, c]
_MIX = ((0, 2, 1, 4), (1, 0, 2, 6), (2, 1, 0, 8), (0, 2, 1, 16), (1, 0, 2, 19), (2, 1, 0, 4))
_FINAL = ((2, 1, 14), (0, 2, 11), (1, 0, 25), (2, 1, 16), (0, 2, 4), (1, 0, 14), (2, 1, 24))
_M32 = 0xFFFFFFFF


def lookup3(data: bytes, initval: int = 0) -> int:
    """Bob Jenkins' lookup3 ``hashlittle`` (HDF5's metadata checksum).

    Hand-written: neither h5py nor the standard library exposes it, and clearing a
    superblock flag (what ``h5clear -s`` does) must rewrite the checksum.
    """
    n = len(data)
    s = [(0xDEADBEEF + n + initval) & _M32] * 3
    padded = data + b"\0" * (-n % 12)
    k = 0
    while n - k > 12:
        for j, w in enumerate(struct.unpack_from("<3I", padded, k)):
            s[j] = (s[j] + w) & _M32
        for x, z, y, r in _MIX:  # x -= z; x ^= rot(z, r); z += y
            s[x] = ((s[x] - s[z]) & _M32) ^ _rot(s[z], r)
            s[z] = (s[z] + s[y]) & _M32
        k += 12
    if n - k == 0:
        return s[2]
    for j, w in enumerate(struct.unpack_from("<3I", padded, k)):
        s[j] = (s[j] + w) & _M32
    for x, y, r in _FINAL:  # x ^= y; x -= rot(y, r)
        s[x] = ((s[x] ^ s[y]) - _rot(s[y], r)) & _M32
    return s[2]


def recover(path: str | Path) -> dict:
    """Make a recording left by a killed writer open in every HDF5 reader.

    Clears the "open for write"/SWMR flags of a version-3 superblock (what ``h5clear -s``
    does; files of hydromodal < 0.2 were written with SWMR) and checks that the file then
    reads.  Files of the current layout need nothing: they never carry the flag.
    Returns ``{"file", "flags_cleared", "samples", "complete"}``.
    """
    p = Path(path)
    if not p.is_file():
        raise InputError(f"{p}: no such file")
    if not is_hdf5(p):
        raise InputError(f"{p}: not an HDF5 file")
    cleared = False
    with open(p, "r+b") as fh:
        head = bytearray(fh.read(64))
        if head[:8] == _HDF5_SIGNATURE and head[8] >= 3 and head[11]:
            so = head[9]
            end = 12 + 4 * so  # base, extension, EOF, root object header addresses
            if len(head) < end + 4:
                raise InputError(f"{p}: superblock cut short")
            if lookup3(bytes(head[:end])) != struct.unpack_from("<I", head, end)[0]:
                raise InputError(f"{p}: superblock checksum does not match; not changed")
            head[11] = 0
            struct.pack_into("<I", head, end, lookup3(bytes(head[:end])))
            fh.seek(0)
            fh.write(bytes(head[:end + 4]))
            cleared = True
    run = read_run(p)
    return {"file": str(p), "flags_cleared": cleared, "samples": run["samples"],
            "complete": run["complete"]}
