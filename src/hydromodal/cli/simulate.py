"""``hydromodal simulate step | sine | gains``: closed-loop runs on the digital twin."""

from __future__ import annotations

import argparse
from typing import Any

from hydromodal.cli.common import args_config, check_plot_path, emit, fmt, gain_list, number
from hydromodal.config import RigConfig


def _sim_config(args: argparse.Namespace) -> RigConfig:
    from hydromodal.rig.simulate import with_gains

    cfg = args_config(args)
    return with_gains(cfg, kp=args.kp, ti=args.ti, td=args.td)


def cmd_simulate(args: argparse.Namespace) -> int:
    import numpy as np

    from hydromodal.analysis.harmonics import harmonic_errors
    from hydromodal.analysis.step import step_metrics
    from hydromodal.control.params import Signal
    from hydromodal.rig.simulate import simulate

    check_plot_path(args.plot)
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
            f"  rise time {fmt(m.rise_time_s)} s, Sr {fmt(m.response_speed_m_s * 1e3)} mm/s, "
            f"overshoot {fmt(m.overshoot_pct, '.3f')} %\n"
            f"  settling {fmt(m.settling_time_s)} s, steady-state error "
            f"{fmt(m.steady_state_error_pct, '.4f')} %, decay ratio {fmt(m.decay_ratio)}"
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
    emit(out, args.json, text)
    return 0


def cmd_gains(args: argparse.Namespace) -> int:
    """Step responses at several Kp, linear and non-linear (Figs. 2.12-2.19)."""
    from hydromodal.analysis.step import step_metrics
    from hydromodal.control.params import Signal
    from hydromodal.rig.simulate import simulate, with_gains

    check_plot_path(args.plot)
    base = args_config(args)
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
        lines.append(f"{r['model']:>10} {r['kp']:7.3g} {fmt(r['rise_time_s']):>9} "
                     f"{fmt(r['response_speed_mm_s']):>10} {fmt(r['overshoot_pct'], '.3f'):>8}")
    if args.plot:
        from hydromodal.cli.plots import plot_gains

        plot_gains([(r["model"], r["kp"], r["_res"]) for r in runs], args.amplitude, args.plot)
        lines.append(f"plot: {args.plot}")
    out = {"amplitude_mm": args.amplitude, "load_mass_kg": base.load.mass_kg,
           "runs": [{k: v for k, v in r.items() if k != "_res"} for r in runs]}
    if args.plot:
        out["plot"] = args.plot
    emit(out, args.json, "\n".join(lines))
    return 0


def add_parsers(sub) -> None:
    """Register this group's commands."""
    mass = number(0.0, 1e5)
    s = sub.add_parser("simulate", help="closed-loop simulation on the digital twin")
    ssub = s.add_subparsers(dest="kind", required=True)

    def common(sp: argparse.ArgumentParser, gains_list: bool = False) -> None:
        if gains_list:
            sp.add_argument("--kp", type=gain_list, required=True, metavar="K1,K2,...")
        else:
            sp.add_argument("--kp", type=number(0, 1000), metavar="KP")
            sp.add_argument("--ti", type=number(0, lo_open=True, allow_inf=True), metavar="S",
                            help="integral time (inf = none)")
            sp.add_argument("--td", type=number(0, 10), metavar="S")
            sp.add_argument("--model", choices=("linear", "nonlinear"), default="nonlinear")
            sp.add_argument("--offset", type=number(-1000, 1000), default=0.0, metavar="MM")
            sp.add_argument("--out", metavar="F.csv")
        sp.add_argument("--load-mass", type=mass, metavar="KG")
        sp.add_argument("--duration", type=number(0, 3600, lo_open=True), metavar="S")
        sp.add_argument("--config", metavar="F")
        sp.add_argument("--json", action="store_true")
        sp.add_argument("--plot", metavar="F.png")

    st = ssub.add_parser("step", help="step response and its metrics (§2.3.3)")
    st.add_argument("--amplitude", type=number(0, 1000, lo_open=True), required=True,
                    metavar="MM")
    common(st)
    st.set_defaults(func=cmd_simulate)
    sn = ssub.add_parser("sine", help="sine response and its harmonic errors (eq. 2.21-2.22)")
    sn.add_argument("--frequency", type=number(0, 1000, lo_open=True), required=True,
                    metavar="HZ")
    sn.add_argument("--amplitude", type=number(0, 1000, lo_open=True), required=True,
                    metavar="MM")
    common(sn)
    sn.set_defaults(func=cmd_simulate)
    g = ssub.add_parser("gains", help="step responses at several Kp, linear vs non-linear")
    g.add_argument("--amplitude", type=number(0, 1000, lo_open=True), required=True,
                   metavar="MM")
    common(g, gains_list=True)
    g.set_defaults(func=cmd_gains)
