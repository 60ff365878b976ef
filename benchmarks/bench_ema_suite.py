"""The automatic EMA on random structures nobody tuned for, through the simulated rig.

Each structure of :func:`hydromodal.ema.generator.random_structures` is mounted on the
structure-coupled twin (450 kg reaction mass) and tested by ``run_ema`` as a user would
(``--survey auto`` by default: broadband multisine, then stepped-sine refinement where the
fit asks for it; no dwells unless ``--dwell``).  Scored against the truth with
:mod:`hydromodal.ema.validation` and printed:

* share of detectable modes found (resonant response >= 20 dB over the sensor noise),
  spurious modes, frequency / damping / MAC error distributions;
* rig time (test time on the twin) and wall time per structure.

Run: ``PYTHONPATH=src .venv/bin/python benchmarks/bench_ema_suite.py [--n 50] [--jobs 2]``
"""

from __future__ import annotations

import argparse
import time
from concurrent.futures import ProcessPoolExecutor

import numpy as np


def one(args):
    seed, survey, dwell = args
    from hydromodal.config import load_config
    from hydromodal.ema import generator as gen
    from hydromodal.ema.run import EmaSettings, run_ema
    from hydromodal.ema.validation import score

    st = gen.random_structure(seed)
    cfg = load_config("450kg")
    t = time.perf_counter()
    try:
        r = run_ema(cfg, st, 1.0, 10.0, EmaSettings(survey=survey, dwell=dwell))
    except Exception as exc:  # noqa: BLE001 - a failed structure is a result of the suite
        return {"seed": seed, "error": repr(exc), "modes": len(st.modes)}
    sc = score(st, r.modes)
    survey_s = sum(s["rig_time_s"] for s in r.stages if s["stage"] != "dwells")
    return {"seed": seed, "name": st.name, "modes": len(st.modes), "sensors": len(st.sensors),
            "det": sc.detectable, "found": sc.found, "spurious": sc.spurious,
            "rows": sc.rows, "missed": sc.missed, "bad": sc.bad, "rig_s": survey_s,
            "total_rig_s": r.simulated_s, "wall_s": time.perf_counter() - t,
            "stages": [(s["stage"], round(s["rig_time_s"]), s["points"]) for s in r.stages],
            "unexplained": r.unexplained, "trips": r.trips}


def stats(v):
    v = np.abs(np.asarray(v, float))
    if v.size == 0:
        return "none"
    return f"median {np.median(v):.3g}  p95 {np.percentile(v, 95):.3g}  max {np.max(v):.3g}"


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--n", type=int, default=50)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--survey", default="auto")
    ap.add_argument("--dwell", action="store_true")
    ap.add_argument("--jobs", type=int, default=1)
    ap.add_argument("--verbose", action="store_true")
    a = ap.parse_args()
    jobs = [(a.seed + k, a.survey, a.dwell) for k in range(a.n)]
    t0 = time.perf_counter()
    res = []
    with ProcessPoolExecutor(a.jobs) as ex:
        for r in ex.map(one, jobs):
            res.append(r)
            if a.verbose and "error" not in r:
                print(f"  {r['name']}: found {r['found']}/{r['det']} spurious {r['spurious']}"
                      f" rig {r['rig_s']:.0f} s wall {r['wall_s']:.1f} s {r['stages']}",
                      flush=True)
    ok = [r for r in res if "error" not in r]
    for r in res:
        if "error" in r:
            print(f"seed {r['seed']}: ERROR {r['error']}")
        elif r["missed"] or r["spurious"] or r["bad"] or r["trips"]:
            print(f"{r['name']}: {r['modes']} modes, {r['sensors']} sensors: found "
                  f"{r['found']}/{r['det']}, spurious {r['spurious']}, missed {r['missed']}, "
                  f"bad {r['bad']}, unexplained {r['unexplained']}, trips {r['trips']}, "
                  f"stages {r['stages']}")
    rows = [x for r in ok for x in r["rows"]]
    det = sum(r["det"] for r in ok)
    found = sum(r["found"] for r in ok)
    print(f"structures {len(res)} ({len(res) - len(ok)} failed), detectable modes {det}, "
          f"found {found} ({100 * found / max(det, 1):.1f} %), spurious "
          f"{sum(r['spurious'] for r in ok)}")
    print(f"frequency error [%]: {stats([x['df_pct'] for x in rows])}")
    print(f"damping error [%]:   {stats([x['dz_pct'] for x in rows])}")
    print(f"1 - MAC:             {stats([1 - x['mac'] for x in rows])}")
    print(f"survey rig time [s]: {stats([r['rig_s'] for r in ok])} "
          f"(> 1800 s: {sum(r['rig_s'] > 1800 for r in ok)})")
    print(f"wall time per structure [s]: {stats([r['wall_s'] for r in ok])}")
    print(f"suite wall time: {time.perf_counter() - t0:.0f} s on {a.jobs} process(es)")


if __name__ == "__main__":
    main()
