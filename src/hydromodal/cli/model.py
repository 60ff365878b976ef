"""``hydromodal model | limits | config``: the linear model (Tables 2.4, 2.5), the sine
envelope (Table 2.3) and the validated configuration."""

from __future__ import annotations

import argparse
import json
import math

from hydromodal.cli.common import args_config, check_plot_path, emit, number
from hydromodal.config import load_config


def cmd_model(args: argparse.Namespace) -> int:
    from hydromodal.plant import linear

    check_plot_path(args.plot)
    cfg = args_config(args)
    ps = linear.pole_summary(cfg)
    two_pi = 2 * math.pi
    out = {
        "load_mass_kg": cfg.load.mass_kg,
        "omega_h_hz": ps.omega_h / two_pi,
        "zeta_h": ps.delta_h,
        "zeta_h_null": ps.delta_h_null,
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
            f"  omega_h   {out['omega_h_hz']:10.2f} Hz   zeta_h {ps.delta_h:.3f} (eq. 1.32), "
            f"{ps.delta_h_null:.3f} at the valve's null",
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
    emit(out, args.json, text)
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
    emit(out, args.json, "\n".join(lines))
    return 0


def cmd_config(args: argparse.Namespace) -> int:
    cfg = load_config(args.config)
    if args.json:
        print(json.dumps(cfg.to_json_dict(), indent=2))
    else:
        print(cfg.to_toml(), end="")
    return 0


def add_parsers(sub) -> None:
    """Register this group's commands."""
    mass = number(0.0, 1e5)
    m = sub.add_parser("model", help="poles, natural frequencies, Td limits (Tables 2.4, 2.5)")
    m.add_argument("--load-mass", type=mass, metavar="KG")
    m.add_argument("--config", metavar="F")
    m.add_argument("--json", action="store_true")
    m.add_argument("--plot", metavar="F.png")
    m.set_defaults(func=cmd_model)

    lim = sub.add_parser("limits", help="sine envelope: amplitude, Sp, Spc (Table 2.3)")
    lim.add_argument("--max-accel", type=number(0, 1e4, lo_open=True), default=5.0,
                     metavar="M_S2")
    lim.add_argument("--stroke-mm", type=number(0, 2000, lo_open=True), metavar="MM",
                     help="total stroke (default from the configuration)")
    lim.add_argument("--freqs", default="2:10:0.5", metavar="START:STOP:STEP")
    lim.add_argument("--config", metavar="F")
    lim.add_argument("--json", action="store_true")
    lim.set_defaults(func=cmd_limits)

    c = sub.add_parser("config", help="print the (validated) configuration as TOML")
    c.add_argument("--config", metavar="F")
    c.add_argument("--json", action="store_true")
    c.set_defaults(func=cmd_config)
