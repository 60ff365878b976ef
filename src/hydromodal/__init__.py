"""hydromodal — servo-hydraulic exciter control, simulation and analysis for EMA.

SI units inside; the command line and the UI speak mm, Hz, mm/s and %.
"""

import hashlib as _hashlib
import os as _os
from pathlib import Path as _Path


def _numba_cache_dir() -> None:
    """Point numba's on-disk cache at a folder keyed by the package's source.

    Still needed with the typed records (checked, docs/model-notes.md §20b).  numba
    invalidates a cached function only when *its own* file changes: "Cache invalidation
    fails to recognize changes in symbols defined in a different file" and "Global
    variables are treated as constants" (numba developer docs, "Notes on Caching",
    Caching Limitations; the same in the user guide's jit.rst since numba PR #8359;
    numba issue #1833, open; the fixes, PRs #8396 and #9563, not merged).  The tick is
    cached with its callees (pid_update, generate, check ...) and the module constants
    it reads (GEN_SINE, TRIP_NONE, CONTROL ...) compiled in, all from other files: edit
    pid.py and a fixed cache hands back the old tick (measured).  A record *layout* change is safe
    on its own (the dtype is part of the signature numba keys its index on), a change
    of code or constant is not.  Keying the whole cache on a hash of every source file
    makes a stale compiled tick impossible; setting ``NUMBA_CACHE_DIR`` overrides it.
    """
    if "NUMBA_CACHE_DIR" in _os.environ:
        return
    root = _Path(__file__).parent
    h = _hashlib.sha1()
    for p in sorted(root.rglob("*.py")):
        h.update(p.read_bytes())
    base = _Path(_os.environ.get("XDG_CACHE_HOME", _Path.home() / ".cache"))
    _os.environ["NUMBA_CACHE_DIR"] = str(base / "hydromodal" / "numba" / h.hexdigest()[:16])


_numba_cache_dir()

from hydromodal.config import RigConfig, load_config  # noqa: E402

__all__ = ["RigConfig", "load_config", "__version__"]
__version__ = "0.1.0"
