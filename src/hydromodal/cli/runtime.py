"""Command-line front of the runtime: ``plan check``, ``modal run``, ``free``, ``export``,
``recover``.

Everything a command is given is checked before any output is opened: a bad plan,
``--fault`` spec or ``--out`` path ends with one line and exit 2, and leaves existing
files untouched.  An existing recording is replaced only with ``--overwrite``.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path
from typing import Any

from hydromodal.config import RigConfig
from hydromodal.errors import InputError
from hydromodal.runtime.session import close_run

EXIT_TRIPPED = 1
#: the plan ran to its end without a trip, but some mode did not finish "ok" (the
#: compensator timed out, or the mode was aborted): the results are not all usable
EXIT_INCOMPLETE = 3


def estimate_mode_s(cfg: RigConfig, f: float) -> float:
    """Rough duration of one mode [s]: fades, settling, two compensator updates, dwell."""
    g, sq, cm = cfg.generator, cfg.sequencer, cfg.compensator
    per_update = cm.settle_cycles + cm.cycles_per_update + 1
    cycles = 2 * g.fade_cycles + sq.settle_cycles + 2 * per_update
    dwell = max(sq.dwell_cycles, math.ceil(sq.dwell_min_s * f))
    return (cycles + dwell) / f + max(0.0, sq.settle_min_s - sq.settle_cycles / f)


def cmd_plan_check(args: argparse.Namespace, cfg: RigConfig, emit) -> int:
    from hydromodal.runtime.plan import PlanError, default_plan_path, load_plan

    path = args.plan or str(default_plan_path())
    try:
        plan = load_plan(path, cfg)
    except PlanError as exc:
        if args.json:
            print(json.dumps({"ok": False, "file": exc.source,
                              "problems": [{"line": p.line, "message": p.message}
                                           for p in exc.problems]}, indent=2))
            print(f"hydromodal: error: {exc}", file=sys.stderr)
            return 2
        raise
    rows = [m.to_json() | {"estimated_s": estimate_mode_s(cfg, m.frequency_hz)}
            for m in plan.dwells]
    total = sum(r["estimated_s"] for r in rows)
    lines = [f"{path}: {len(rows)} modes, all within the limits "
             f"(a_max {cfg.limits.max_acceleration_m_s2:g} m/s^2, f_max "
             f"{cfg.limits.max_frequency_hz:g} Hz, |A| <= {cfg.usable_half_stroke_m * 1e3:g} mm, "
             f"rig critical speed {cfg.critical_speed_m_s * 1e3:.0f} mm/s)",
             f"{'mode':>4} {'line':>4} {'f [Hz]':>7} {'A [mm]':>8} {'acc [m/s2]':>10} "
             f"{'Sp [mm/s]':>9} {'Spc [mm/s]':>10} {'est. [s]':>8}"]
    for r in rows:
        lines.append(f"{r['mode']:4d} {r['line']:4d} {r['frequency_hz']:7.2f} "
                     f"{r['amplitude_mm']:8.2f} {r['acceleration_m_s2']:10.3f} "
                     f"{r['sp_mm_s']:9.1f} {r['spc_mm_s']:10.1f} {r['estimated_s']:8.1f}")
    lines.append(f"estimated test duration {total:.0f} s")
    emit({"ok": True, "file": path, "modes": rows, "estimated_duration_s": total},
         "\n".join(lines))
    return 0


class Progress:
    """One line per phase on stderr (the thesis's # modes / mode / f / A indicators)."""

    def __init__(self, enabled: bool = True) -> None:
        self.enabled = enabled
        self.t0 = time.perf_counter()

    def __call__(self, i: int, n: int, phase: str, info: dict) -> None:
        if not self.enabled:
            return
        wall = time.perf_counter() - self.t0
        if phase == "done":
            err = info.get("main_harmonic_error_pct")
            errs = "—" if err is None else f"{err:+.5f} %"
            msg = (f"[{i:2d}/{n}] {info['frequency_hz']:6.2f} Hz {info['amplitude_mm']:8.3f} mm  "
                   f"{info['status']:8s} error {errs}  R_c {_f(info['compensation_ratio'])}")
        else:
            msg = (f"[{i:2d}/{n}] {info['frequency_hz']:6.2f} Hz {info['amplitude_mm']:8.3f} mm  "
                   f"{phase}")
        print(f"{wall:7.1f}s {msg}", file=sys.stderr, flush=True)


def _f(v: Any, spec: str = ".4f") -> str:
    return "—" if v is None or (isinstance(v, float) and not math.isfinite(v)) else format(v, spec)


def _faults(args: argparse.Namespace) -> list:
    from hydromodal.runtime.faults import parse_fault

    return [parse_fault(f) for f in (args.fault or [])]


def _check_gains(args, cfg: RigConfig) -> None:
    """Refuse gains the linear model predicts unstable, unless --force-gains."""
    from hydromodal.runtime.preflight import gain_problem

    c = cfg.controller
    bad = gain_problem(cfg, c.kp, c.ti_s, c.td_s)
    if bad and not getattr(args, "force_gains", False):
        raise InputError(f"{bad}; nothing was run (--force-gains applies them anyway)")


def _refuse_late_faults(args, run_s: float) -> None:
    """A fault scheduled after the (estimated) end of the run would never act: refuse."""
    late = [(k, t) for k, t, _ in _faults(args) if t > run_s]
    if late:
        spec = ", ".join(f"{k}@{t:g}" for k, t in late)
        raise InputError(f"--fault {spec}: after the end of the run (about {run_s:.1f} s of "
                         "controller time): it would never act")


def _check_out(args: argparse.Namespace) -> None:
    """Refuse a bad ``--out`` before anything runs (and before the file is touched)."""
    if args.out is not None and not str(args.out).strip():
        raise InputError("--out '': give a file name (RUN.h5), or leave --out out to run "
                         "unrecorded")
    if args.out:
        from hydromodal.paths import check_output

        check_output(args.out, overwrite=args.overwrite)


def _open_run(args, cfg, plan_text: str, meta: dict):
    """Controller (faults validated) first, then the recording: nothing is opened for
    writing until everything the command was given has been accepted."""
    from hydromodal.runtime.controller import Controller
    from hydromodal.runtime.faults import split_faults
    from hydromodal.runtime.recorder import Recorder

    faults = _faults(args)
    _check_out(args)
    rig_faults, host_faults = split_faults(faults)
    rig = make_cli_rig(args, cfg, rig_faults)
    try:
        ctl = Controller(cfg, rig, host_faults=host_faults, realtime=args.realtime)
        extra = {"extra_fields": rig.extra_fields} if rig.extra_fields else {}
        rec = Recorder(args.out, cfg, plan_text, meta={**meta, "rig": args.rig},
                       overwrite=args.overwrite, **extra) if args.out else None
    except BaseException:
        rig.close()
        raise
    if rec is not None:
        rec.watch_events(ctl.events)
        ctl.on_block = rec.append
    return ctl, rec


def make_cli_rig(args, cfg, rig_faults=(), pace: bool | None = None, structure=None):
    """The rig of ``--rig`` with the command's options (:func:`runtime.session.open_rig`):
    paced to the wall clock with ``--realtime`` or ``pace``, standing on ``structure``
    (``ema run``)."""
    from hydromodal.runtime.session import open_rig

    return open_rig(getattr(args, "rig", "sim"), cfg, model=getattr(args, "model", "nonlinear"),
                    faults=rig_faults, structure=structure,
                    config_path=getattr(args, "config", None),
                    topology=getattr(args, "topology", None),
                    pace=getattr(args, "realtime", False) if pace is None else pace)


def cmd_modal_run(args: argparse.Namespace, cfg: RigConfig, emit) -> int:
    from hydromodal.runtime.plan import default_plan_path, load_plan
    from hydromodal.runtime.sequencer import Sequencer

    path = args.plan or str(default_plan_path())
    plan = load_plan(path, cfg)  # refused before anything moves
    schedule = None
    if getattr(args, "schedule", None):
        from hydromodal.tuning.schedule import load_schedule

        schedule = load_schedule(args.schedule, cfg)
    _faults(args)  # a bad --fault, then a bad --out: refused before the pre-flight runs
    _check_out(args)
    if not args.skip_preflight:
        from hydromodal.runtime.preflight import plan_problems

        problems = plan_problems(cfg, plan, schedule, compensate=not args.no_compensator,
                                 model=args.model)
        if problems:
            raise InputError(f"{path}: pre-flight check: {len(problems)} mode(s) predicted "
                             "not to be reached, nothing was run\n  " + "\n  ".join(problems)
                             + "\n  (--skip-preflight runs it anyway)")
    ctl, rec = _open_run(args, cfg, plan.text, {"command": "modal run", "plan": path})
    progress = Progress(not args.quiet)
    seq = Sequencer(ctl, compensate=not args.no_compensator, progress=progress,
                    on_mode=(lambda r: rec.add_mode(r.recorder_row())) if rec else None,
                    schedule=schedule)
    w0 = time.perf_counter()
    interrupted = False
    try:
        ctl.close_loop()
        results = seq.run(plan)
    except KeyboardInterrupt:
        interrupted = True
        seq.abort()
        ctl.stop_signal()
        ctl.run_until(lambda c: not c.running, timeout_s=5.0)
        results = seq.results
    finally:
        close_run(ctl, rec)
    wall = time.perf_counter() - w0
    trips = [e for e in ctl.events if e.trip]
    never = [(k, t) for k, t, *_ in _faults(args) if t > ctl.time_s]
    ran = [r for r in results if math.isfinite(r.duration_s)]
    rig_time = sum(r.duration_s for r in ran)
    minimum = sum(r.minimum_s for r in ran if math.isfinite(r.minimum_s))
    sq = cfg.sequencer
    out = {
        "plan": path,
        "rig_time_s": rig_time,
        "minimum_rig_time_s": minimum,
        "lvdt_noise_m_rms": seq.noise_m,
        "tolerance_pct": sq.tolerance_pct,
        "tolerance_sigmas": sq.tolerance_sigmas,
        "faults_not_applied": [{"kind": k, "time_s": t} for k, t in never],
        "load_mass_kg": cfg.load.mass_kg,
        "n_modes": len(plan.dwells),
        "modes": [r.to_json() for r in results],
        "events": [e.to_json() for e in ctl.events],
        "trips": [e.to_json() for e in trips],
        "simulated_s": ctl.time_s,
        "wall_s": wall,
        "timing": ctl.timing.summary(),
        "rig": {"kind": args.rig, **ctl.rig.timing_summary()},
        "recording": args.out,
        "config": cfg.to_json_dict(),
    }
    lines = [f"modal analysis: {len(plan.dwells)} modes from {path}, load {cfg.load.mass_kg:g} kg, "
             f"{ctl.time_s:.1f} s in {wall:.2f} s wall",
             f"{'mode':>4} {'f [Hz]':>7} {'A [mm]':>8} {'achieved':>10} {'MH err [%]':>11} "
             f"{'sigma [%]':>9} {'static [%]':>10} {'THD [%]':>8} {'R_c':>7} {'t [s]':>6}"
             "  status"]
    for r in results:
        j = r.to_json()
        cells = (_f(j["achieved_amplitude_mm"]), _f(j["main_harmonic_error_pct"], ".5f"),
                 _f(j["static_error_pct"], ".5f"), _f(j["thd_pct"], ".3f"),
                 _f(j["compensation_ratio"]), _f(j["duration_s"], ".1f"))
        lines.append(f"{j['mode']:4d} {j['frequency_hz']:7.2f} {j['amplitude_mm']:8.3f} "
                     f"{cells[0]:>10} {cells[1]:>11} {_f(j['sigma_pct'], '.4f'):>9} "
                     f"{cells[2]:>10} {cells[3]:>8} {cells[4]:>7} {cells[5]:>6}  {j['status']}"
                     + (f" ({j['note']})" if j.get("note") else ""))
    if seq.noise_m > 0:
        lines.append(f"LVDT noise {seq.noise_m * 1e6:.1f} um rms: rig time {rig_time:.0f} s; "
                     f"the least this noise allows for {sq.tolerance_pct:g} % at "
                     f"{sq.tolerance_sigmas:g} sigma: {minimum:.0f} s "
                     f"({rig_time / minimum:.2f} x)" if minimum > 0 else "")
    else:
        lines.append(f"rig time {rig_time:.0f} s (no LVDT noise measured)")
    for e in trips:
        lines.append(f"TRIP {e.kind} at {e.time_s:.4f} s: {e.message}")
    for k, t in never:
        msg = (f"warning: --fault {k}@{t:g} never acted: the run ended at {ctl.time_s:.1f} s "
               "of controller time")
        lines.append(msg)
        if args.json:
            print(f"hydromodal: {msg}", file=sys.stderr)
    if args.out:
        lines.append(f"recording: {args.out}")
    emit(out, "\n".join(lines))
    if interrupted:
        return 130
    if trips:
        return EXIT_TRIPPED
    return EXIT_INCOMPLETE if any(j["status"] != "ok" for j in out["modes"]) else 0


def cmd_free(args: argparse.Namespace, cfg: RigConfig, emit) -> int:
    from hydromodal.analysis.harmonics import harmonics
    from hydromodal.analysis.step import step_metrics
    from hydromodal.config.limits import sine_problems
    from hydromodal.control.params import Signal

    if args.kind == "sine":
        sig = Signal("sine", args.amplitude * 1e-3, args.frequency, offset_m=args.offset * 1e-3)
    else:
        sig = Signal("step", args.amplitude * 1e-3, offset_m=args.offset * 1e-3)
    sig.validate(cfg)
    if args.kind == "sine":  # the envelope plans are checked against, before motion
        bad = sine_problems(cfg, sig.frequency_hz, sig.amplitude_m, sig.offset_m)
        if bad:
            raise InputError(f"free sine refused, nothing was run: {'; '.join(bad)}")
    _check_gains(args, cfg)
    setup = 0.4 + abs(sig.offset_m) / cfg.generator.offset_rate_m_s + 0.2
    _refuse_late_faults(args, 0.1 + setup + args.duration)
    ctl, rec = _open_run(args, cfg, "", {"command": f"free {args.kind}"})
    w0 = time.perf_counter()
    try:
        ctl.close_loop(sig.offset_m)
        ctl.set_signal(sig)
        if args.compensator:
            ctl.set_compensator(True)
        ctl.start_signal()
        ctl.start_capture()
        ctl.advance(args.duration)
        data = ctl.stop_capture()
    finally:
        close_run(ctl, rec)
    wall = time.perf_counter() - w0
    trips = [e for e in ctl.events if e.trip]
    out: dict[str, Any] = {"kind": args.kind, "amplitude_mm": args.amplitude,
                           "offset_mm": args.offset, "duration_s": args.duration,
                           "load_mass_kg": cfg.load.mass_kg, "wall_s": wall,
                           "events": [e.to_json() for e in ctl.events],
                           "trips": [e.to_json() for e in trips], "recording": args.out,
                           "timing": ctl.timing.summary(),
                           "rig": {"kind": args.rig,
                                   **ctl.rig.timing_summary()}}
    text = f"free {args.kind}: {args.duration:g} s, load {cfg.load.mass_kg:g} kg"
    if not trips and data.shape[1] > 10:
        if args.kind == "sine":
            fs = cfg.controller.rate_hz
            half = data["feedback_raw"][data.shape[1] // 2:]
            h = harmonics(half, fs, args.frequency)
            a = sig.amplitude_m
            out.update({"frequency_hz": args.frequency,
                        "achieved_amplitude_mm": h.fundamental * 1e3,
                        "main_harmonic_error_pct": (a - h.fundamental) / a * 100,
                        "static_error_pct": (sig.offset_m - h.static) / a * 100,
                        "thd_pct": h.thd_pct,
                        "compensation_ratio": ctl.snapshot().compensation_ratio})
            text += (f"\n  achieved {h.fundamental * 1e3:.4f} mm, main-harmonic error "
                     f"{out['main_harmonic_error_pct']:.5f} %, THD {h.thd_pct:.3f} %, "
                     f"R_c {out['compensation_ratio']:.4f}")
        else:
            m = step_metrics(data["time"], data["feedback_raw"] - sig.offset_m, sig.amplitude_m)
            out.update(m.to_json())
            sr = _f(m.response_speed_m_s * 1e3, ".1f")
            text += (f"\n  rise time {_f(m.rise_time_s)} s, Sr {sr} mm/s, "
                     f"overshoot {_f(m.overshoot_pct, '.3f')} %")
    for e in trips:
        text += f"\nTRIP {e.kind} at {e.time_s:.4f} s: {e.message}"
    if args.out:
        text += f"\n  recording: {args.out}"
    emit(out, text)
    return EXIT_TRIPPED if trips else 0


def cmd_export(args: argparse.Namespace, emit) -> int:
    from hydromodal.runtime.csv_export import export_csv
    from hydromodal.runtime.run_reader import read_run

    if not args.csv:
        raise InputError("export: give --csv (the only format so far)")
    if not Path(args.run).exists():
        raise InputError(f"{args.run}: no such file")
    samples, events = export_csv(args.run, args.out, overwrite=args.overwrite)
    run = read_run(args.run, samples=slice(0, 0))  # the counts, not the samples
    emit({"samples_csv": str(samples), "events_csv": str(events), "samples": run.samples,
          "events": len(run.events), "modes": run.modes, "complete": run.complete},
         f"{args.run}: {run.samples} samples -> {samples}; {len(run.events)} events -> "
         f"{events}" + ("" if run.complete else
                        " (the recording was not closed: cut short by a crash)"))
    return 0


def cmd_recover(args: argparse.Namespace, emit) -> int:
    from hydromodal.runtime.run_recovery import recover

    r = recover(args.run)
    emit(r, f"{args.run}: {'flags cleared, ' if r['flags_cleared'] else ''}opens in any HDF5 "
            f"reader; {r['samples']} samples"
            + ("" if r["complete"] else " (cut short: the recording was not closed)"))
    return 0


def add_rig_options(p) -> None:
    """``--rig`` and ``--topology`` (docs/hardware.md)."""
    p.add_argument("--rig", choices=("sim", "daqmx", "daqmx-twin"), default="sim",
                   help="sim: the embedded twin; daqmx: NI-DAQmx hardware; daqmx-twin: the "
                        "DAQmx code path on the fake driver (docs/hardware.md)")
    p.add_argument("--topology", choices=("direct", "outer"),
                   help="must match [daqmx] topology; daqmx-twin without a map: which "
                        "bundled example map (default direct)")


def add_parsers(sub, number, mass) -> None:
    """Register the runtime commands on the main parser."""
    from hydromodal.config.limits import GAIN_RANGES
    from hydromodal.faults import FAULT_KINDS

    def run_opts(p):
        p.add_argument("--config", metavar="F", help="TOML file or preset (default, 450kg)")
        p.add_argument("--load-mass", type=mass, metavar="KG")
        p.add_argument("--out", metavar="RUN.h5", help="record to HDF5")
        p.add_argument("--overwrite", action="store_true",
                       help="replace an existing --out recording")
        p.add_argument("--fault", action="append", metavar="KIND@TIME_S",
                       help=f"inject a fault ({', '.join(FAULT_KINDS)})")
        p.add_argument("--realtime", action="store_true", help="pace to the wall clock")
        p.add_argument("--model", choices=("linear", "nonlinear"), default="nonlinear")
        add_rig_options(p)
        p.add_argument("--max-accel", type=number(0, 1000, lo_open=True), metavar="M_S2",
                       help="override limits.max_acceleration_m_s2 (trip at x1.25)")
        p.add_argument("--json", action="store_true")

    pl = sub.add_parser("plan", help="modal-analysis plans (*.txt, Appendix A-VI)")
    psub = pl.add_subparsers(dest="plan_cmd", required=True)
    pc = psub.add_parser("check", help="validate a plan before anything moves")
    pc.add_argument("plan", nargs="?", metavar="PLAN.txt", help="default: the Table 2.3 plan")
    pc.add_argument("--config", metavar="F")
    pc.add_argument("--load-mass", type=mass, metavar="KG")
    pc.add_argument("--max-accel", type=number(0, 1000, lo_open=True), metavar="M_S2")
    pc.add_argument("--json", action="store_true")
    pc.set_defaults(rt=cmd_plan_check)

    mo = sub.add_parser("modal", help="automatic modal analysis")
    msub = mo.add_subparsers(dest="modal_cmd", required=True)
    mr = msub.add_parser("run", help="run a plan: one compensated sine dwell per row")
    mr.add_argument("plan", nargs="?", metavar="PLAN.txt", help="default: the Table 2.3 plan")
    run_opts(mr)
    mr.add_argument("--no-compensator", action="store_true")
    mr.add_argument("--schedule", metavar="F.toml", help="gain schedule (hydromodal tune)")
    mr.add_argument("--quiet", action="store_true", help="no progress display")
    mr.add_argument("--skip-preflight", action="store_true",
                    help="run even if the pre-flight check predicts modes not reached")
    mr.set_defaults(rt=cmd_modal_run)

    fr = sub.add_parser("free", help="free analysis with manual parameters")
    fsub = fr.add_subparsers(dest="kind", required=True)
    for kind in ("sine", "step"):
        fk = fsub.add_parser(kind)
        if kind == "sine":
            fk.add_argument("--frequency", type=number(0, 1000, lo_open=True), required=True,
                            metavar="HZ")
        fk.add_argument("--amplitude", type=number(-1000, 1000), required=True, metavar="MM")
        fk.add_argument("--offset", type=number(-1000, 1000), default=0.0, metavar="MM")
        fk.add_argument("--duration", type=number(0, 3600, lo_open=True), default=5.0,
                        metavar="S")
        fk.add_argument("--compensator", action="store_true")
        g = GAIN_RANGES
        fk.add_argument("--kp", type=number(g["kp"].lo, g["kp"].hi, lo_open=g["kp"].lo_open),
                        metavar="KP")
        fk.add_argument("--ti", type=number(g["ti_s"].lo, lo_open=True, allow_inf=True),
                        metavar="S")
        fk.add_argument("--td", type=number(g["td_s"].lo, g["td_s"].hi), metavar="S")
        fk.add_argument("--force-gains", action="store_true",
                        help="apply gains the linear model predicts unstable (it trips)")
        run_opts(fk)
        fk.set_defaults(rt=cmd_free)

    ex = sub.add_parser("export", help="export a recording")
    ex.add_argument("run", metavar="RUN.h5")
    ex.add_argument("--csv", action="store_true")
    ex.add_argument("--out", metavar="F.csv", help="default: RUN.csv (and RUN-events.csv)")
    ex.add_argument("--overwrite", action="store_true", help="replace an existing --out")
    ex.add_argument("--json", action="store_true")
    ex.set_defaults(rt_noconfig=cmd_export)

    rc = sub.add_parser("recover", help="make a recording left by a killed process open "
                                        "in any HDF5 reader")
    rc.add_argument("run", metavar="RUN.h5")
    rc.add_argument("--json", action="store_true")
    rc.set_defaults(rt_noconfig=cmd_recover)


def run(args: argparse.Namespace, emit) -> int:
    """Dispatch a runtime command."""
    from hydromodal.config import load_config

    if hasattr(args, "rt_noconfig"):
        return args.rt_noconfig(args, emit)
    cfg = load_config(getattr(args, "config", None))
    if getattr(args, "load_mass", None) is not None:
        cfg = cfg.with_load_mass(args.load_mass)
    if getattr(args, "max_accel", None) is not None:
        import dataclasses

        cfg = dataclasses.replace(cfg, limits=dataclasses.replace(
            cfg.limits, max_acceleration_m_s2=args.max_accel))
        cfg.validate("--max-accel")
    if any(getattr(args, k, None) is not None for k in ("kp", "ti", "td")):
        from hydromodal.rig.simulate import with_gains

        cfg = with_gains(cfg, kp=args.kp, ti=args.ti, td=args.td)
    return args.rt(args, cfg, emit)

