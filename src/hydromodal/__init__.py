"""hydromodal — servo-hydraulic exciter control, simulation and analysis for EMA.

SI units inside; the command line and the UI speak mm, Hz, mm/s and %.
"""

import hashlib as _hashlib
import os as _os
from pathlib import Path as _Path


def _numba_cache_dir() -> None:
    """Point numba's on-disk cache at a folder keyed by the package's source.

    numba invalidates a cached function when its own file changes, not when a function
    it calls or a constant it reads changes in another module; keying the whole cache on
    a hash of every source file makes a stale compiled tick impossible.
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
