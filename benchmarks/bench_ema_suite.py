"""The automatic EMA on random structures nobody tuned for, through the simulated rig.

Each structure of :func:`hydromodal.ema.generator.random_structures` is mounted on the
structure-coupled twin (450 kg reaction mass) and tested by ``run_ema`` as a user would
(``--survey auto`` by default: broadband multisine, then stepped-sine refinement where the
fit asks for it; no dwells unless ``--dwell``).  Scored against the truth with
:mod:`hydromodal.ema.validation` and printed:

* share of detectable modes found (resonant response >= 20 dB over the sensor noise),
  spurious modes, frequency / damping / MAC error distributions;
* rig time (test time on the twin) and wall time per structure.

``--field``: each structure also gets field conditions drawn by the generator (ambient
load at 0-1 of the exciter's response, amplitude-dependent modes, damping coupling,
drift, 0-2 sensor faults; ``random_structure(seed, field=True)``) and is
tested with the default settings (dwells on: they are the linearity check), scored by
:mod:`hydromodal.ema.field_score`: found / spurious against the detectable modes (10 dB
over ambient and sensor noise), the coverage of the reported 95 % intervals of frequency
and damping, every flag's detections and false alarms, and the rig time against the same
structure without field conditions (run as well, same settings).  ``--json`` prints one
object: ``detectable``, ``found``, ``spurious``, ``coverage_frequency``,
``coverage_damping``, ``flags`` = {kind: {injected, detected, false}} and the clean-world
figures beside them.

``--exciters 2`` (issue 22): instead, the symmetric structures of
:func:`hydromodal.ema.generator.symmetric_structure` (seeds ``seed .. seed + n - 1``: even
seeds a repeated pair, odd seeds a 0.1 %-split pair; exciter points ``X`` and ``X2``),
each tested twice on the twin: **SIMO** -- ``run_ema`` as ``ema run`` on a one-exciter
structure (``X`` alone: the one-exciter twin drives the first exciter point; ``--survey
auto``, no dwells) -- and **MIMO** -- ``run_mimo_ema`` on the two-exciter twin group (the
Hadamard multisine survey, H1 MIMO, poly-reference); **sdypy-EMA** 0.31 is run on the
MIMO run's FRF matrix as the peer (its ``lscf`` on every FRF stacked, one scalar
denominator: it has no matrix-denominator poly-reference estimator; poles picked with the
truth's help; ``bench_mimo_id.sdypy_modes``).  Scored by ``bench_mimo_id.match``: a true
mode found within 0.5 % in frequency, 10 % in damping, MAC >= 0.95; per pair the members
found and the MAC between their identified shapes (<= 0.1 to count as separated);
spurious: identified modes matched to no true mode.  ``--kind degenerate``: equal poles
(a two-dimensional eigenspace), the pair's members scored with the shape's projection on
the pair's span.  ``--json``: one object per seed and the totals.

Run: ``PYTHONPATH=src .venv/bin/python benchmarks/bench_ema_suite.py [--n 50] [--jobs 2]
[--field] [--json] [--out DIR] [--exciters 2]`` (``--out``: each seed's result kept as
``DIR/seed-N.json`` and reused, so a long field suite can be resumed; delete the folder
after a code change).
"""

from __future__ import annotations

import argparse
import json
import math
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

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


def one_field(seed, linearity_budget=0.0, nonlinear=False):
    """One structure in field conditions and the same one in the clean world
    (``linearity_budget``: :attr:`EmaSettings.linearity_budget`, both worlds); with
    ``nonlinear`` the field world only, 1-2 modes made amplitude-dependent at the dwells'
    amplitude (:func:`generator.nonlinear_at_test`)."""
    from hydromodal.config import load_config
    from hydromodal.ema import generator as gen
    from hydromodal.ema.field_score import score_field
    from hydromodal.ema.run import EmaSettings, run_ema
    from hydromodal.ema.validation import score

    cfg = load_config("450kg")
    out = {"seed": seed, "linearity_budget": linearity_budget, "nonlinear": nonlinear}
    worlds = [("field", gen.random_structure(seed, field=True)),
              ("clean", gen.random_structure(seed))]
    if nonlinear:
        worlds = [("field", gen.nonlinear_at_test(worlds[0][1], seed))]
    for world, st in worlds:
        t = time.perf_counter()
        try:
            r = run_ema(cfg, st, 1.0, 10.0, EmaSettings(linearity_budget=linearity_budget))
        except Exception as exc:  # noqa: BLE001 - a failed structure is a result
            out[world] = {"error": repr(exc)}
            continue
        sc = score_field(st, r, seed=cfg.simulated_rig.seed) if world == "field" else \
            _clean(score(st, r.modes))
        out[world] = {**sc, "rig_s": r.simulated_s, "wall_s": time.perf_counter() - t,
                      "flags_raised": [f.to_json() for f in r.flags], "name": st.name,
                      "stages": [(s["stage"], round(s["rig_time_s"])) for s in r.stages],
                      # what the EMA said, for a look at a seed without running it again
                      "modes": [_brief(m) for m in r.modes],
                      "candidates": [_brief(m) for m in r.candidates],
                      "linearity": r.checks.get("linearity")}
        out[world].pop("injected", None)
        if world == "field":
            out["injected"] = sc.get("injected")
    return out


def _brief(m) -> dict:
    return {"frequency_hz": m.frequency_hz, "damping_ratio": m.damping_ratio,
            "frequency_std_hz": m.frequency_std_hz, "damping_std": m.damping_std,
            "stable_orders": m.stable_orders, "significance": m.significance,
            "confidence": m.confidence, "mpc": m.mpc}


def _clean(sc):
    return {"detectable": sc.detectable, "found": sc.found, "spurious": sc.spurious,
            "rows": sc.rows, "missed": sc.missed, "flags": {}}


def _cached(out: str | None, seed: int, lin: float = 0.0, nonlinear: bool = False):
    """Function computing one seed, reading and writing ``OUT/seed-N.json`` when ``out``."""
    if out is None:
        return one_field(seed, lin, nonlinear)
    path = Path(out) / f"seed-{seed}.json"
    if path.exists():
        r = json.loads(path.read_text())
        if r.get("linearity_budget", 0.0) != lin or r.get("nonlinear", False) != nonlinear:
            raise SystemExit(f"{path}: kept with --linearity-budget "
                             f"{r.get('linearity_budget', 0.0):g}"
                             f"{' --nonlinear' if r.get('nonlinear') else ''}, asked "
                             f"{lin:g}{' --nonlinear' if nonlinear else ''}: use "
                             "another --out")
        return r
    r = one_field(seed, lin, nonlinear)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(r, default=_plain))
    return json.loads(path.read_text())


def _plain(x):
    if isinstance(x, np.generic):
        return x.item()
    if isinstance(x, np.ndarray):
        return x.tolist()
    raise TypeError(type(x).__name__)


def field_main(a) -> None:
    jobs = [a.seed + k for k in range(a.n)]
    t0 = time.perf_counter()
    res = []
    if a.summary_only:  # what a (still running) suite has kept so far
        jobs = []
        res = [json.loads(p.read_text()) for p in sorted(
            Path(a.out).glob("seed-*.json"), key=lambda p: int(p.stem.split("-")[1]))]
    with ProcessPoolExecutor(max(1, a.jobs)) as ex:
        for r in ex.map(_cached, [a.out] * len(jobs), jobs, [a.linearity_budget] * len(jobs),
                        [a.nonlinear] * len(jobs)):
            res.append(r)
            if a.verbose:
                f = r.get("field", {})
                print(f"  seed {r['seed']}: found {f.get('found')}/{f.get('detectable')} "
                      f"spurious {f.get('spurious')} rig {f.get('rig_s', 0):.0f} s "
                      f"(clean {r.get('clean', {}).get('rig_s', 0):.0f} s) flags "
                      f"{[x['kind'] + ':' + x['subject'] for x in f.get('flags_raised', [])]}"
                      f" injected {r.get('injected')}", flush=True)
    summary = {}
    worlds = ("field",) if a.nonlinear else ("field", "clean")
    for world in worlds:
        ok = [r[world] for r in res if "error" not in r.get(world, {"error": 1})]
        rows = [x for r in ok for x in r["rows"]]
        flags: dict = {}
        for r in ok:
            for k, v in r["flags"].items():
                d = flags.setdefault(k, {"injected": 0, "detected": 0, "false": 0})
                for q in d:
                    d[q] += v[q]
        summary[world] = {
            "structures": len(res), "failed": len(res) - len(ok),
            "detectable": sum(r["detectable"] for r in ok),
            "found": sum(r["found"] for r in ok),
            "spurious": sum(r["spurious"] for r in ok),
            "coverage_frequency": float(np.mean([x["cover_f"] for x in rows]))
            if rows and "cover_f" in rows[0] else None,
            "coverage_damping": float(np.mean([x["cover_z"] for x in rows]))
            if rows and "cover_z" in rows[0] else None,
            "frequency_error_pct_max": float(np.max(np.abs([x["df_pct"] for x in rows])))
            if rows else None,
            "frequency_error_pct_median": float(np.median(np.abs([x["df_pct"] for x in rows])))
            if rows else None,
            "damping_error_pct_median": float(np.median(np.abs([x["dz_pct"] for x in rows])))
            if rows else None,
            "rig_time_s_median": float(np.median([r["rig_s"] for r in ok])) if ok else None,
            "flags": flags}
    ratio = [r["field"]["rig_s"] / r["clean"]["rig_s"] for r in res
             if "rig_s" in r.get("field", {}) and "rig_s" in r.get("clean", {})]
    summary["field"]["rig_time_ratio_max"] = float(np.max(ratio)) if ratio else None
    summary["field"]["rig_time_ratio_median"] = float(np.median(ratio)) if ratio else None
    summary["wall_s"] = time.perf_counter() - t0
    if a.json:
        print(json.dumps({**summary["field"], "clean": summary.get("clean"),
                          "wall_s": summary["wall_s"]}))
        return
    for r in res:
        for world in worlds:
            w = r.get(world, {})
            if "error" in w:
                print(f"seed {r['seed']} {world}: ERROR {w['error']}")
            elif w.get("missed") or w.get("spurious"):
                print(f"seed {r['seed']} {world}: found {w['found']}/{w['detectable']}, "
                      f"spurious {w['spurious']}, missed {w['missed']}")
    for world in worlds:
        s = summary[world]
        print(f"[{world}] structures {s['structures']} ({s['failed']} failed), detectable "
              f"{s['detectable']}, found {s['found']} "
              f"({100 * s['found'] / max(s['detectable'], 1):.1f} %), spurious "
              f"{s['spurious']}; |Δf| median {s['frequency_error_pct_median']:.3g} % max "
              f"{s['frequency_error_pct_max']:.3g} %; |Δζ| median "
              f"{s['damping_error_pct_median']:.3g} %; rig time median "
              f"{s['rig_time_s_median']:.0f} s")
        if world == "field":
            rt = (f"; rig time field/clean median {s['rig_time_ratio_median']:.2f} max "
                  f"{s['rig_time_ratio_max']:.2f}" if s["rig_time_ratio_max"] is not None
                  else "")
            print(f"[field] 95 % interval coverage: frequency "
                  f"{100 * s['coverage_frequency']:.1f} %, damping "
                  f"{100 * s['coverage_damping']:.1f} %{rt}")
            for k, v in sorted(s["flags"].items()):
                print(f"[field] flag {k:20s} injected {v['injected']:3d}  detected "
                      f"{v['detected']:3d}  false {v['false']:3d}")
    print(f"suite wall time: {summary['wall_s']:.0f} s on {a.jobs} process(es)")


def one_mimo(seed: int, kind: str | None = None) -> dict:
    """One symmetric structure: SIMO (``run_ema``, exciter X) and MIMO (``run_mimo_ema``,
    X and X2) on the twin, sdypy-EMA on the MIMO FRFs; scored per true mode (``kind``
    "degenerate", equal poles: the pair's members in the pair's subspace)."""
    import bench_mimo_id as bm

    from hydromodal.config import load_config
    from hydromodal.ema import generator as gen
    from hydromodal.ema.mimo_run import run_mimo_ema
    from hydromodal.ema.run import EmaSettings, run_ema

    case = gen.symmetric_structure(seed, kind)
    st = case.structure
    sub = case.pair if case.kind == "degenerate" else ()
    cfg = load_config("450kg")
    out = {"seed": seed, "kind": case.kind, "modes": len(st.modes),
           "sensors": len(st.sensors), "pair_hz": [st.modes[r].frequency_hz
                                                   for r in case.pair]}
    runs = {}
    t = time.perf_counter()
    try:
        r1 = run_ema(cfg, st, 1.0, 10.0, EmaSettings(dwell=False))
        runs["simo"] = (r1.modes, r1.simulated_s, time.perf_counter() - t)
    except Exception as exc:  # noqa: BLE001 - a failed structure is a result
        out["simo"] = {"error": repr(exc)}
    t = time.perf_counter()
    try:
        r2 = run_mimo_ema(cfg, st, 1.0, 10.0, dwell=False)
        runs["mimo"] = (r2.modes, r2.simulated_s, time.perf_counter() - t)
        t = time.perf_counter()
        runs["peer"] = (bm.sdypy_modes(st, r2.frf.h, r2.frf.freqs_hz), 0.0,
                        time.perf_counter() - t)
        out["mimo_survey"] = r2.survey_json()
    except Exception as exc:  # noqa: BLE001
        out["mimo"] = {"error": repr(exc)}
    for key, (modes, rig_s, wall_s) in runs.items():
        got, spur = bm.match(st, modes, sub)
        n, m = bm.pair_row(case, got)
        out[key] = {"pair_found": n, "pair_mac": None if math.isnan(m) else m,
                    "spurious": spur, "found": len(got), "rig_s": rig_s, "wall_s": wall_s,
                    "identified": len(modes), "pair_errors": bm.pair_errors(case, got)}
    return out


def mimo_main(a) -> None:
    """``--exciters 2``: SIMO vs MIMO on the twin, sdypy-EMA on the MIMO FRFs."""
    seeds = [a.seed + k for k in range(a.n)]
    t0 = time.perf_counter()
    res = []
    if not a.json:
        print(f"{a.n} symmetric structures from seed {a.seed} on the twin (450 kg preset, "
              "1-10 Hz); SIMO: run_ema with X alone; MIMO: run_mimo_ema with X and X2; "
              "sdypy-EMA 0.31 lscf on the MIMO FRFs (truth-assisted poles)")
        print(f"{'seed':>4} {'kind':>8} {'modes':>5} | {'SIMO pair':>9} {'MAC':>5} "
              f"{'spur':>4} {'all':>4} {'rig s':>6} | {'MIMO pair':>9} {'MAC':>5} {'spur':>4} "
              f"{'all':>4} {'rig s':>6} | {'sdypy pair':>10} {'all':>4}")
    with ProcessPoolExecutor(max(1, a.jobs)) as ex:
        for r in ex.map(one_mimo, seeds, [a.kind] * len(seeds)):
            res.append(r)
            if a.json:
                continue
            cells = []
            for key in ("simo", "mimo", "peer"):
                v = r.get(key, {"error": "-"})
                if "error" in v:
                    cells.append(f"{'ERROR':>24}")
                    continue
                pm = v["pair_mac"]
                ms = f"{pm:5.3f}" if pm is not None else "    -"
                cells.append(f"{v['pair_found']:>8}/2 {ms} {v['spurious']:>4} "
                             f"{v['found']:>4} {v['rig_s']:6.0f}" if key != "peer" else
                             f"{v['pair_found']:>9}/2 {v['found']:>4}")
            print(f"{r['seed']:>4} {r['kind']:>8} {r['modes']:>5} | " + " | ".join(cells),
                  flush=True)
    tot = {}
    for key in ("simo", "mimo", "peer"):
        v = [r[key] for r in res if key in r and "error" not in r[key]]
        pe = [e for x in v for e in x["pair_errors"]]
        tot[key] = {
            "structures": len(v), "failed": len(res) - len(v),
            "pairs_both": sum(x["pair_found"] == 2 for x in v),
            "pairs_separated": sum(x["pair_found"] == 2 and x["pair_mac"] is not None
                                   and x["pair_mac"] <= 0.1 for x in v),
            "pairs_at_most_one": sum(x["pair_found"] <= 1 for x in v),
            "modes_found": sum(x["found"] for x in v),
            "modes": sum(r["modes"] for r in res if key in r and "error" not in r[key]),
            "spurious": sum(x["spurious"] for x in v),
            "rig_s_median": float(np.median([x["rig_s"] for x in v])) if v else None,
            "wall_s_median": float(np.median([x["wall_s"] for x in v])) if v else None,
            "pair_df_pct_max": max((e[0] for e in pe), default=None),
            "pair_dzeta_pct_max": max((e[1] for e in pe), default=None),
            "pair_mac_truth_min": min((e[2] for e in pe), default=None),
            "pair_mac_between_max": max((x["pair_mac"] for x in v
                                         if x["pair_mac"] is not None), default=None)}
        by = {}
        for r in res:
            if key in r and "error" not in r[key]:
                by.setdefault(r["kind"], []).append(r[key]["pair_found"] == 2)
        tot[key]["pairs_both_by_kind"] = {k: f"{sum(b)}/{len(b)}" for k, b in by.items()}
    wall = time.perf_counter() - t0
    if a.json:
        print(json.dumps({"seeds": res, "totals": tot, "wall_s": wall}, default=_plain))
        return
    print()
    for key, name in (("simo", "SIMO (run_ema, exciter X)"),
                      ("mimo", "MIMO (run_mimo_ema, X and X2)"),
                      ("peer", "sdypy-EMA 0.31 lscf on the MIMO FRFs, truth-assisted")):
        t = tot[key]
        sp = "" if key == "peer" else f", spurious {t['spurious']}"
        print(f"{name}: pairs both found {t['pairs_both']}/{t['structures']} "
              f"({', '.join(f'{k} {v}' for k, v in t['pairs_both_by_kind'].items())}), "
              f"both and pair MAC <= 0.1 {t['pairs_separated']}/{t['structures']}, at most "
              f"one {t['pairs_at_most_one']}/{t['structures']}; modes found "
              f"{t['modes_found']}/{t['modes']}{sp}; failed {t['failed']}"
              + (f"; rig time median {t['rig_s_median']:.0f} s" if key != "peer" and
                 t["rig_s_median"] is not None else "")
              + (f", wall median {t['wall_s_median']:.1f} s" if t["wall_s_median"]
                 is not None else ""))
        if t["pair_df_pct_max"] is not None:
            print(f"    pair members found: |df| max {t['pair_df_pct_max']:.3g} %, |dzeta| "
                  f"max {t['pair_dzeta_pct_max']:.3g} %, MAC to truth min "
                  f"{t['pair_mac_truth_min']:.4f}"
                  + (f"; MAC between the pair's shapes max {t['pair_mac_between_max']:.3g}"
                     if t["pair_mac_between_max"] is not None else ""))
    print(f"suite wall time: {wall:.0f} s on {a.jobs} process(es)")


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
    ap.add_argument("--field", action="store_true",
                    help="field conditions drawn per structure, scored beside the clean world")
    ap.add_argument("--json", action="store_true", help="with --field: one JSON object")
    ap.add_argument("--linearity-budget", type=float, default=0.0,
                    help="with --field: the EMA's second force level (both worlds)")
    ap.add_argument("--nonlinear", action="store_true",
                    help="with --field: 1-2 modes of every structure amplitude-dependent "
                         "at the dwells' amplitude (generator.nonlinear_at_test), the "
                         "field world only: the amplitude-dependent flag's validation")
    ap.add_argument("--summary-only", action="store_true",
                    help="with --field --out: summarise the seeds kept in OUT, run nothing")
    ap.add_argument("--out", default=None,
                    help="with --field: keep each seed's result in OUT/seed-N.json and reuse "
                         "it (a long suite can be resumed)")
    ap.add_argument("--exciters", type=int, choices=(1, 2), default=1,
                    help="2: the symmetric structures, SIMO vs MIMO side by side (issue 22)")
    ap.add_argument("--kind", choices=("repeated", "split", "degenerate"), default=None,
                    help="with --exciters 2: every pair of this kind (default: repeated for "
                         "even seeds, split for odd ones; degenerate: equal poles, scored "
                         "in the pair's subspace)")
    a = ap.parse_args()
    if a.exciters == 2:
        mimo_main(a)
        return
    if a.field:
        field_main(a)
        return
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
