"""Reading a run file: :func:`read_run` is the one reader (``export``, ``frf --from``,
``calibrate``, the tests).

It returns float64 arrays for every channel, the events, modes and tables, of a complete
file or of one left by a crash (up to its committed ``samples``), of either layout
(:mod:`hydromodal.runtime.run_file`).  Any problem is a one-line
:class:`~hydromodal.errors.InputError` naming the file.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import h5py
import numpy as np

from hydromodal.errors import InputError
from hydromodal.keyed import KeyedFields
from hydromodal.paths import HDF5_SIGNATURE, is_hdf5
from hydromodal.rig.base import RECORD_FIELDS
from hydromodal.runtime.run_file import LAYOUT, MODE_DTYPE, decode, first_line


@dataclass(frozen=True)
class RunData(KeyedFields):
    """A run file read back: every channel as float64 (SI, the file's units), the rows of
    its tables, its attributes.

    ``run["data"]`` (and every other field name as a key) still works: the reader
    returned a dict of these keys before (model-notes §38.3), and the EMA and the panel
    still read it so.
    """

    data: dict[str, np.ndarray]  #: channel -> samples (float64)
    events: list[dict]  #: rows of /events (time_s, kind, message, value1, value2, trip)
    modes: list[dict]  #: rows of /modes (run_file.MODE_DTYPE)
    tables: dict[str, list[dict]]  #: /tables/<name> as rows
    table_attrs: dict[str, dict]
    attrs: dict  #: root attributes (config TOML, plan, rate_hz, units JSON, ...)
    samples: int  #: the file's committed samples (whatever ``samples=`` selected)
    storage: dict[str, str]  #: channel -> stored dtype string
    complete: bool  #: closed by its writer (not cut short by a crash)
    path: Path = field(default=Path())

    @property
    def rate_hz(self) -> float:
        return float(self.attrs["rate_hz"])


def superblock_flags(path: Path) -> int:
    """File consistency flags of a version-3 superblock (0 for older superblocks)."""
    with open(path, "rb") as fh:
        head = fh.read(16)
    if len(head) >= 12 and head[:8] == HDF5_SIGNATURE and head[8] >= 3:
        return head[11]
    return 0


def open_for_reading(path: str | Path) -> h5py.File:
    """The run file open read-only, or a one-line error naming it (absent, not HDF5,
    left open by a killed SWMR writer, truncated, unreadable)."""
    p = Path(path)
    if not p.exists():
        raise InputError(f"{p}: no such file")
    if not p.is_file():
        raise InputError(f"{p}: not a file")
    if not is_hdf5(p):
        raise InputError(f"{p}: not a readable hydromodal HDF5 file (no HDF5 signature)")
    if superblock_flags(p):
        raise InputError(f"{p}: left open for writing by a process that was killed; run "
                         f"'hydromodal recover {p}' first")
    try:
        return h5py.File(p, "r", locking=False)
    except OSError as exc:
        msg = first_line(exc)
        if "truncated" in msg:
            raise InputError(f"{p}: truncated file (cut short: {msg})") from None
        raise InputError(f"{p}: not a readable hydromodal HDF5 file ({msg})") from None


def read_run(path: str | Path, channels: Sequence[str] | None = None,
             samples: slice | None = None) -> RunData:
    """Load a run file (complete, or left by a crash) into plain arrays and lists.

    Returns a :class:`RunData` (``data``: channel -> float64 array, ``events``,
    ``modes``, ``tables``, ``table_attrs``, ``attrs``, ``samples``, ``storage``,
    ``complete``; readable as the dict of those keys it was before).
    ``channels`` limits what is loaded, ``samples`` (a slice) which samples (``"samples"``
    stays the file's count; ``slice(0, 0)`` loads none, for the metadata alone).  Any
    problem is an :class:`InputError` naming the file (not HDF5, truncated, not a
    hydromodal recording, unreadable).
    """
    p = Path(path)
    f = open_for_reading(p)
    try:
        with f:
            return _read(f, p, channels, samples)
    except InputError:
        raise
    except (OSError, KeyError, ValueError, TypeError, RuntimeError) as exc:
        raise InputError(f"{p}: cannot read the recording ({first_line(exc)})") from None


def _channel_names(f: h5py.File, p: Path, attrs: dict, channels) -> list[str]:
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
    return names


def _rows(d: h5py.Dataset, names) -> list[dict]:
    return [{k: (decode(r[k]) if isinstance(r[k], bytes) else r[k].item()) for k in names}
            for r in d[:]]


def _events(f: h5py.File) -> list[dict]:
    if not isinstance(f.get("events"), h5py.Dataset):
        return []
    return [{"time_s": float(r["time_s"]), "kind": decode(r["kind"]),
             "message": decode(r["message"]), "value1": float(r["value1"]),
             "value2": float(r["value2"]), "trip": bool(r["trip"])} for r in f["events"][:]]


def _tables(f: h5py.File) -> tuple[dict, dict]:
    tables, table_attrs = {}, {}
    if isinstance(f.get("tables"), h5py.Group):
        for name, d in f["tables"].items():
            if isinstance(d, h5py.Dataset) and d.dtype.names:
                tables[name] = _rows(d, d.dtype.names)
                table_attrs[name] = {k: decode(v) if isinstance(v, bytes) else v
                                     for k, v in d.attrs.items()}
    return tables, table_attrs


def _read(f: h5py.File, p: Path, channels, samples=None) -> RunData:
    if not isinstance(f.get("time"), h5py.Dataset) or f["time"].ndim != 1:
        raise InputError(f"{p}: not a hydromodal recording (no /time dataset)")
    attrs = {k: decode(v) if isinstance(v, bytes) else v for k, v in f.attrs.items()}
    if "rate_hz" not in attrs:
        raise InputError(f"{p}: not a hydromodal recording (no rate_hz attribute)")
    names = _channel_names(f, p, attrs, channels)
    n = min(f[name].shape[0] for name in names)
    if "samples" in attrs and attrs.get("layout") == LAYOUT:
        n = min(n, int(attrs["samples"]))
    sel = slice(*slice(0, n).indices(n)) if samples is None else \
        slice(*slice(samples.start, samples.stop).indices(n))
    data = {name: f[name][sel].astype(np.float64) for name in names}
    storage = {name: f[name].dtype.str for name in names}
    modes = _rows(f["modes"], MODE_DTYPE.names) \
        if isinstance(f.get("modes"), h5py.Dataset) else []
    tables, table_attrs = _tables(f)
    return RunData(data=data, events=_events(f), modes=modes, tables=tables,
                   table_attrs=table_attrs, attrs=attrs, samples=n, storage=storage,
                   complete=bool(attrs.get("complete", 1)), path=p)


def channel_lengths(src: Path, names: list[str]) -> dict[str, int]:
    """Stored samples per channel, each bounded by the committed count (a run left by a
    crash has its datasets resized together beyond it)."""
    with open_for_reading(src) as f:
        n = int(f.attrs.get("samples", -1))
        return {name: (min(f[name].shape[0], n) if n >= 0 else f[name].shape[0])
                for name in names}
