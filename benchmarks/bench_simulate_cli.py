"""Whole-process cost of ``hydromodal simulate``: ``--duration 101`` against ``--duration 1``.

Issue 9 asks the 100 extra simulated seconds (the simulation *and* its analysis) to cost
at most 0.1 s of wall time.  Runs both commands alternately ``--repeat`` times as whole
processes (numba cache warm) and prints the best and median wall times and their
difference.  Prints figures; asserts nothing.

Run: ``.venv/bin/python benchmarks/bench_simulate_cli.py [--repeat 7]``
"""

from __future__ import annotations

import argparse
import statistics
import subprocess
import sys
import time


def one(duration: float) -> float:
    cmd = [sys.executable, "-m", "hydromodal.cli", "simulate", "sine", "--frequency", "2",
           "--amplitude", "10", "--duration", f"{duration:g}", "--json"]
    t0 = time.perf_counter()
    subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL)
    return time.perf_counter() - t0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=7)
    args = ap.parse_args()
    one(1.0)  # compile / load the cache
    short, long_ = [], []
    for _ in range(args.repeat):
        short.append(one(1.0))
        long_.append(one(101.0))
    for name, v in (("--duration 1", short), ("--duration 101", long_)):
        print(f"{name:>15}: best {min(v):.3f} s, median {statistics.median(v):.3f} s")
    print(f"100 extra simulated seconds cost {min(long_) - min(short):+.3f} s (best vs best), "
          f"{statistics.median(long_) - statistics.median(short):+.3f} s (median vs median)")


if __name__ == "__main__":
    main()
