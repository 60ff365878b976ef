"""``hydromodal tune``: the tuning procedure of §2.3.4 (Tables 2.4-2.10)."""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from hydromodal.cli.common import emit, fmt, number
from hydromodal.config import load_config
from hydromodal.errors import InputError


def cmd_tune(args: argparse.Namespace) -> int:
    """The tuning procedure of §2.3.4 for each load mass and model."""

    from hydromodal.analysis.envelope import parse_range
    from hydromodal.tuning.procedure import schedule_points, table_2_3_conditions, tune_campaign
    from hydromodal.tuning.schedule import Schedule

    base = load_config(args.config)
    if args.mass_gains:
        return _mass_gains(args, base)
    masses = args.load_mass or [base.load.mass_kg]
    models = ("linear", "nonlinear") if args.model == "both" else (args.model,)
    freqs = parse_range(args.freqs)
    conds = table_2_3_conditions(args.max_accel, freqs, base.actuator.stroke_m)
    too_big = [f for f, a in conds if a > base.usable_half_stroke_m]
    if too_big:
        raise InputError(f"--freqs: {too_big[0]:g} Hz needs more than the usable stroke")
    out = Path(args.out) if args.out else None
    if out is not None:
        from hydromodal.paths import check_output_dir

        check_output_dir(out)
    total = len(masses) * len(models) * len(conds)
    done = [0]
    t0 = time.perf_counter()

    def progress(i: int, n: int) -> None:
        done[0] += 1
        if not args.quiet:
            k = done[0]
            bar = "#" * int(30 * k / total)
            print(f"\rtune [{bar:<30}] {k}/{total} {time.perf_counter() - t0:6.1f} s", end="",
                  file=sys.stderr, flush=True)

    cases = [(base.with_load_mass(m), model) for m in masses for model in models]
    results = tune_campaign(cases, conds, compensate=not args.no_compensation,
                            workers=args.workers, progress=progress)
    runs = [r.to_json() for r in results]  # the edge: thesis units, the report's rows
    if not args.quiet:
        print(file=sys.stderr)
    wall = time.perf_counter() - t0
    files = []
    schedules = []
    if out is not None:
        from hydromodal.tuning.report import write_report

        files = [str(f) for f in write_report(runs, out)]
        for run in results:
            pts = schedule_points(run)
            if pts:
                sp = out / f"schedule-{run.load_mass_kg:g}kg-{run.model}.toml"
                Schedule(pts, {"load_mass_kg": run.load_mass_kg, "model": run.model,
                               "source": "hydromodal tune: K_sine per condition"}).save(sp)
                schedules.append(str(sp))
    conditions = [{"load_mass_kg": r["load_mass_kg"], "model": r["model"], **c}
                  for r in runs for c in r["conditions"]]
    result = {"wall_s": wall, "conditions": conditions, "runs": runs, "files": files,
              "schedules": schedules}
    lines = [f"tuning: {total} conditions in {wall:.1f} s"]
    for r in runs:
        lines.append(f"\n{r['load_mass_kg']:g} kg, {r['model']} model")
        lines.append(f"{'f [Hz]':>6} {'A [mm]':>7} {'K_u':>7} {'K_spc':>7} {'K_sp':>7} "
                     f"{'K_OS':>7} {'K_CD':>7} {'K_sine':>7} {'err [%]':>10} {'comp [%]':>10}")
        for c in r["conditions"]:
            lines.append(
                f"{c['frequency_hz']:6.1f} {c['amplitude_mm']:7.2f} {fmt(c['k_u']):>7} "
                f"{fmt(c['k_spc']):>7} {fmt(c['k_sp']):>7} {fmt(c['k_os']):>7} "
                f"{fmt(c['k_cd']):>7} {fmt(c['k_sine']):>7} "
                f"{fmt(c['main_harmonic_error_pct'], '.5f'):>10} "
                f"{fmt(c['main_harmonic_error_compensated_pct'], '.5f'):>10}")
    if out is not None:
        lines.append(f"\ntables, figures and schedules in {out}")
    emit(result, args.json, "\n".join(lines))
    return 0


def _mass_gains(args: argparse.Namespace, base) -> int:
    """``tune --mass-gains``: the load-mass gain rule (config/gains.py, model-notes §2b)
    run on this configuration's twin, beside the shipped table."""
    from hydromodal.config.gains import LOAD_MASS_GAINS, gains_for_load_mass
    from hydromodal.runtime.plan import default_plan_path, load_plan
    from hydromodal.tuning.mass_gains import derive_mass_gains

    masses = args.load_mass or [row[0] for row in LOAD_MASS_GAINS]
    t0 = time.perf_counter()
    derived = derive_mass_gains(base, load_plan(default_plan_path(), base), masses)
    rows = [{"load_mass_kg": m, "kp": kp, "td_s": 0.002,
             "shipped_kp": gains_for_load_mass(m)[0]} for m, kp in derived]
    lines = ["load-mass gains by the rule of model-notes §2b on this twin "
             "(Td 2 ms; Kp: 10 mm step <= 5 % overshoot, Table 2.3 within the compensator)",
             f"{'M [kg]':>8} {'Kp':>6} {'shipped':>8}"]
    lines += [f"{r['load_mass_kg']:8g} {fmt(r['kp'], '.1f'):>6} {r['shipped_kp']:8.3g}"
              for r in rows]
    lines.append("write them as [controller] kp / td_s for a rig whose twin differs "
                 f"({time.perf_counter() - t0:.1f} s)")
    emit({"mass_gains": rows}, args.json, "\n".join(lines))
    return 0


def add_parsers(sub) -> None:
    """Register this group's commands."""
    mass = number(0.0, 1e5)
    tu = sub.add_parser("tune", help="the tuning procedure of §2.3.4 (Tables 2.4-2.10)")
    tu.add_argument("--load-mass", type=mass, action="append", metavar="KG",
                    help="repeat for several masses (default: the configuration's)")
    tu.add_argument("--model", choices=("linear", "nonlinear", "both"), default="nonlinear")
    tu.add_argument("--freqs", default="2:10:0.5", metavar="START:STOP:STEP")
    tu.add_argument("--max-accel", type=number(0, 1000, lo_open=True), default=5.0,
                    metavar="M_S2")
    tu.add_argument("--config", metavar="F")
    tu.add_argument("--out", metavar="DIR", help="write tables, figures and gain schedules")
    tu.add_argument("--workers", type=int, metavar="N", help="processes (default: all cores)")
    tu.add_argument("--no-compensation", action="store_true")
    tu.add_argument("--mass-gains", action="store_true",
                    help="derive the load-mass gains (config/gains.py's rule) on this twin "
                         "for --load-mass (default: the shipped table's masses)")
    tu.add_argument("--quiet", action="store_true")
    tu.add_argument("--json", action="store_true")
    tu.set_defaults(func=cmd_tune)
