"""The recorder's filter pipeline: HDF5 filters per chunk, and the direct deflate.

Channels are stored with the byte-shuffle and deflate (gzip, level 1) filters that every
HDF5 reader has built in (h5py, HDFView, MATLAB ``h5read``, h5dump); for gzip the writer
compresses whole chunks itself (:func:`shuffle_deflate`, in a worker thread: the
compressor releases the GIL) and writes them with ``write_direct_chunk``: the bytes are
those HDF5's own shuffle + deflate filters read back.  The other filters
(:data:`FILTERS`) are for comparison (``benchmarks/bench_recording.py``); ``lzf`` is
readable by h5py only, ``zstd`` and ``blosc-lz4`` need the ``hdf5plugin`` filters (or
``HDF5_PLUGIN_PATH``) in every reader.
"""

from __future__ import annotations

import zlib

import numpy as np

from hydromodal.errors import InputError

FILTERS = ("gzip", "lzf", "zstd", "blosc-lz4", "none")


def filter_kwargs(compression: str) -> dict:
    """``h5py.Group.create_dataset`` keywords of one of :data:`FILTERS`."""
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

    def deflate(data: bytes) -> bytes:
        """A zlib stream of ``data`` (ISA-L level 0, zlib's level 1 stream format)."""
        return _isal_compress(data, 0)
except ImportError:  # pragma: no cover - isal is a dependency; zlib is the fallback
    def deflate(data: bytes) -> bytes:
        """A zlib stream of ``data`` (zlib level 1)."""
        return zlib.compress(data, 1)


def shuffle_deflate(raw: np.ndarray) -> bytes:
    """HDF5 shuffle + deflate of one chunk (a zlib stream any inflater reads; the
    compressor releases the GIL)."""
    b = raw.view(np.uint8)
    if raw.dtype.itemsize > 1:
        b = b.reshape(-1, raw.dtype.itemsize).T
    return deflate(b.tobytes())


def to_storage(x: np.ndarray, dt: np.dtype) -> np.ndarray:
    """Samples in their stored type (integers rounded, NaN/inf stored as 0)."""
    if dt.kind == "u":
        return np.nan_to_num(np.rint(x), nan=0.0, posinf=0.0, neginf=0.0).astype(dt)
    return x.astype(dt)
