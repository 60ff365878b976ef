"""Command line: ``hydromodal model | limits | simulate | config``.

Units at this edge are the thesis's: mm, Hz, mm/s, %.  Every command that produces
numbers has ``--json`` (one object on stdout).  Bad input ends with a one-line message
on stderr and exit status 2, before anything runs.

Building the parser imports nothing heavy (numpy, numba, scipy, h5py, matplotlib, the
runtime are imported by the commands that need them): ``--help``, ``plan check`` and
``config`` answer in a fraction of a second.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from hydromodal.config import RigConfig, load_config
from hydromodal.errors import HydromodalError, InputError

EXIT_USAGE = 2


# ---- argument types ----------------------------------------------------------------
def _number(lo: float | None = None, hi: float | None = None, *, lo_open: bool = False,
            allow_inf: bool = False):
    def conv(text: str) -> float:
        try:
            v = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
        if math.isnan(v) or (math.isinf(v) and not allow_inf):
            raise argparse.ArgumentTypeError(f"{text!r} must be a finite number")
        if lo is not None and (v < lo or (lo_open and v == lo)):
            raise argparse.ArgumentTypeError(f"{text} must be {'>' if lo_open else '>='} {lo:g}")
        if hi is not None and v > hi and not (allow_inf and math.isinf(v)):
            raise argparse.ArgumentTypeError(f"{text} must be <= {hi:g}")
        return v

    return conv


def _gain_list(text: str) -> list[float]:
    conv = _number(0.0, 1000.0, lo_open=True)
    vals = [conv(p) for p in text.split(",") if p.strip()]
    if not vals:
        raise argparse.ArgumentTypeError("give at least one gain")
    return vals


# ---- output helpers ------------------------------------------------------------------
def _clean(obj: Any) -> Any:
    """JSON-safe copy: numpy to Python, non-finite floats to null."""
    from hydromodal.jsonsafe import json_safe

    return json_safe(obj)


def _emit(obj: dict[str, Any], as_json: bool, text: str) -> None:
    if as_json:
        print(json.dumps(_clean(obj), indent=2))
    else:
        print(text)


def _fmt(v: Any, spec: str = ".4g") -> str:
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "—"
    return format(v, spec)


def _config(args: argparse.Namespace) -> RigConfig:
    cfg = load_config(getattr(args, "config", None))
    if getattr(args, "load_mass", None) is not None:
        cfg = cfg.with_load_mass(args.load_mass)
    return cfg


def _check_plot_path(path: str | None) -> None:
    if path is None:
        return
    from hydromodal.paths import check_output

    check_output(path, "--plot", suffixes=(".png", ".pdf", ".svg"), overwrite=True)


# ---- commands ------------------------------------------------------------------------
def cmd_model(args: argparse.Namespace) -> int:
    from hydromodal.plant import linear

    _check_plot_path(args.plot)
    cfg = _config(args)
    ps = linear.pole_summary(cfg)
    two_pi = 2 * math.pi
    out = {
        "load_mass_kg": cfg.load.mass_kg,
        "omega_h_hz": ps.omega_h / two_pi,
        "zeta_h": ps.delta_h,
        "omega_h1_hz": ps.omega_h1 / two_pi,
        "omega_h2_hz": ps.omega_h2 / two_pi,
        "omega_sv_hz": cfg.servovalve.natural_frequency_hz,
        "omega_sv1_hz": ps.omega_sv1 / two_pi,
        "omega_sv2_hz": ps.omega_sv2 / two_pi,
        "zeta_sv": cfg.servovalve.damping_ratio,
        "poles_rad_s": [[float(p.real), float(p.imag)] for p in ps.poles],
        "td_limit_sv_s": ps.td_limit_sv,
        "td_limit_h1_s": ps.td_limit_h1,
        "stability": ps.stability,
        "velocity_gain_m_s_a": linear.velocity_gain(cfg),
        "kw_v_m": cfg.kw_v_m,
        "ksa_a_v": cfg.ksa_a_v,
        "ksv_m3_s_a": cfg.ksv_m3_s_a,
    }
    text = "\n".join(
        [
            f"servo-hydraulic model, load mass {cfg.load.mass_kg:g} kg "
            f"(M = {cfg.load.mass_kg + cfg.actuator.piston_mass_kg:g} kg)",
            f"  omega_h   {out['omega_h_hz']:10.2f} Hz   zeta_h {ps.delta_h:.3f}",
            f"  omega_h1  {out['omega_h1_hz']:10.2f} Hz   omega_h2 {out['omega_h2_hz']:.2f} Hz",
            f"  omega_sv  {out['omega_sv_hz']:10.2f} Hz   zeta_sv {cfg.servovalve.damping_ratio:g}",
            f"  Td limits 1/omega_sv = {ps.td_limit_sv:.5f} s, 1/omega_h1 = {ps.td_limit_h1:.5f} s",
            "  poles [rad/s]: " + ", ".join(f"{p.real:.1f}{p.imag:+.1f}j" for p in ps.poles),
            f"  stability: {ps.stability} (§1.3.6)",
        ]
    )
    if args.plot:
        from hydromodal.cli.plots import plot_model

        plot_model(cfg, args.plot)
        text += f"\n  plot: {args.plot}"
        out["plot"] = args.plot
    _emit(out, args.json, text)
    return 0


def cmd_limits(args: argparse.Namespace) -> int:
    from hydromodal.analysis.envelope import envelope, parse_range

    cfg = load_config(args.config)
    stroke = cfg.actuator.stroke_m if args.stroke_mm is None else args.stroke_mm * 1e-3
    freqs = parse_range(args.freqs)
    rows = envelope(freqs, args.max_accel, stroke)
    out = {
        "max_accel_m_s2": args.max_accel,
        "stroke_mm": stroke * 1e3,
        "rows": [r.to_json() for r in rows],
    }
    lines = [f"envelope: a_max {args.max_accel:g} m/s^2, stroke {stroke * 1e3:g} mm "
             f"(amplitude <= {stroke * 500:g} mm)",
             f"{'f [Hz]':>8} {'A [mm]':>9} {'Sp [mm/s]':>10} {'Spc [mm/s]':>11}  limit"]
    for r in rows:
        j = r.to_json()
        lines.append(f"{j['frequency_hz']:8.2f} {j['amplitude_mm']:9.2f} {j['sp_mm_s']:10.2f} "
                     f"{j['spc_mm_s']:11.2f}  {j['limited_by']}")
    _emit(out, args.json, "\n".join(lines))
    return 0


def _sim_config(args: argparse.Namespace) -> RigConfig:
    from hydromodal.rig.simulate import with_gains

    cfg = _config(args)
    return with_gains(cfg, kp=args.kp, ti=args.ti, td=args.td)


def cmd_simulate(args: argparse.Namespace) -> int:
    import numpy as np

    from hydromodal.analysis.harmonics import harmonic_errors
    from hydromodal.analysis.step import step_metrics
    from hydromodal.control.params import Signal
    from hydromodal.rig.simulate import simulate

    _check_plot_path(args.plot)
    if args.out is not None:
        from hydromodal.paths import check_output

        check_output(args.out, "--out", suffixes=None, overwrite=True)
    cfg = _sim_config(args)
    offset = args.offset * 1e-3
    if args.kind == "step":
        sig = Signal("step", args.amplitude * 1e-3, offset_m=offset)
    else:
        sig = Signal("sine", args.amplitude * 1e-3, args.frequency, offset_m=offset)
    res = simulate(cfg, sig, args.duration, args.model)
    fs = cfg.controller.rate_hz
    out: dict[str, Any] = {
        "kind": args.kind,
        "model": args.model,
        "amplitude_mm": args.amplitude,
        "kp": cfg.controller.kp,
        "ti_s": cfg.controller.ti_s,
        "td_s": cfg.controller.td_s,
        "load_mass_kg": cfg.load.mass_kg,
        "duration_s": float(res.time[-1] + 1.0 / fs),
        "samples": int(res.time.size),
        "plant_substeps": res.meta["plant_substeps"],
        "sim_wall_s": res.sim_wall_s,
        "real_time_factor": float((res.time[-1] + 1.0 / fs) / max(res.sim_wall_s, 1e-12)),
        "peak_position_mm": float(np.max(np.abs(res.position)) * 1e3),
        "peak_velocity_mm_s": float(np.max(np.abs(res.velocity)) * 1e3),
        "peak_acceleration_m_s2": float(np.max(np.abs(res.acceleration))),
        "peak_valve_current_ma": float(np.max(np.abs(res.valve_current)) * 1e3),
        "peak_load_pressure_mpa": float(np.max(np.abs(res.load_pressure)) * 1e-6),
    }
    if args.kind == "step":
        m = step_metrics(res.time, res.position - offset, sig.amplitude_m)
        out.update(m.to_json())
        text = (
            f"step {args.amplitude:g} mm, Kp {cfg.controller.kp:g}, {args.model}, "
            f"{cfg.load.mass_kg:g} kg\n"
            f"  rise time {_fmt(m.rise_time_s)} s, Sr {_fmt(m.response_speed_m_s * 1e3)} mm/s, "
            f"overshoot {_fmt(m.overshoot_pct, '.3f')} %\n"
            f"  settling {_fmt(m.settling_time_s)} s, steady-state error "
            f"{_fmt(m.steady_state_error_pct, '.4f')} %, decay ratio {_fmt(m.decay_ratio)}"
        )
    else:
        half = slice(res.time.size // 2, None)
        he = harmonic_errors(res.reference[half], res.position[half], fs, args.frequency)
        out.update(
            {
                "frequency_hz": args.frequency,
                "main_harmonic_error_pct": he.main_harmonic_error_pct,
                "static_error_pct": he.static_error_pct,
                "thd_pct": he.thd_pct,
                "phase_lag_deg": he.phase_lag_deg,
                "achieved_amplitude_mm": he.response.fundamental * 1e3,
                "periods_analysed": he.response.periods,
                "harmonics": [
                    {**h, "amplitude_mm": h.pop("amplitude") * 1e3}
                    for h in he.response.significant(0.02)
                ],
            }
        )
        text = (
            f"sine {args.frequency:g} Hz, {args.amplitude:g} mm, Kp {cfg.controller.kp:g}, "
            f"{args.model}, {cfg.load.mass_kg:g} kg\n"
            f"  achieved {he.response.fundamental * 1e3:.4f} mm, main-harmonic error "
            f"{he.main_harmonic_error_pct:.4f} %, static error {he.static_error_pct:.4f} %\n"
            f"  THD {he.thd_pct:.4f} %, phase lag {he.phase_lag_deg:.2f} deg "
            f"({he.response.periods} periods analysed)"
        )
    text += (f"\n  simulated {out['duration_s']:g} s in {res.sim_wall_s * 1e3:.1f} ms "
             f"({out['real_time_factor']:.0f}x real time)")
    if args.out:
        res.to_csv(args.out)
        out["csv"] = args.out
        text += f"\n  series: {args.out}"
    if args.plot:
        from hydromodal.cli.plots import plot_run

        plot_run(res, args.plot)
        out["plot"] = args.plot
        text += f"\n  plot: {args.plot}"
    out["config"] = cfg.to_json_dict()
    _emit(out, args.json, text)
    return 0


def cmd_gains(args: argparse.Namespace) -> int:
    """Step responses at several Kp, linear and non-linear (Figs. 2.12-2.19)."""
    from hydromodal.analysis.step import step_metrics
    from hydromodal.control.params import Signal
    from hydromodal.rig.simulate import simulate, with_gains

    _check_plot_path(args.plot)
    base = _config(args)
    sig = Signal("step", args.amplitude * 1e-3)
    runs = []
    for model in ("nonlinear", "linear"):
        for kp in args.kp:
            cfg = with_gains(base, kp=kp)
            res = simulate(cfg, sig, args.duration, model)
            m = step_metrics(res.time, res.position, sig.amplitude_m)
            runs.append({"model": model, "kp": kp, **m.to_json(), "_res": res})
    lines = [f"step {args.amplitude:g} mm, load {base.load.mass_kg:g} kg",
             f"{'model':>10} {'Kp':>7} {'tr [s]':>9} {'Sr [mm/s]':>10} {'OS [%]':>8}"]
    for r in runs:
        lines.append(f"{r['model']:>10} {r['kp']:7.3g} {_fmt(r['rise_time_s']):>9} "
                     f"{_fmt(r['response_speed_mm_s']):>10} {_fmt(r['overshoot_pct'], '.3f'):>8}")
    if args.plot:
        from hydromodal.cli.plots import plot_gains

        plot_gains([(r["model"], r["kp"], r["_res"]) for r in runs], args.amplitude, args.plot)
        lines.append(f"plot: {args.plot}")
    out = {"amplitude_mm": args.amplitude, "load_mass_kg": base.load.mass_kg,
           "runs": [{k: v for k, v in r.items() if k != "_res"} for r in runs]}
    if args.plot:
        out["plot"] = args.plot
    _emit(out, args.json, "\n".join(lines))
    return 0


def cmd_tune(args: argparse.Namespace) -> int:
    """The tuning procedure of §2.3.4 for each load mass and model."""
    import time

    from hydromodal.analysis.envelope import parse_range
    from hydromodal.tuning.procedure import schedule_points, table_2_3_conditions, tune_campaign
    from hydromodal.tuning.schedule import Schedule

    base = load_config(args.config)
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
    runs = tune_campaign(cases, conds, compensate=not args.no_compensation,
                         workers=args.workers, progress=progress)
    if not args.quiet:
        print(file=sys.stderr)
    wall = time.perf_counter() - t0
    files = []
    schedules = []
    if out is not None:
        from hydromodal.tuning.report import write_report

        files = [str(f) for f in write_report(runs, out)]
        for run in runs:
            pts = schedule_points(run)
            if pts:
                sp = out / f"schedule-{run['load_mass_kg']:g}kg-{run['model']}.toml"
                Schedule(pts, {"load_mass_kg": run["load_mass_kg"], "model": run["model"],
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
                f"{c['frequency_hz']:6.1f} {c['amplitude_mm']:7.2f} {_fmt(c['k_u']):>7} "
                f"{_fmt(c['k_spc']):>7} {_fmt(c['k_sp']):>7} {_fmt(c['k_os']):>7} "
                f"{_fmt(c['k_cd']):>7} {_fmt(c['k_sine']):>7} "
                f"{_fmt(c['main_harmonic_error_pct'], '.5f'):>10} "
                f"{_fmt(c['main_harmonic_error_compensated_pct'], '.5f'):>10}")
    if out is not None:
        lines.append(f"\ntables, figures and schedules in {out}")
    _emit(result, args.json, "\n".join(lines))
    return 0


def cmd_serve(args: argparse.Namespace) -> int:
    """The web front panel on the simulated rig (or the configured rig)."""
    from hydromodal.ui.panel import Panel, new_token
    from hydromodal.ui.server import is_loopback, serve

    cfg = _config(args)
    token = None if is_loopback(args.host) else new_token()
    from hydromodal.paths import check_output_dir

    runs = check_output_dir(args.runs_dir, "--runs-dir")
    panel = Panel(cfg, runs_dir=runs)
    q = f"?token={token}" if token else ""
    if token:
        print(f"access token (required for every request): {token}", flush=True)
    from hydromodal.ui.server import reachable_hosts

    urls = [f"http://{h}:{args.port}/{q}" for h in reachable_hosts(args.host)]
    print(f"hydromodal front panel on {', '.join(urls)}", flush=True)
    try:
        serve(args.host, args.port, panel, token)
    except KeyboardInterrupt:
        pass
    return 0


def cmd_frf(args: argparse.Namespace) -> int:
    """FRFs of the controlled and the servo-hydraulic system (Figs. 4.12, 4.13)."""
    from hydromodal.analysis.envelope import parse_range
    from hydromodal.tuning import characterise as ch

    _check_plot_path(args.plot)
    cfg = _config(args)
    if args.recordings:
        if args.frequency is None:
            raise InputError("--from needs --frequency HZ (the test frequency of the records)")
        res = ch.from_recordings(args.recordings, args.frequency)
    else:
        freqs = [float(f) for f in parse_range(args.freqs)]
        if max(freqs) > cfg.limits.max_frequency_hz:
            raise InputError(f"--freqs: above limits.max_frequency_hz "
                             f"{cfg.limits.max_frequency_hz:g} Hz")
        res = ch.measure(cfg, freqs, args.amplitude * 1e-3, args.records, args.record_s,
                         model=args.model)
    rows = ch.compare(cfg, res["controlled"])
    sh = [{"frequency_hz": p.frequency_hz, "magnitude_db": p.magnitude_db,
           "phase_deg": p.phase_deg, "coherence": p.coherence} for p in res["servo_hydraulic"]]
    lines = ["controlled system (position / reference) vs linear closed-loop model",
             f"{'f [Hz]':>7} {'|H| [dB]':>9} {'phase':>8} {'coh':>6} {'model dB':>9} "
             f"{'model ph':>9} {'ΔdB':>7} {'Δdeg':>7}"]
    for r in rows:
        lines.append(f"{r['frequency_hz']:7.2f} {r['magnitude_db']:9.3f} {r['phase_deg']:8.2f} "
                     f"{r['coherence']:6.3f} {r['model_magnitude_db']:9.3f} "
                     f"{r['model_phase_deg']:9.2f} {r['delta_db']:7.3f} {r['delta_deg']:7.2f}")
    lines.append("servo-hydraulic system (position / valve current)")
    for r in sh:
        lines.append(f"{r['frequency_hz']:7.2f} {r['magnitude_db']:9.3f} {r['phase_deg']:8.2f} "
                     f"{r['coherence']:6.3f}")
    out = {"controlled": rows, "servo_hydraulic": sh, "load_mass_kg": cfg.load.mass_kg}
    if args.plot:
        ch.plot(cfg, res, args.plot)
        out["plot"] = args.plot
        lines.append(f"plot: {args.plot}")
    _emit(out, args.json, "\n".join(lines))
    return 0


def cmd_warmup(args: argparse.Namespace) -> int:
    """Fill numba's compile cache (the install step runs this)."""
    from hydromodal.cli.warmup import warmup

    r = warmup()
    _emit(r, args.json, f"compiled code ready in {r['seconds']:.1f} s ({r['entry_points']} "
          f"functions compiled or loaded; cache {r['cache_dir']})")
    return 0


def cmd_config(args: argparse.Namespace) -> int:
    cfg = load_config(args.config)
    if args.json:
        print(json.dumps(cfg.to_json_dict(), indent=2))
    else:
        print(cfg.to_toml(), end="")
    return 0


# ---- parser --------------------------------------------------------------------------
def build_parser() -> argparse.ArgumentParser:
    """The argument parser of the ``hydromodal`` command."""
    p = argparse.ArgumentParser(
        prog="hydromodal",
        description="Servo-hydraulic exciter for modal analysis: model, simulate, analyse.",
    )
    sub = p.add_subparsers(dest="command", required=True)
    mass = _number(0.0, 1e5)

    m = sub.add_parser("model", help="poles, natural frequencies, Td limits (Tables 2.4, 2.5)")
    m.add_argument("--load-mass", type=mass, metavar="KG")
    m.add_argument("--config", metavar="F")
    m.add_argument("--json", action="store_true")
    m.add_argument("--plot", metavar="F.png")
    m.set_defaults(func=cmd_model)

    lim = sub.add_parser("limits", help="sine envelope: amplitude, Sp, Spc (Table 2.3)")
    lim.add_argument("--max-accel", type=_number(0, 1e4, lo_open=True), default=5.0,
                     metavar="M_S2")
    lim.add_argument("--stroke-mm", type=_number(0, 2000, lo_open=True), metavar="MM",
                     help="total stroke (default from the configuration)")
    lim.add_argument("--freqs", default="2:10:0.5", metavar="START:STOP:STEP")
    lim.add_argument("--config", metavar="F")
    lim.add_argument("--json", action="store_true")
    lim.set_defaults(func=cmd_limits)

    s = sub.add_parser("simulate", help="closed-loop simulation on the digital twin")
    ssub = s.add_subparsers(dest="kind", required=True)

    def common(sp: argparse.ArgumentParser, gains_list: bool = False) -> None:
        if gains_list:
            sp.add_argument("--kp", type=_gain_list, required=True, metavar="K1,K2,...")
        else:
            sp.add_argument("--kp", type=_number(0, 1000), metavar="KP")
            sp.add_argument("--ti", type=_number(0, lo_open=True, allow_inf=True), metavar="S",
                            help="integral time (inf = none)")
            sp.add_argument("--td", type=_number(0, 10), metavar="S")
            sp.add_argument("--model", choices=("linear", "nonlinear"), default="nonlinear")
            sp.add_argument("--offset", type=_number(-1000, 1000), default=0.0, metavar="MM")
            sp.add_argument("--out", metavar="F.csv")
        sp.add_argument("--load-mass", type=mass, metavar="KG")
        sp.add_argument("--duration", type=_number(0, 3600, lo_open=True), metavar="S")
        sp.add_argument("--config", metavar="F")
        sp.add_argument("--json", action="store_true")
        sp.add_argument("--plot", metavar="F.png")

    st = ssub.add_parser("step", help="step response and its metrics (§2.3.3)")
    st.add_argument("--amplitude", type=_number(0, 1000, lo_open=True), required=True,
                    metavar="MM")
    common(st)
    st.set_defaults(func=cmd_simulate)
    sn = ssub.add_parser("sine", help="sine response and its harmonic errors (eq. 2.21-2.22)")
    sn.add_argument("--frequency", type=_number(0, 1000, lo_open=True), required=True,
                    metavar="HZ")
    sn.add_argument("--amplitude", type=_number(0, 1000, lo_open=True), required=True,
                    metavar="MM")
    common(sn)
    sn.set_defaults(func=cmd_simulate)
    g = ssub.add_parser("gains", help="step responses at several Kp, linear vs non-linear")
    g.add_argument("--amplitude", type=_number(0, 1000, lo_open=True), required=True,
                   metavar="MM")
    common(g, gains_list=True)
    g.set_defaults(func=cmd_gains)

    from hydromodal.cli import runtime as cli_runtime

    cli_runtime.add_parsers(sub, _number, mass)

    tu = sub.add_parser("tune", help="the tuning procedure of §2.3.4 (Tables 2.4-2.10)")
    tu.add_argument("--load-mass", type=mass, action="append", metavar="KG",
                    help="repeat for several masses (default: the configuration's)")
    tu.add_argument("--model", choices=("linear", "nonlinear", "both"), default="nonlinear")
    tu.add_argument("--freqs", default="2:10:0.5", metavar="START:STOP:STEP")
    tu.add_argument("--max-accel", type=_number(0, 1000, lo_open=True), default=5.0,
                    metavar="M_S2")
    tu.add_argument("--config", metavar="F")
    tu.add_argument("--out", metavar="DIR", help="write tables, figures and gain schedules")
    tu.add_argument("--workers", type=int, metavar="N", help="processes (default: all cores)")
    tu.add_argument("--no-compensation", action="store_true")
    tu.add_argument("--quiet", action="store_true")
    tu.add_argument("--json", action="store_true")
    tu.set_defaults(func=cmd_tune)

    sv = sub.add_parser("serve", help="web front panel (Appendix A-VI) on the simulated rig")
    sv.add_argument("--host", default="127.0.0.1")
    sv.add_argument("--port", type=int, default=8080)
    sv.add_argument("--config", metavar="F")
    sv.add_argument("--load-mass", type=mass, metavar="KG")
    sv.add_argument("--runs-dir", default="runs", metavar="DIR", help="where recordings go")
    sv.set_defaults(func=cmd_serve)

    fr = sub.add_parser("frf", help="FRFs of the controlled and servo-hydraulic system")
    fr.add_argument("--freqs", default="1,2,5,8,10,15", metavar="LIST|START:STOP:STEP")
    fr.add_argument("--amplitude", type=_number(0, 100, lo_open=True), default=5.0,
                    metavar="MM", help="capped by the maximum acceleration per frequency")
    fr.add_argument("--records", type=int, default=6, metavar="N")
    fr.add_argument("--record-s", type=_number(0.5, 600), default=10.0, metavar="S")
    fr.add_argument("--from", dest="recordings", nargs="+", metavar="RUN.h5",
                    help="estimate from recorded runs instead (one record per file)")
    fr.add_argument("--frequency", type=_number(0, 1000, lo_open=True), metavar="HZ")
    fr.add_argument("--model", choices=("linear", "nonlinear"), default="nonlinear")
    fr.add_argument("--load-mass", type=mass, metavar="KG")
    fr.add_argument("--config", metavar="F")
    fr.add_argument("--json", action="store_true")
    fr.add_argument("--plot", metavar="F.png")
    fr.set_defaults(func=cmd_frf)

    from hydromodal.cli import ema as cli_ema

    cli_ema.add_parser(sub, _number)

    from hydromodal.cli import calibrate as cli_calibrate  # issue 13

    cli_calibrate.add_parser(sub)

    w = sub.add_parser("warmup", help="compile the loop once (fills the cache; make does it)")
    w.add_argument("--json", action="store_true")
    w.set_defaults(func=cmd_warmup)

    c = sub.add_parser("config", help="print the (validated) configuration as TOML")
    c.add_argument("--config", metavar="F")
    c.add_argument("--json", action="store_true")
    c.set_defaults(func=cmd_config)
    return p


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``hydromodal`` console script."""
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        if not hasattr(args, "func"):
            from hydromodal.cli import runtime as cli_runtime

            return int(cli_runtime.run(args, lambda obj, text: _emit(obj, args.json, text)))
        return int(args.func(args))
    except HydromodalError as exc:
        print(f"hydromodal: error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    except OSError as exc:  # a file the checks could not foresee (disk full, permissions)
        where = f"{exc.filename}: " if getattr(exc, "filename", None) else ""
        print(f"hydromodal: error: {where}{exc.strerror or exc}", file=sys.stderr)
        return EXIT_USAGE
    except KeyboardInterrupt:
        print("hydromodal: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
