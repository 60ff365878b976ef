"""Cost of the lockstep block loop of several exciters (issue 22) against the
one-exciter block loop.

Case: the footbridge (4 modes, 6 accelerometers), controller at 5 kHz, a 2 mm sine at
3.4 Hz on every exciter, 10 ms blocks.  One exciter: ``SimulatedRig.run_block`` on
``structure-footbridge.toml`` (through a ``Controller``); N = 2: ``SimulatedRigGroup.
run_block`` on ``structure-footbridge-2x.toml`` (through a ``ControllerGroup``), every
tick two controller ticks, the group trip, two exciter plants and one structure.
Reported: the best of ``--repeat`` runs of ``--seconds`` simulated seconds, wall time
per simulated second and per tick, and the ratio N = 2 / one exciter (per tick of the
loop, i.e. per sample of the clock).  Prints figures; asserts nothing.

Run: ``.venv/bin/python benchmarks/bench_group_loop.py [--seconds S] [--repeat R]``
"""

from __future__ import annotations

import argparse
import time

from hydromodal.config import RigConfig
from hydromodal.control.params import Signal
from hydromodal.plant.structure import default_structure_path, load_structure
from hydromodal.rig.factory import make_rig_group, make_twin
from hydromodal.runtime.controller import Controller
from hydromodal.runtime.group import ControllerGroup


def one(cfg: RigConfig, seconds: float) -> float:
    ctl = Controller(cfg, make_twin(cfg, structure=load_structure()))
    ctl.close_loop()
    ctl.set_signal(Signal("sine", 0.002, 3.4))
    ctl.start_signal()
    ctl.advance(0.1)
    t0 = time.perf_counter()
    ctl.advance(seconds)
    return time.perf_counter() - t0


def group(cfg: RigConfig, seconds: float, path) -> float:
    st = load_structure(path)
    grp = ControllerGroup(cfg, make_rig_group("sim", cfg, st))
    grp.close_loop()
    grp.set_sines(3.4, [0.002] * len(st.exciter_points))
    grp.start_signals()
    grp.advance(0.1)
    t0 = time.perf_counter()
    grp.advance(seconds)
    assert not grp.any_tripped
    return time.perf_counter() - t0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=10.0)
    ap.add_argument("--repeat", type=int, default=5)
    args = ap.parse_args()
    cfg = RigConfig()
    fs = cfg.controller.rate_hz
    two = default_structure_path().with_name("structure-footbridge-2x.toml")
    one(cfg, 0.2)  # compile (numba's cache) outside the timing
    group(cfg, 0.2, two)
    w1 = min(one(cfg, args.seconds) for _ in range(args.repeat))
    w2 = min(group(cfg, args.seconds, two) for _ in range(args.repeat))
    n = args.seconds * fs
    print(f"footbridge, {fs:g} Hz, {args.seconds:g} s simulated, best of {args.repeat}")
    print(f"  one exciter   : {w1 / args.seconds * 1e3:7.1f} ms per simulated s, "
          f"{w1 / n * 1e6:6.2f} us per tick")
    print(f"  two exciters  : {w2 / args.seconds * 1e3:7.1f} ms per simulated s, "
          f"{w2 / n * 1e6:6.2f} us per tick")
    print(f"  ratio N=2 / N=1 per tick: {w2 / w1:.2f} "
          f"(real-time factor N=2: {args.seconds / w2:.0f}x)")


if __name__ == "__main__":
    main()
