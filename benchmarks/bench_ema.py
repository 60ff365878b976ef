"""Whole automatic EMA on the default footbridge, each survey method.

Prints, per ``--survey`` method: rig time per stage, wall time, and the identification
errors against the twin's truth.  Asserts nothing.
Run: ``PYTHONPATH=src .venv/bin/python benchmarks/bench_ema.py [--survey auto,stepped]``
"""

from __future__ import annotations

import argparse
import os

from hydromodal.config import load_config
from hydromodal.ema.run import EmaSettings, compare_with_truth, run_ema
from hydromodal.plant.structure import load_structure


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--survey", default="auto,multisine,stepped")
    ap.add_argument("--dwell", action="store_true")
    a = ap.parse_args()
    cfg = load_config("450kg")
    st = load_structure()
    run_ema(cfg, st, 1.5, 2.5, EmaSettings(dwell=False, line_spacing_hz=0.05))  # warm-up
    print(f"machine: {os.cpu_count()} cores; default footbridge, 1-10 Hz")
    for survey in a.survey.split(","):
        r = run_ema(cfg, st, settings=EmaSettings(survey=survey, dwell=a.dwell))
        survey_s = sum(s["rig_time_s"] for s in r.stages if s["stage"] != "dwells")
        print(f"--survey {survey}: {len(r.survey.freqs)} FRF points, survey {survey_s:.0f} s "
              f"({survey_s / 60:.1f} min) of rig time, whole test {r.simulated_s:.0f} s in "
              f"{r.wall_s:.1f} s wall ({r.simulated_s / r.wall_s:.0f}x real time); stages "
              + ", ".join(f"{s['stage']} {s['rig_time_s']:.0f} s/{s['points']} pts"
                          for s in r.stages))
        for m, c in zip(r.modes, compare_with_truth(r, st), strict=True):
            print(f"  {m.frequency_hz:8.4f} Hz  df {c['frequency_error_pct']:+.4f} %  "
                  f"zeta {m.damping_ratio * 100:.3f} % (d {c['damping_error_pct']:+.2f} %)  "
                  f"MAC {c['mac']:.5f}  confidence {m.confidence}")
        if r.unexplained:
            print(f"  unexplained: {r.unexplained}")


if __name__ == "__main__":
    main()
