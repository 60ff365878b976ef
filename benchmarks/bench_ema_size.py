"""Memory and time of the automatic EMA against the number of sensors and modes
(issue 24, Low: "500 sensors take 12.3 GB and 5 min (100: 2.9 GB), 300 modes did not
finish in 10 min").

Each case writes a structure TOML (a simply supported deck of length 1: sensors evenly
along two edges, mode r = sin(r pi x), alternately bending and torsion, frequencies spread
over the range) and runs ``hydromodal ema run`` on it in a child process on the simulated
rig; printed: the child's peak resident memory (``resource.getrusage(RUSAGE_CHILDREN)``,
``ru_maxrss``), its wall time and its exit status with the last line it printed.

    python benchmarks/bench_ema_size.py                       # 6 and 100 sensors, 4 modes
    python benchmarks/bench_ema_size.py --sensors 500         # one case
    python benchmarks/bench_ema_size.py --sensors 6 --modes 300 --range 1:40
    python benchmarks/bench_ema_size.py --sensors 100 --extra "--no-dwell"
"""

from __future__ import annotations

import argparse
import math
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path


def structure_toml(n_sensors: int, n_modes: int, f_lo: float, f_hi: float) -> str:
    """A deck with ``n_sensors`` accelerometers and ``n_modes`` modes in (f_lo, f_hi)."""
    half = max(1, n_sensors // 2)
    # positions off the nodes of the low orders: evenly spaced, shifted by an irrational
    # fraction of the spacing (sin(n pi x) is then never 0 at every sensor)
    xs = [(k + 0.5 + 0.1 * math.sqrt(2)) / (half + 0.5) for k in range(half)]
    sensors = [(f"A{k + 1}", x, 1) for k, x in enumerate(xs)]
    sensors += [(f"B{k + 1}", x, -1) for k, x in enumerate(xs)][: n_sensors - half]
    lines = [f'name = "deck-{n_sensors}s-{n_modes}m"', 'exciter_point = "X"', ""]
    span = f_hi - f_lo
    for r in range(n_modes):
        f = f_lo + span * (r + 0.5) / n_modes
        n = r // 2 + 1  # bending / torsion pairs of the same order
        torsion = r % 2 == 1

        def phi(x, side, n=n, torsion=torsion):
            return math.sin(n * math.pi * x) * (side if torsion else 1)

        # the mount at x = 0.3 on edge A, never on a node of the first modes
        shape = {"X": round(phi(0.3 + 0.01 * (r % 7), 1), 4) or 0.05}
        shape.update({name: round(phi(x, side), 4) for name, x, side in sensors})
        body = ", ".join(f"{k} = {v}" for k, v in shape.items())
        lines += ["[[mode]]", f'name = "mode {r + 1}"', f"frequency_hz = {f:.6g}",
                  "damping_ratio = 0.01", "modal_mass_kg = 30000.0", f"shape = {{ {body} }}",
                  ""]
    for name, _, _ in sensors:
        lines += ["[[sensor]]", f'name = "{name}"', "noise_density_m_s2_rthz = 1.0e-5",
                  "range_m_s2 = 50.0", ""]
    return "\n".join(lines)


def run_case(n_sensors: int, n_modes: int, rng: str, extra: list[str], timeout_s: float):
    lo, hi = (float(v) for v in rng.split(":"))
    with tempfile.TemporaryDirectory() as tmp:
        st = Path(tmp) / "structure.toml"
        st.write_text(structure_toml(n_sensors, n_modes, lo, hi))
        cmd = [sys.executable, "-m", "hydromodal.cli", "ema", "run", "--structure", str(st),
               "--range", rng, "--out", str(Path(tmp) / "out"), "--quiet", *extra]
        before = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss
        t0 = time.perf_counter()
        try:
            p = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout_s)
            code, text = p.returncode, (p.stdout + p.stderr).strip().splitlines()
        except subprocess.TimeoutExpired:
            code, text = "timeout", [f"killed after {timeout_s:.0f} s"]
        wall = time.perf_counter() - t0
        peak = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss
    # ru_maxrss of the children is the largest child so far: a case smaller than an
    # earlier one cannot be told apart (run the cases from small to large)
    peak_mb = peak / 1024 if peak > before else float("nan")
    first = text[0] if text else ""
    print(f"{n_sensors:5d} sensors {n_modes:4d} modes {rng:>7}: peak RSS {peak_mb:8.0f} MB, "
          f"wall {wall:7.1f} s, exit {code}: {first[:110]}", flush=True)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--sensors", type=int, nargs="+", default=[6, 100])
    ap.add_argument("--modes", type=int, default=4)
    ap.add_argument("--range", default="1:10")
    ap.add_argument("--extra", default="", help="more `ema run` options, one string")
    ap.add_argument("--timeout", type=float, default=1200.0)
    a = ap.parse_args()
    print(f"hydromodal ema run on the simulated rig ({os.cpu_count()} CPUs)")
    for n in sorted(a.sensors):
        run_case(n, a.modes, a.range, a.extra.split(), a.timeout)


if __name__ == "__main__":
    main()
