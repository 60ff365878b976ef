"""The recorder: a run written to HDF5 (h5py), chunked, compact, crash-safe, readable
everywhere.

The file's layout is :mod:`hydromodal.runtime.run_file`; the filters and the direct
deflate of whole chunks :mod:`hydromodal.runtime.chunk_filters`.  This module is the
writer; the reader (:func:`~hydromodal.runtime.run_reader.read_run`), the CSV exporter
(:func:`~hydromodal.runtime.csv_export.export_csv`) and the recovery of a file of
hydromodal < 0.2 (:func:`~hydromodal.runtime.run_recovery.recover`) are modules of their
own, imported from there (model-notes §38.1, §38.7).

Crash safety.  Blocks are buffered in memory and written at most every ``flush_s`` of
wall time (0.5 s): complete chunks compressed (in a worker thread, written whole), the
incomplete last chunk raw (HDF5's per-chunk filter mask says so; every reader
understands it), then the file is flushed.  The file uses the oldest superblock (no
"file open for write" flag) and no SWMR, so a process killed with SIGKILL leaves a file
that any HDF5 reader opens, holding everything up to the last flush (at most ``flush_s``
lost).  Events are written at every flush, and at once when a trip arrives.
"""

from __future__ import annotations

import datetime as _dt
import json
import math
import os
import time
from collections.abc import Mapping, Sequence
from concurrent.futures import Future, ThreadPoolExecutor
from pathlib import Path

import h5py
import numpy as np

from hydromodal import __version__
from hydromodal.config import RigConfig
from hydromodal.errors import InputError
from hydromodal.paths import OutputLock, check_output
from hydromodal.rig.base import RECORD_FIELDS, RECORD_UNITS
from hydromodal.runtime.chunk_filters import filter_kwargs, shuffle_deflate, to_storage
from hydromodal.runtime.run_file import (
    CHUNK_SAMPLES,
    EVENT_DTYPE,
    LAYOUT,
    MODE_DTYPE,
    extra_unit,
    first_line,
    storage_dtype,
)

__all__ = ["Recorder"]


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
        One of :data:`~hydromodal.runtime.chunk_filters.FILTERS` (default gzip: every HDF5
        reader has it).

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
        fkw = filter_kwargs(compression)
        self.compression = compression
        self.chunk = int(chunk_samples)
        self.extra = tuple(extra_fields)
        self.names = RECORD_FIELDS + self.extra
        units = dict(zip(RECORD_FIELDS, RECORD_UNITS, strict=True))
        for name in self.extra:
            units[name] = (extra_units or {}).get(name, extra_unit(name))
        self.units = units
        self.dtypes = {n: storage_dtype(n) for n in self.names}
        # before the file is truncated: one writer at a time (a second --overwrite run
        # into the same file is refused, not both "recorded")
        self._lock = OutputLock(self.path)
        try:
            self.f = h5py.File(self.path, "w", libver="earliest", locking=False)
        except OSError as exc:
            self._lock.release()
            raise InputError(f"--out {path}: cannot create ({first_line(exc)})") from None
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
            raw = to_storage(part[i], self.dtypes[name])
            if self._direct:
                out[name] = self._pool.submit(shuffle_deflate, raw) if self._pool else \
                    shuffle_deflate(raw)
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
            full[:n_tail] = to_storage(data[i], dt)
            d = self.ds[name]
            if final and self._direct:
                d.id.write_direct_chunk((c * self.chunk,), shuffle_deflate(full), 0)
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
