"""Fill numba's on-disk compile cache: every compiled entry point, once.

``hydromodal warmup`` runs a few milliseconds of each path that reaches compiled code
(the block loop of the simulated rig with both plant models, the per-sample hardware
path, the structure-coupled rig and the stand-alone simulator), so that the first real
command after an install does not spend 10-15 s compiling.  The Makefile's install step
calls it.  The cache lives under ``$NUMBA_CACHE_DIR`` (set by :mod:`hydromodal` from a hash
of the package's sources, so an edited source compiles afresh).
"""

from __future__ import annotations

import argparse
import os
import sys
import time

from hydromodal.cli.common import emit


def _dispatchers() -> list:
    from numba.core.registry import CPUDispatcher

    out = []
    for name, mod in list(sys.modules.items()):
        if not name.startswith("hydromodal") or mod is None:
            continue
        for obj in vars(mod).values():
            if isinstance(obj, CPUDispatcher) and obj.__module__ == name:
                out.append(obj)
    return list({id(d): d for d in out}.values())


def warmup() -> dict:
    """Compile (or load from the cache) every compiled function; report what it took."""
    t0 = time.perf_counter()
    from hydromodal.config import RigConfig
    from hydromodal.control.params import Signal
    from hydromodal.plant.structure import load_structure
    from hydromodal.rig.factory import make_twin
    from hydromodal.rig.simulate import simulate, simulate_solve_ivp
    from hydromodal.runtime.controller import Controller

    t_import = time.perf_counter() - t0
    cfg = RigConfig()
    for model in ("nonlinear", "linear"):
        ctl = Controller(cfg, make_twin(cfg, model))
        ctl.advance(0.02)
        ctl.start_motion()
        ctl.advance(0.02)
        simulate(cfg, Signal("step", 1e-3), 0.01, model)
        simulate(cfg, Signal("sine", 1e-3, 5.0), 0.01, model)
        simulate_solve_ivp(cfg, Signal("step", 1e-3), 4e-4, model)
    Controller.on_twin(cfg, per_sample=True).advance(0.002)
    st = load_structure(None)
    ctl = Controller(cfg, rig=make_twin(cfg, structure=st))
    ctl.advance(0.02)
    # the EMA's broadband survey: the tick compiled with a waveform table
    import numpy as np

    ctl.start_motion()
    ctl.set_signal(Signal("wave", 1e-3, 1.0, waveform=np.sin(np.linspace(0, 6.28, 5000))))
    ctl.start_signal()
    ctl.advance(0.02)
    ds = _dispatchers()
    inlined = sorted(f"{d.__module__}.{d.__name__}" for d in ds if not d.signatures)
    return {"seconds": time.perf_counter() - t0, "import_s": t_import,
            "entry_points": len(ds) - len(inlined), "functions": len(ds),
            # helpers only ever called from compiled code are compiled into their callers
            "inlined_helpers": inlined, "cache_dir": os.environ.get("NUMBA_CACHE_DIR", "")}


def cmd_warmup(args: argparse.Namespace) -> int:
    """Fill numba's compile cache (the install step runs this)."""
    r = warmup()
    emit(r, args.json, f"compiled code ready in {r['seconds']:.1f} s ({r['entry_points']} "
          f"functions compiled or loaded; cache {r['cache_dir']})")
    return 0


def add_parsers(sub) -> None:
    """Register ``hydromodal warmup``."""
    w = sub.add_parser("warmup", help="compile the loop once (fills the cache; make does it)")
    w.add_argument("--json", action="store_true")
    w.set_defaults(func=cmd_warmup)
