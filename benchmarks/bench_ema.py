"""Whole automatic EMA on the default footbridge: survey, identification, dwells.

Prints the simulated and wall times and the identification errors.  Asserts nothing.
Run: ``.venv/bin/python benchmarks/bench_ema.py``
"""

from __future__ import annotations

import os

from hydromodal.config import load_config
from hydromodal.ema.run import compare_with_truth, run_ema
from hydromodal.plant.structure import load_structure


def main() -> None:
    cfg = load_config("450kg")
    st = load_structure()
    run_ema(cfg, st, 1.8, 1.9, 0.05)  # warm-up: compile or load the cache
    r = run_ema(cfg, st)
    print(f"machine: {os.cpu_count()} cores; default footbridge, 1-10 Hz, 0.05 Hz survey + zoom")
    print(f"{len(r['survey'].freqs)} FRF points + {len(r['modes'])} dwells: "
          f"{r['simulated_s']:.0f} s simulated in {r['wall_s']:.1f} s wall "
          f"({r['simulated_s'] / r['wall_s']:.0f}x real time)")
    for m, c in zip(r["modes"], compare_with_truth(r, st), strict=True):
        print(f"  {m.frequency_hz:8.4f} Hz  df {c['frequency_error_pct']:+.4f} %  "
              f"zeta {m.damping_ratio * 100:.3f} % (d {c['damping_error_pct']:+.2f} %)  "
              f"MAC {c['mac']:.5f}")


if __name__ == "__main__":
    main()
