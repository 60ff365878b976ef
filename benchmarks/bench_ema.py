"""Whole automatic EMA on the default footbridge (or ``--structure``), each survey method.

Prints, per ``--survey`` method: rig time per stage, wall time, the identification
errors against the twin's truth and (``--dwell``) each dwell's phase check.  Asserts
nothing.
Run: ``PYTHONPATH=src .venv/bin/python benchmarks/bench_ema.py [--survey auto,stepped]
[--dwell] [--structure tests/data/structure-cable-stayed.toml --range 0.4:3.2]``
(the clean-world whole test as ``hydromodal ema run`` runs it: ``--survey auto --dwell``)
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
    ap.add_argument("--structure", help="structure TOML (default: the footbridge)")
    ap.add_argument("--range", default="1:10", help="START:STOP [Hz]")
    a = ap.parse_args()
    cfg = load_config("450kg")
    st = load_structure(a.structure)
    lo, hi = (float(v) for v in a.range.split(":"))
    run_ema(cfg, load_structure(), 1.5, 2.5, EmaSettings(dwell=False, line_spacing_hz=0.05))
    print(f"machine: {os.cpu_count()} cores; {st.name}, {lo:g}-{hi:g} Hz")
    for survey in a.survey.split(","):
        r = run_ema(cfg, st, lo, hi, settings=EmaSettings(survey=survey, dwell=a.dwell))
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
        for i, d in enumerate(r.dwells):
            if d:
                print(f"  dwell {i + 1}: phase {d['phase_deg']:+.1f}°, mode alone "
                      f"{d['mode_phase_deg']:+.1f}° ± {d['phase_std_deg']:.2f}°: "
                      f"{d['status']} {d['reason']}")
        if r.unexplained:
            print(f"  unexplained: {r.unexplained}")


if __name__ == "__main__":
    main()
