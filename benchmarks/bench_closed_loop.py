"""Closed-loop simulator speed: compiled block loop vs scipy ``solve_ivp`` (LSODA).

Case (issue 2): 10 s non-linear closed-loop sine, 2 Hz, 31.66 mm, P-only Kp = 1, 0 kg,
controller at 5 kHz.  The peer runs the same controller tick (compiled) and integrates the
same plant right-hand side between ticks with LSODA at tolerances chosen to give the same
accuracy as ours against a DOP853 reference at rtol 1e-12.  Prints figures; asserts
nothing.

The structure-coupled loop (footbridge, 4 modes, 6 accelerometers) is timed plain and
with every field condition of issue 19 on (``benchmarks/structure-footbridge-field.toml``:
ambient forces at three points, a nonlinear mode, damping coupling, drift, fixture mass
and six sensor faults); the issue's target is at most 2x the plain coupled loop's cost.

Run: ``.venv/bin/python benchmarks/bench_closed_loop.py [--peer-seconds S]``
"""

from __future__ import annotations

import argparse
import os
import time
from pathlib import Path

import numpy as np

from hydromodal.config import RigConfig
from hydromodal.control.params import Signal, controller_params, controller_state
from hydromodal.plant.structure import load_structure
from hydromodal.rig.simulate import simulate, simulate_solve_ivp, with_gains
from hydromodal.rig.simulated import SimulatedRig


def peer(cfg: RigConfig, sig: Signal, duration: float, method: str, rtol: float,
         atol: float) -> tuple[np.ndarray, float]:
    """Same loop, plant by solve_ivp between ticks; positions and wall time."""
    t0 = time.perf_counter()
    xs = simulate_solve_ivp(cfg, sig, duration, "nonlinear", method, rtol, atol)
    return xs, time.perf_counter() - t0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--peer-seconds", type=float, default=2.0,
                    help="simulated seconds for the (slow) peer runs; the ratio is per second")
    ap.add_argument("--repeat", type=int, default=7)
    args = ap.parse_args()

    cfg = with_gains(RigConfig(), kp=1.0, td=0.0)
    sig = Signal("sine", 0.03166, 2.0)
    duration = 10.0
    simulate(cfg, sig, 0.01)  # compile / load cache
    walls = [simulate(cfg, sig, duration, "nonlinear").sim_wall_s for _ in range(args.repeat)]
    ours = min(walls)
    print(f"machine: {os.cpu_count()} cores; hydromodal block loop, one core")
    print(f"case: 10 s non-linear closed-loop sine 2 Hz 31.66 mm, Kp 1, 0 kg, 5 kHz "
          f"({int(duration * 5000)} ticks)")
    print(f"hydromodal: best {ours * 1e3:.2f} ms, median {np.median(walls) * 1e3:.2f} ms "
          f"-> {duration / ours:.0f}x real time (best), "
          f"{duration / np.median(walls):.0f}x (median)")

    # The same loop with the exciter standing on a structure (the footbridge's modal
    # model, 6 modes, 6 accelerometers and the load cell recorded): one plant, coupling on.
    st = load_structure(None)

    def on(structure, sensor_noise=True):
        best = []
        for _ in range(args.repeat):
            rig = SimulatedRig(cfg, manifold_open=True, structure=structure)
            if not sensor_noise:
                rig.noise[:] = 0.0
            cp, cs = controller_params(cfg, sig), controller_state()
            t0 = time.perf_counter()
            rig.run_block(cs, cp, int(duration * 5000))
            best.append(time.perf_counter() - t0)
        return min(best), rig.nsub

    on(st)
    plain, n0 = on(None)
    coupled, n1 = on(st)
    quiet, _ = on(st, sensor_noise=False)
    print(f"structure-coupled twin ({len(st.modes)} modes, {len(st.sensors)} sensors, "
          f"{n1} plant sub-steps vs {n0}): {duration / coupled:.0f}x real time vs "
          f"{duration / plain:.0f}x plain -> {coupled / plain:.2f}x the plain loop's cost; "
          f"without the accelerometers' noise draws {quiet / plain:.2f}x")

    # Issue 19: the same coupled loop with every field condition on (construction, i.e.
    # the ambient filters' warm-up and the stationary start, is timed apart).  The two are
    # timed interleaved in CPU time of this process (robust on a shared machine).
    fst = load_structure(Path(__file__).with_name("structure-footbridge-field.toml"))

    def cpu(structure):
        rig = SimulatedRig(cfg, manifold_open=True, structure=structure)
        cp, cs = controller_params(cfg, sig), controller_state()
        t0 = time.process_time()
        rig.run_block(cs, cp, int(duration * 5000))
        return time.process_time() - t0

    cpu(fst)
    pairs = [(cpu(st), cpu(fst)) for _ in range(args.repeat)]
    c_plain = min(p[0] for p in pairs)
    c_field = min(p[1] for p in pairs)
    t0 = time.perf_counter()
    SimulatedRig(cfg, manifold_open=True, structure=fst)
    build = time.perf_counter() - t0
    print(f"field conditions all on ({fst.name}: {len(fst.field.ambient)} ambient sources, "
          f"nonlinear mode, damping coupling, drift, fixture mass, "
          f"{sum(s.fault is not None for s in fst.sensors)} sensor faults): CPU "
          f"{c_field * 1e3:.1f} ms vs {c_plain * 1e3:.1f} ms plain coupled (best of "
          f"{args.repeat}) -> {c_field / c_plain:.2f}x the plain coupled loop's cost "
          f"(target <= 2x); median ratio {np.median([b / a for a, b in pairs]):.2f}x; "
          f"twin construction {build * 1e3:.0f} ms")

    # Accuracy of both against a tight DOP853 reference on the peer window.
    T = args.peer_seconds
    ref, _ = peer(cfg, sig, T, "DOP853", 1e-12, 1e-16)
    res = simulate(cfg, sig, T, "nonlinear")
    err_ours = float(np.max(np.abs(res.position - ref)))
    print(f"accuracy vs DOP853 (rtol 1e-12) over {T:g} s: hydromodal max |dx| = "
          f"{err_ours * 1e9:.3f} nm")
    for rtol, atol in ((1e-6, 1e-9), (1e-8, 1e-11), (1e-10, 1e-13)):
        xs, wall = peer(cfg, sig, T, "LSODA", rtol, atol)
        err = float(np.max(np.abs(xs - ref)))
        per_s_peer = wall / T
        per_s_ours = ours / duration
        print(f"LSODA rtol {rtol:g} atol {atol:g}: {wall:.2f} s for {T:g} s simulated "
              f"({T / wall:.2f}x real time), max |dx| = {err * 1e9:.3f} nm; "
              f"hydromodal is {per_s_peer / per_s_ours:.0f}x faster")


if __name__ == "__main__":
    main()
