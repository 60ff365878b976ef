"""``hydromodal recover FILE``: a recording of hydromodal < 0.2 left by a killed writer
made readable in every HDF5 reader.

hydromodal < 0.2 wrote its run files in SWMR mode (layout 1, :mod:`run_file`); a writer
killed with SIGKILL left the superblock's "open for write" and "SWMR write" flags set, and
HDF5 then refuses to open the file but for SWMR reading.  Today's recorder never sets the
flags (oldest superblock, no SWMR), so its files need nothing.

The file is opened for SWMR reading, which HDF5 allows on such a file, and copied object
by object (HDF5's own ``H5Ocopy``: the chunks are copied as stored, no recompression)
into a new file of the oldest superblock, which then replaces it (model-notes §38.1).
HDF5 writes every checksum of the new file itself: no hash of its metadata is computed
here (the tool this replaced rewrote the superblock's flags and its lookup3 checksum in
place, by hand).
"""

from __future__ import annotations

import os
from pathlib import Path

import h5py

from hydromodal.errors import InputError
from hydromodal.paths import is_hdf5
from hydromodal.runtime.run_file import first_line
from hydromodal.runtime.run_reader import read_run, superblock_flags

#: the superblock's consistency flags (HDF5 file format, version-3 superblock)
WRITE_ACCESS, SWMR_WRITE_ACCESS = 0x01, 0x04


def recover(path: str | Path) -> dict:
    """Make a recording left by a killed SWMR writer open in every HDF5 reader.

    Returns ``{"file", "flags_cleared", "samples", "complete"}``; a file without the
    flags is left as it is (``flags_cleared`` false), one that still does not read is a
    one-line :class:`InputError` naming it.
    """
    p = Path(path)
    if not p.is_file():
        raise InputError(f"{p}: no such file")
    if not is_hdf5(p):
        raise InputError(f"{p}: not an HDF5 file")
    flags = superblock_flags(p)
    if flags and not flags & SWMR_WRITE_ACCESS:
        raise InputError(f"{p}: left open for writing by a writer without SWMR, which "
                         "hydromodal never was; not changed (HDF5's 'h5clear -s' clears "
                         "the flag)")
    if flags:
        _copy_afresh(p)
    run = read_run(p, samples=slice(0, 0))
    return {"file": str(p), "flags_cleared": bool(flags), "samples": run.samples,
            "complete": run.complete}


def _copy_afresh(p: Path) -> None:
    tmp = p.with_name(f".{p.name}.recover")
    try:
        try:
            src = h5py.File(p, "r", swmr=True, locking=False)
        except OSError as exc:
            raise InputError(f"{p}: cannot be opened even for SWMR reading "
                             f"({first_line(exc)}); not changed") from None
        with src, h5py.File(tmp, "w", libver="earliest", locking=False) as dst:
            for k, v in src.attrs.items():
                dst.attrs[k] = v
            for name in src:
                src.copy(src[name], dst, name=name)
        mode = p.stat().st_mode
        os.replace(tmp, p)
        os.chmod(p, mode & 0o7777)  # the file keeps its permissions
    except (OSError, KeyError, RuntimeError, ValueError) as exc:  # h5py's, on damage
        raise InputError(f"{p}: cannot be copied afresh ({first_line(exc)}); "
                         "not changed") from None
    finally:
        if tmp.exists():
            tmp.unlink()
