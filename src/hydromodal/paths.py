"""Checks of output paths before anything runs (light: the command line imports it).

Each raises a one-line :class:`~hydromodal.errors.InputError` naming the option, so a
mistyped output ends with exit status 2 before a file is touched or motion starts.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path

from hydromodal.errors import InputError

HDF5_SIGNATURE = b"\x89HDF\r\n\x1a\n"


def is_hdf5(path: str | Path) -> bool:
    """True if ``path`` is an HDF5 file (signature at 0, 512, 1024, ...)."""
    try:
        with open(path, "rb") as fh:
            off = 0
            size = os.fstat(fh.fileno()).st_size
            while off + 8 <= size:
                fh.seek(off)
                if fh.read(8) == HDF5_SIGNATURE:
                    return True
                off = 512 if off == 0 else off * 2
    except OSError:
        return False
    return False


def _writable_folder(folder: Path, what: str, path) -> None:
    if not folder.exists():
        raise InputError(f"{what} {path}: folder {folder} does not exist")
    if not folder.is_dir():
        raise InputError(f"{what} {path}: {folder} is not a folder")
    if not os.access(folder, os.W_OK | os.X_OK):
        raise InputError(f"{what} {path}: folder {folder} is not writable")


def check_output(path: str | Path, what: str = "--out",
                 suffixes: Sequence[str] | None = (".h5", ".hdf5"),
                 overwrite: bool = False, source: str | Path | None = None) -> Path:
    """Refuse an output file before anything runs.

    The folder must exist, be a folder and be writable; the name must end in one of
    ``suffixes`` (any name if ``None``); an existing file is replaced only with
    ``overwrite`` and never when it is ``source`` (the file being read) or a folder.
    """
    p = Path(path)
    if suffixes and p.suffix.lower() not in suffixes:
        raise InputError(f"{what} {path}: give a {' or '.join(suffixes)} file name")
    _writable_folder(p.parent, what, path)
    if p.is_dir():
        raise InputError(f"{what} {path}: is a folder")
    if source is not None and p.exists() and Path(source).exists() \
            and os.path.samefile(p, source):
        raise InputError(f"{what} {path}: is the file being read")
    if p.exists() and not overwrite:
        raise InputError(f"{what} {path}: exists (give --overwrite to replace it)")
    return p


def check_output_dir(path: str | Path, what: str = "--out") -> Path:
    """Refuse an output folder that is a file, lies under a file or cannot be created."""
    p = Path(path)
    if p.exists():
        if not p.is_dir():
            raise InputError(f"{what} {path}: exists and is not a folder")
        if not os.access(p, os.W_OK | os.X_OK):
            raise InputError(f"{what} {path}: folder is not writable")
        return p
    up = p.parent
    while not up.exists():
        up = up.parent
    _writable_folder(up, what, path)
    return p


class OutputLock:
    """Exclusive use of an output while a command writes it (issue 24: two concurrent
    ``--overwrite`` runs into one file both said they recorded; the second truncated the
    first's file under it).

    An advisory ``flock`` (``msvcrt.locking`` on Windows) on a hidden sidecar file,
    ``.<name>.lock`` next to ``target`` (or ``lock_name`` inside a target folder).  The
    operating system releases it when the holder exits however it ends (SIGKILL
    included), so a crashed run never blocks the next one; the sidecar is removed on
    :meth:`release`.  A second holder is refused with a one-line :class:`InputError`
    naming the output and the process that holds it.
    """

    def __init__(self, target: str | Path, what: str = "--out",
                 lock_name: str | None = None) -> None:
        t = Path(target)
        self.target = t
        self.path = t / lock_name if lock_name else t.parent / f".{t.name}.lock"
        self._fh = None
        while True:
            try:
                fh = open(self.path, "a+")  # noqa: SIM115 - held until release()
            except OSError as exc:
                raise InputError(f"{what} {target}: cannot create its lock file "
                                 f"{self.path} ({exc.strerror})") from None
            if not _try_lock(fh):
                try:
                    fh.seek(0)
                    who = fh.read(200).strip() or "another process"
                except OSError:
                    who = "another process"
                fh.close()
                raise InputError(f"{what} {target}: {who} is writing it now (lock "
                                 f"{self.path}); wait for it to end or give another name")
            # the previous holder may have removed the sidecar between our open and lock:
            # then we hold a lock on a file nobody else will see; open it afresh
            try:
                same = os.path.samestat(os.fstat(fh.fileno()), os.stat(self.path))
            except OSError:
                same = False
            if same:
                break
            fh.close()
        fh.seek(0)
        fh.truncate()
        fh.write(f"hydromodal process {os.getpid()}")
        fh.flush()
        self._fh = fh

    def release(self) -> None:
        """Remove the sidecar and release the lock (idempotent)."""
        fh, self._fh = self._fh, None
        if fh is None:
            return
        try:
            if os.path.samestat(os.fstat(fh.fileno()), os.stat(self.path)):
                os.unlink(self.path)
        except OSError:
            pass
        fh.close()

    def __enter__(self) -> OutputLock:
        return self

    def __exit__(self, *exc: object) -> None:
        self.release()


def _try_lock(fh) -> bool:
    """Take an exclusive non-blocking lock on an open file (False: someone holds it)."""
    try:
        import fcntl
    except ImportError:  # Windows
        import msvcrt

        try:
            fh.seek(0)
            msvcrt.locking(fh.fileno(), msvcrt.LK_NBLCK, 1)
            return True
        except OSError:
            return False
    try:
        fcntl.flock(fh.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
        return True
    except BlockingIOError:
        return False
