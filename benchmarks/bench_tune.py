"""The whole tuning campaign: 17 conditions (Table 2.3) x 2 load masses x 2 models.

Prints the wall time with all cores and with one (the ratio is the parallel speed-up),
after a warm-up that compiles/loads the numba cache.  Asserts nothing.

Run: ``.venv/bin/python benchmarks/bench_tune.py``
"""

from __future__ import annotations

import os
import time

from hydromodal.config import RigConfig
from hydromodal.tuning.procedure import table_2_3_conditions, tune_campaign


def main() -> None:
    base = RigConfig()
    conds = table_2_3_conditions()
    cases = [(base.with_load_mass(m), model) for m in (0.0, 450.0)
             for model in ("linear", "nonlinear")]
    tune_campaign(cases[:1], conds[:1], workers=1)  # warm-up
    n = len(cases) * len(conds)
    print(f"machine: {os.cpu_count()} cores; campaign of {n} conditions, every step of §2.3.4")
    t0 = time.perf_counter()
    runs = tune_campaign(cases, conds, workers=os.cpu_count())
    t_all = time.perf_counter() - t0
    print(f"all cores: {t_all:.1f} s ({t_all / n * 1e3:.0f} ms per condition)")
    t0 = time.perf_counter()
    tune_campaign(cases, conds, workers=1)
    t_one = time.perf_counter() - t0
    print(f"one core: {t_one:.1f} s -> speed-up {t_one / t_all:.2f}x on {os.cpu_count()} cores")
    worst = max(abs(c.compensated.main_harmonic_error_pct if c.compensated else 0)
                for r in runs if r.model == "nonlinear" for c in r.conditions)
    print(f"non-linear model: worst compensated main-harmonic error {worst:.5f} %")


if __name__ == "__main__":
    main()
