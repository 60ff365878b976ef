"""``hydromodal ema run | identify``: the automatic EMA of a structure and its re-analysis.

Heavy modules (numba, scipy, h5py, matplotlib) are imported inside the commands, so
building the parser stays cheap.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path

from hydromodal.cli.common import emit
from hydromodal.cli.runtime import add_rig_options, make_cli_rig
from hydromodal.errors import InputError


def _range(text: str) -> tuple[float, float]:
    try:
        lo, hi = (float(v) for v in text.split(":"))
    except ValueError:
        raise InputError(f"--range {text!r}: use START:STOP in Hz, e.g. 1:10") from None
    if not (0 < lo < hi) or hi != hi or lo != lo:
        raise InputError(f"--range {text!r}: need 0 < START < STOP (Hz)")
    return lo, hi


def _pair(text: str, flag: str) -> tuple[float, float]:
    """``"A,B"`` as two finite numbers (refused with the flag named)."""
    parts = text.split(",")
    try:
        a, b = (float(v) for v in parts)
    except ValueError:
        raise InputError(f"{flag} {text!r}: give two numbers, e.g. 0.1,10") from None
    if not (math.isfinite(a) and math.isfinite(b)):
        raise InputError(f"{flag} {text!r}: give two finite numbers")
    return a, b


def add_parser(sub, number) -> None:
    """Register ``ema run`` and ``ema identify`` on the top-level subparsers."""
    em = sub.add_parser("ema", help="automatic modal test of a structure (simulated, or "
                                    "through the NI-DAQmx rig: --rig)")
    esub = em.add_subparsers(dest="ema_cmd", required=True)
    er = esub.add_parser("run", help="survey, identify, refine, tuned dwells, report")
    er.add_argument("--structure", metavar="F.toml", help="default: the shipped footbridge")
    er.add_argument("--range", default="1:10", metavar="START:STOP")
    er.add_argument("--survey", choices=("auto", "multisine", "stepped"), default="auto",
                    help="auto: broadband multisine, then stepped-sine points where the "
                         "fit asks for them (default)")
    er.add_argument("--line-spacing", type=number(0.001, 0.5), default=0.02, metavar="HZ",
                    help="multisine line spacing (the period is 2 / spacing)")
    er.add_argument("--step", type=number(0.001, 0.2), default=0.01, metavar="REL",
                    help="stepped survey: relative step of its geometric grid")
    er.add_argument("--max-response", type=number(0.01, 100), default=2.0, metavar="M/S2",
                    help="structure response kept below this in zooms and dwells")
    er.add_argument("--no-dwell", action="store_true", help="skip the tuned dwells")
    er.add_argument("--dwell-budget", type=number(0, 10), default=0.4, metavar="SHARE",
                    help="rig time of the tuned dwells, at most this share of the test's "
                         "time before them; modes that do not fit are named, not dwelled "
                         "(default 0.4)")
    er.add_argument("--linearity-budget", type=number(0, 10), default=0.0, metavar="SHARE",
                    help="dwell every dwelled mode again at a third of the force (the "
                         "homogeneity check), within this share of the survey's rig time; "
                         "its frequency and damping at both levels are compared "
                         "(default 0: one level)")
    er.add_argument("--sigma-target", default="0.1,10", metavar="F%,Z%",
                    help="2-sigma uncertainty target, relative, of frequency and damping: "
                         "the survey averages under ambient load until it is reached "
                         "(default 0.1,10)")
    er.add_argument("--max-survey", type=number(60, 36000), default=600.0, metavar="S",
                    help="rig time the multisine survey may use [s]")
    er.add_argument("--rest", type=number(0, 600), default=20.0, metavar="S",
                    help="ambient response measured at rest before the survey [s]")
    er.add_argument("--no-delay-correction", action="store_true",
                    help="leave the acquisition's input delays (NI 9234: 38.4/fs + 3 us) in "
                         "the FRF phase; the report shows the phase error they make")
    er.add_argument("--single-exciter", action="store_true",
                    help="a structure of several [[exciter]] points: test it with the first "
                         "exciter alone (the one-exciter EMA); default: every exciter, the "
                         "multi-input test")
    er.add_argument("--mimo-design", choices=("hadamard", "random"), default="hadamard",
                    help="several exciters: orthogonal Hadamard phase blocks (default) or "
                         "random-phase realisations")
    er.add_argument("--mimo-periods", type=int, default=3, metavar="P",
                    help="several exciters: steady periods averaged per block (default 3)")
    er.add_argument("--config", metavar="F", help="rig configuration (default: 450kg preset)")
    er.add_argument("--out", default="ema", metavar="DIR")
    er.add_argument("--overwrite", action="store_true",
                    help="replace the results of an earlier run in --out")
    er.add_argument("--quiet", action="store_true")
    er.add_argument("--json", action="store_true")
    add_rig_options(er)
    er.set_defaults(func=cmd_ema_run)
    ei = esub.add_parser("identify", help="identify again from a run's recorded survey, or "
                                          "from a UFF file of FRFs (any system's)")
    ei.add_argument("run", metavar="RUN", help="the --out folder of `ema run`, its ema.h5, "
                                               "or a UFF file of type-58 FRFs (ema.uff or "
                                               "another system's export)")
    ei.add_argument("--range", metavar="START:STOP", help="default: the run's range")
    ei.add_argument("--max-modes", type=int, metavar="N")
    ei.add_argument("--out", metavar="DIR", help="write report and UFF files here")
    ei.add_argument("--json", action="store_true")
    ei.set_defaults(func=cmd_ema_identify)


def _mode_lines(rows: list[dict], truth: bool) -> list[str]:
    head = (f"{'mode':>4} {'f [Hz]':>9} {'±σ':>8} {'ζ [%]':>7} {'±σ':>6} {'conf':>6} "
            f"{'MPC':>6} {'MPD°':>5}")
    if truth:
        head += f" {'Δf [%]':>8} {'Δζ [%]':>7} {'MAC':>7}"
    lines = [head]
    for r in rows:
        s = (f"{r['mode']:4d} {r['frequency_hz']:9.4f} {r['frequency_std_hz']:8.2g} "
             f"{r['damping_pct']:7.3f} {r['damping_std_pct']:6.2g} {r['confidence']:>6} "
             f"{r['mpc']:6.3f} {r['mpd_deg']:5.1f}")
        if truth:
            s += (f" {r['frequency_error_pct']:+8.3f} {r['damping_error_pct']:+7.2f} "
                  f"{r['mac_vs_truth']:7.4f}")
        lines.append(s)
    return lines


def _check_out(out: Path, overwrite: bool, names: tuple[str, ...]) -> None:
    """A writable folder that holds no earlier run (unless ``--overwrite``), created."""
    from hydromodal.paths import check_output_dir

    check_output_dir(out)
    taken = [n for n in names if (out / n).exists()]
    if taken and not overwrite:
        raise InputError(f"--out {out}: holds an earlier run ({taken[0]}); give another "
                         "folder or --overwrite")
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise InputError(f"--out {out}: cannot create the folder ({exc.strerror})") from None


def cmd_ema_run(args: argparse.Namespace) -> int:
    """Automatic modal test of a simulated structure: survey, identification, dwells."""
    from hydromodal.config import load_config
    from hydromodal.ema.run import EmaSettings
    from hydromodal.plant.structure import default_structure_path, load_structure

    cfg = load_config(args.config or "450kg")
    spath = Path(args.structure) if args.structure else default_structure_path()
    st = load_structure(spath)
    lo, hi = _range(args.range)
    if hi > cfg.limits.max_frequency_hz:
        raise InputError(f"--range: {hi:g} Hz above limits.max_frequency_hz "
                         f"{cfg.limits.max_frequency_hz:g}")
    if len(st.exciter_points) > 1 and not args.single_exciter:
        return _ema_run_mimo(args, cfg, st, spath, lo, hi)
    settings = EmaSettings(survey=args.survey, line_spacing_hz=args.line_spacing,
                           stepped_rel_step=args.step, max_response_m_s2=args.max_response,
                           dwell=not args.no_dwell, max_survey_s=args.max_survey,
                           dwell_budget=args.dwell_budget,
                           linearity_budget=args.linearity_budget,
                           rest_s=args.rest,
                           correct_input_delay=not args.no_delay_correction)
    settings.sigma_target_f_pct, settings.sigma_target_zeta_pct = _pair(
        args.sigma_target, "--sigma-target")
    settings.validate()
    from hydromodal.ema.run import check_range

    check_range(settings, lo, hi)
    check_band_modes(st, spath, lo, hi)
    # the rig of --rig on the structure: a bad map is refused before any output exists
    rig = make_cli_rig(args, cfg, structure=st)
    try:
        return _ema_run(args, cfg, st, spath, lo, hi, settings, rig)
    finally:
        rig.close()  # every way out: AO 0 V, DO low, every task closed (DAQmx)


def _stderr_progress(args, line):
    """``progress(stage, i, n, f)`` for a run: ``line(stage, i, n, f)`` on stderr after the
    wall time, at most twice a second and at each stage's end; silent with ``--quiet``."""
    t0 = time.perf_counter()
    last = [0.0]

    def progress(stage, i, n, f):
        if args.quiet:
            return
        now = time.perf_counter()
        if now - last[0] > 0.5 or i == n:
            last[0] = now
            print(f"{now - t0:7.1f}s {line(stage, i, n, f)}", file=sys.stderr, flush=True)

    return progress


def _ema_run_mimo(args, cfg, st, spath, lo: float, hi: float) -> int:
    """``ema run`` of a structure with several exciter points: the multi-input test
    (:func:`hydromodal.ema.mimo_run.run_mimo_ema`), every argument validated and the rig
    group built before any output exists (docs/model-notes.md §45)."""
    from hydromodal.ema.mimo_run import MimoSettings, check_mimo_range, check_mimo_structure
    from hydromodal.paths import OutputLock
    from hydromodal.rig.factory import make_rig_group

    n = len(st.exciter_points)
    if args.survey == "stepped":
        raise InputError(f"--survey stepped: {spath} has {n} exciter points "
                         f"({', '.join(st.exciter_points)}); the multi-input test is a "
                         "multisine survey (--survey auto or multisine), or give "
                         "--single-exciter for the one-exciter EMA")
    if args.linearity_budget > 0:
        raise InputError("--linearity-budget: the multi-input test has no second force "
                         "level yet (give --single-exciter for the one-exciter EMA's)")
    unused = [opt for opt, v, d in (("--max-survey", args.max_survey, 600.0),
                                    ("--sigma-target", args.sigma_target, "0.1,10"),
                                    ("--dwell-budget", args.dwell_budget, 0.4)) if v != d]
    if unused:
        raise InputError(f"{', '.join(unused)}: the multi-input test has no such budget "
                         "or target yet (give --single-exciter for the one-exciter EMA's)")
    ms = MimoSettings(line_spacing_hz=args.line_spacing, design=args.mimo_design,
                      periods=args.mimo_periods, rest_s=args.rest,
                      max_response_m_s2=args.max_response)
    ms.validate()
    check_mimo_structure(st, f"--structure {spath}")
    check_mimo_range(ms, lo, hi)
    check_band_modes(st, spath, lo, hi)
    # a bad group map (--rig daqmx / daqmx-twin: §44) refused before any output exists
    rig = make_rig_group(args.rig, cfg, st, model=getattr(args, "model", "nonlinear"),
                         config_path=getattr(args, "config", None),
                         pace=getattr(args, "realtime", False))
    try:
        out = Path(args.out)
        _check_out(out, args.overwrite, ("ema.h5", "report.md"))
        with OutputLock(out, lock_name=".ema-run.lock"):
            return _ema_run_mimo_locked(args, cfg, st, spath, lo, hi, ms, rig, out)
    finally:
        rig.close()


def _ema_run_mimo_locked(args, cfg, st, spath, lo, hi, ms, rig, out: Path) -> int:
    from hydromodal.ema.mimo_run import MimoTripped, compare_mimo_with_truth, run_mimo_ema
    from hydromodal.ema.report import mimo_mode_rows, mimo_text, write_mimo_report
    from hydromodal.ema.store import SurveyStore
    from hydromodal.plant.structure import read_text_file

    if (out / "ema.h5").exists():
        (out / "ema.h5").unlink()
    store = SurveyStore(out / "ema.h5", cfg, st, read_text_file(spath, "structure file"),
                        settings=ms, f_range=(lo, hi), exciters=st.exciter_points)
    progress = _stderr_progress(args, lambda stage, i, n, f:
                                f"{stage:18s} {'mode' if 'dwell' in stage else 'period'} "
                                f"{i:3d}/{n:<3d}")

    tripped = None
    try:
        try:
            result = run_mimo_ema(cfg, st, lo, hi, ms, rig=rig, survey_recorder=store,
                                  progress=progress, dwell=not args.no_dwell)
        except MimoTripped as exc:  # every exciter stopped: what was measured stays on disk
            store.write_trip(str(exc), exc.events)
            if exc.result is None:  # in the survey: no identification to keep
                print(f"hydromodal: {exc}; the data measured so far is in "
                      f"{out / 'ema.h5'}", file=sys.stderr)
                return 1
            result, tripped = exc.result, exc  # in the dwells: the fit and dwells so far
        store.write_mimo(result)
    finally:
        store.close()
    if tripped is not None:
        print(f"hydromodal: {tripped}; the identification and the dwells before it are "
              f"in {out / 'ema.h5'} and the report", file=sys.stderr)
    truth = compare_mimo_with_truth(result, st)
    files = [str(p) for p in write_mimo_report(result, st, out, truth)] + [
        str(out / "ema.h5")]
    rows = mimo_mode_rows(result, truth)
    lines = [*mimo_text(result, rows, True), f"report: {out / 'report.md'}"]
    emit({"structure": st.name, "rig": {"kind": args.rig}, "exciters": result.exciter_names,
          "survey": result.survey_json(), "modes": rows, "stages": result.stages,
          "mac_matrix": result.mac_matrix.tolist(), "checks": result.checks_json(),
          "dwells": result.dwells, "trips": result.trips, "log": result.fit.log,
          "simulated_s": result.simulated_s, "wall_s": result.wall_s, "files": files},
         args.json, "\n".join(lines))
    return 1 if result.trips else 0


def check_band_modes(st, spath, lo: float, hi: float) -> None:
    """Refuse a structure with more modes in the range than one identification can
    report (:data:`~hydromodal.analysis.modal.identify.MAX_BAND_MODES`), before the rig
    is built: the survey's uncertainty target would identify again after every period
    with ever more poles and never reach them all (issue 24: 300 modes ran > 10 min)."""
    from hydromodal.analysis.modal.identify import (
        DEFAULT_ORDERS,
        EXPLAIN_TRIES,
        MAX_BAND_MODES,
    )

    fr = sorted(m.frequency_hz for m in st.modes if lo <= m.frequency_hz <= hi)
    if len(fr) <= MAX_BAND_MODES:
        return
    cut = 0.5 * (fr[MAX_BAND_MODES - 1] + fr[MAX_BAND_MODES])
    raise InputError(f"--structure {spath}: {len(fr)} modes in {lo:g}-{hi:g} Hz, more than "
                     f"the {MAX_BAND_MODES} one identification can report in its range "
                     f"(LSCF orders up to {DEFAULT_ORDERS[-1]}: {DEFAULT_ORDERS[-1] // 2} "
                     f"poles, and {EXPLAIN_TRIES} added where the residual asks): test the "
                     f"range in parts of at most {MAX_BAND_MODES} modes (--range "
                     f"{lo:g}:{cut:.4g} first)")


def _ema_run(args, cfg, st, spath, lo, hi, settings, rig) -> int:
    """``ema run`` once everything is validated and the rig built: the --out folder held
    by this run alone (a second run into it, ``--overwrite`` or not, is refused before it
    removes or truncates anything)."""
    from hydromodal.paths import OutputLock

    out = Path(args.out)
    _check_out(out, args.overwrite, ("ema.h5", "dwells.h5", "report.md"))
    with OutputLock(out, lock_name=".ema-run.lock"):
        return _ema_run_locked(args, cfg, st, spath, lo, hi, settings, rig, out)


def _ema_run_locked(args, cfg, st, spath, lo, hi, settings, rig, out: Path) -> int:
    # everything is validated: now the heavy part
    from hydromodal.ema.checks import field_json, field_text
    from hydromodal.ema.report import (
        candidates_text,
        dwell_text,
        mode_rows,
        outside_modes,
        outside_text,
        unexplained_text,
        write_report,
    )
    from hydromodal.ema.run import compare_with_truth, run_ema
    from hydromodal.ema.store import SurveyStore
    from hydromodal.ema.uff import write_uff
    from hydromodal.plant.structure import read_text_file
    from hydromodal.runtime.recorder import Recorder

    extra = rig.extra_fields
    for n in ("ema.h5", "dwells.h5"):
        if (out / n).exists():
            (out / n).unlink()
    rec = Recorder(out / "dwells.h5", cfg, "", meta={"command": "ema run", "rig": args.rig,
                                                    "structure": st.name}, extra_fields=extra)
    store = SurveyStore(out / "ema.h5", cfg, st, read_text_file(spath, "structure file"),
                        settings=settings, f_range=(lo, hi))
    progress = _stderr_progress(args, lambda stage, i, n, f:
                                f"{stage:12s} {i:4d}/{n:<4d} {f:7.3f} Hz")

    try:
        result = run_ema(cfg, st, lo, hi, settings, recorder=rec, survey_recorder=store,
                         progress=progress, rig=rig)
        store.write_frf(result.survey, st.sensor_names)
        store.write_fit(result.fit.to_json())
        store.write_field_checks(field_json(result))
    except RuntimeError as exc:  # a trip during the survey: what was measured stays on disk
        print(f"hydromodal: {exc}; the data measured so far is in {out / 'ema.h5'}",
              file=sys.stderr)
        return 1
    finally:
        rec.close()
        store.close()
    truth = compare_with_truth(result, st)
    f, h, _ = result.survey.arrays()
    uff = write_uff(out / "ema.uff", st, f, h, result.modes, f_range=(lo, hi))
    files = [str(p) for p in write_report(result, st, out, truth)] + [
        str(out / "ema.h5"), str(out / "dwells.h5"), str(uff)]
    rows = mode_rows(result, truth)
    delay = input_delay_report(rig, st.sensor_names, [r["frequency_hz"] for r in rows],
                               settings.correct_input_delay)
    with open(out / "report.md", "a", encoding="utf-8") as fh:
        fh.write("\n" + "\n".join(["## Input delays", "", *delay["text"]]) + "\n")
    survey_s = sum(s["rig_time_s"] for s in result.stages if s["stage"] != "dwells")
    lines = [f"EMA of {st.name}: {len(f)} FRF points ({args.survey}), {len(rows)} modes; "
             f"survey {survey_s:.0f} s, whole test {result.simulated_s:.0f} s of rig time, "
             f"simulated in {result.wall_s:.1f} s",
             *(_mode_lines(rows, True) if rows else [
                 f"no mode in {lo:g}-{hi:g} Hz: the response there is explained by the "
                 "residual terms of modes outside the range"]),
             *unexplained_text(result), *outside_text(outside_modes(result.fit), lo, hi),
             *candidates_text(result.candidates), *dwell_text(result), *field_text(result),
             *delay["text"][:1], f"report: {out / 'report.md'}"]
    emit({"structure": st.name, "rig": {"kind": args.rig,
                                        **rig.timing_summary()},
          "survey": args.survey, "modes": rows,
           "unexplained": result.unexplained, "stages": result.stages,
           "outside_range": outside_modes(result.fit),
           "candidates": [m.to_json() for m in result.candidates],
           "mac_matrix": result.mac_matrix.tolist(), "dwells": result.dwell_results,
           "trips": result.trips, "frf_points": len(f), "survey_rig_time_s": survey_s,
           "simulated_s": result.simulated_s, "wall_s": result.wall_s,
           "chi2_reduced": result.fit.chi2_reduced, "field": field_json(result),
           "files": files, "input_delay": {k: v for k, v in delay.items() if k != "text"}},
          args.json, "\n".join(lines))
    return 1 if result.trips else 0


def input_delay_report(rig, sensors, mode_hz, corrected: bool) -> dict:
    """The rig's input delay per sensor relative to the force and the FRF phase error it
    makes at each identified mode: taken out (``corrected``) or left in the FRFs."""
    d = list(rig.input_delay_s()) or [0.0] * (len(sensors) + 1)
    rel = {n: d[k + 1] - d[0] for k, n in enumerate(sensors)}
    worst = max(rel.values(), key=abs, default=0.0)
    err = [{"frequency_hz": f, "phase_deg": {n: 360.0 * f * r for n, r in rel.items()}}
           for f in mode_hz]
    if not any(rel.values()):
        text = ["input delays: none (the acquisition adds no delay between force and "
                "accelerations)"]
    else:
        at = ", ".join(f"{360.0 * f * worst:.2f} deg at {f:.3f} Hz" for f in mode_hz)
        text = [f"input delays: accelerations {worst * 1e3:.3f} ms behind the force "
                f"(delta-sigma filter); FRF phase {'corrected' if corrected else 'NOT corrected'}"
                f" -- the error {'taken out' if corrected else 'left in'}: {at or 'no mode'}"]
    return {"delay_s": {"force": d[0], **{n: d[k + 1] for k, n in enumerate(sensors)}},
            "corrected": corrected, "phase_error_at_modes": err, "text": text}


def cmd_ema_identify(args: argparse.Namespace) -> int:
    """Identify again from the FRFs an ``ema run`` recorded, or from a UFF file of FRFs
    (no rig needed)."""
    from hydromodal.ema.store import load_frf
    from hydromodal.ema.uff import is_uff, read_uff_frf

    uff_in = is_uff(args.run)
    data = read_uff_frf(args.run) if uff_in else load_frf(args.run)
    lo, hi = _range(args.range) if args.range else data.range_hz
    f = data.frequency_hz
    if not (f.min() <= hi and f.max() >= lo) or ((f >= lo) & (f <= hi)).sum() < 8:
        raise InputError(f"--range {lo:g}:{hi:g}: fewer than 8 survey points inside "
                         f"(the survey covers {f.min():g}-{f.max():g} Hz)")
    if not (data.h[:, (f >= lo) & (f <= hi)] != 0).any():
        raise InputError(f"{args.run}: the FRFs are zero at every point in {lo:g}-{hi:g} Hz: "
                         "nothing to identify there")
    if args.max_modes is not None and not 1 <= args.max_modes <= 60:
        raise InputError("--max-modes must be in [1, 60]")
    if args.out:
        _check_out(Path(args.out), True, ())
    from hydromodal.analysis.modal import identify

    t = time.perf_counter()
    fit = identify(f, data.h, noise=data.noise, f_lo=lo, f_hi=hi,
                   sensor_names=data.sensor_names, max_modes=args.max_modes)
    wall = time.perf_counter() - t
    from hydromodal.ema.report import candidates_text, outside_modes, outside_text
    from hydromodal.ema.run import split_confident

    modes, candidates = split_confident(fit.modes)
    rows = [{"mode": i + 1, **m.to_json(), "damping_pct": m.damping_ratio * 100,
             "damping_std_pct": m.damping_std * 100} for i, m in enumerate(modes)]
    unexpl = [u.to_json() for u in fit.unexplained]
    outside = outside_modes(fit)
    files = []
    if args.out:
        out = Path(args.out)
        if not uff_in:  # a UFF file from elsewhere has no structure file for the nodes
            from hydromodal.ema.uff import write_uff
            from hydromodal.plant.structure import load_structure

            tmp = out / "structure.toml"
            tmp.write_text(data.structure)
            st = load_structure(tmp)
            sel = (f >= lo) & (f <= hi)
            files.append(str(write_uff(out / "ema.uff", st, f[sel], data.h[:, sel],
                                       modes, f_range=(lo, hi))))
        (out / "fit.json").write_text(json.dumps(fit.to_json(), indent=1))
        files.append(str(out / "fit.json"))
    n_pts = int(((f >= lo) & (f <= hi)).sum())
    what = (f"UFF FRFs ({', '.join(data.kinds)}, reference {data.reference}, "
            f"{len(data.sensor_names)} channels)" if uff_in else "recorded FRF points")
    lines = [f"{data.structure_name}: {len(rows)} modes in {lo:g}-{hi:g} Hz from "
             f"{n_pts} {what} ({wall:.1f} s)", *_mode_lines(rows, False)]
    lines += [f"unexplained response near {u['f_center_hz']:.2f} Hz on "
              f"{', '.join(u['sensors'])}" for u in unexpl]
    lines += outside_text(outside, lo, hi)
    lines += candidates_text(candidates)
    lines += [f"note: {n}" for n in data.notes]
    emit({"structure": data.structure_name, "source": "uff" if uff_in else "ema.h5",
          "range_hz": [lo, hi], "modes": rows, "unexplained": unexpl,
          "outside_range": outside,
          "candidates": [m.to_json() for m in candidates],
          "chi2_reduced": fit.chi2_reduced, "wall_s": wall, "notes": data.notes,
          "files": files}, args.json, "\n".join(lines))
    return 0
