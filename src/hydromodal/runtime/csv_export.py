"""The CSV exporter (``hydromodal export RUN --csv``): a run file as two CSV files."""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np

from hydromodal.errors import InputError
from hydromodal.paths import check_output, is_hdf5
from hydromodal.runtime.run_file import CHUNK_SAMPLES
from hydromodal.runtime.run_reader import RunData, channel_lengths, read_run


def _csv_format(dtype_str: str) -> str:
    dt = np.dtype(dtype_str)
    if dt.kind in "iu":
        return "%d"
    return "%.17g" if dt.itemsize >= 8 else "%.9g"  # shortest exact round trip per type


def _check_outputs(src: Path, out, overwrite: bool) -> tuple[Path, Path]:
    out_p = Path(out) if out else src.with_suffix(".csv")
    ev_p = out_p.with_name(out_p.stem + "-events.csv")
    for q, what in ((out_p, "--out"), (ev_p, "events file")):
        check_output(q, what, suffixes=(".csv",), overwrite=overwrite or not out, source=src)
        if q.exists() and is_hdf5(q):
            raise InputError(f"{what} {q}: is an HDF5 file, not replaced")
    return out_p, ev_p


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
    out_p, ev_p = _check_outputs(src, out, overwrite)
    run = read_run(src, samples=slice(0, 0))  # metadata; the samples are streamed
    lengths = channel_lengths(src, list(run.data))
    if len(set(lengths.values())) > 1:
        shown = ", ".join(f"{k} {v}" for k, v in lengths.items())
        raise InputError(f"{src}: channels of unequal length ({shown}): an edited or damaged "
                         "recording; nothing exported")
    _write_samples(src, out_p, run)
    with open(ev_p, "w") as fh:
        fh.write("time_s,kind,trip,value1,value2,message\n")
        for e in run.events:
            msg = e["message"].replace('"', "'")
            fh.write(f'{e["time_s"]:.6f},{e["kind"]},{int(e["trip"])},{e["value1"]:.9g},'
                     f'{e["value2"]:.9g},"{msg}"\n')
    return out_p, ev_p


def _write_samples(src: Path, out_p: Path, run: RunData) -> None:
    """The samples, streamed a chunk at a time into a temporary file renamed at the end."""
    units = json.loads(run.attrs.get("units", "{}"))
    names = list(run.data)
    header = ",".join(f"{n}_{units.get(n, '').replace('/', '_per_').replace('^', '')}"
                      for n in names)
    fmt = [_csv_format(run.storage[n]) for n in names]
    row_fmt = ",".join(fmt) + "\n"
    tmp = out_p.with_name(f".{out_p.name}.part")
    try:
        with open(tmp, "w") as fh:
            fh.write(header + "\n")
            step = CHUNK_SAMPLES
            for k in range(0, run.samples, step):
                part = read_run(src, samples=slice(k, k + step)).data
                cols = [part[n].astype(np.int64) if f_ == "%d" else part[n]
                        for n, f_ in zip(names, fmt, strict=True)]
                fh.write("".join(row_fmt % r for r in zip(*cols, strict=True)))
        os.replace(tmp, out_p)
    finally:
        if tmp.exists():
            tmp.unlink()
