"""``hydromodal hardware check``: what the NI-DAQmx driver sees and what the inputs read."""

from __future__ import annotations

import argparse


def add_parser(sub) -> None:
    """Register ``hardware check`` on the main parser."""
    hw = sub.add_parser("hardware", help="NI-DAQmx hardware (docs/hardware.md)")
    hsub = hw.add_subparsers(dest="hardware_cmd", required=True)
    c = hsub.add_parser("check", help="list devices, check the [daqmx] channel map against "
                                      "them, read every input once (valve off)")
    c.add_argument("--config", metavar="F", help="rig TOML with a [daqmx] channel map")
    c.add_argument("--rig", choices=("daqmx", "daqmx-twin"), default="daqmx")
    c.add_argument("--topology", choices=("direct", "outer"))
    c.add_argument("--json", action="store_true")
    c.set_defaults(func=cmd_hardware_check)


def cmd_hardware_check(args: argparse.Namespace) -> int:
    """Report devices, the map check and one reading of every input; 0 if all is well."""
    from hydromodal.cli.common import emit as _emit
    from hydromodal.config import load_config
    from hydromodal.rig.daqmx import channel_map_for
    from hydromodal.rig.daqmx.check import hardware_check

    cfg = load_config(args.config)
    chmap = channel_map_for(args.config, cfg, args.rig, args.topology)
    if args.rig == "daqmx":
        from hydromodal.rig.daqmx.driver import real_driver

        driver = real_driver()
    else:
        from hydromodal.rig.daqmx.fake import FakeHardware, fake_driver

        driver = fake_driver(FakeHardware(cfg, chmap))
    r = hardware_check(driver, chmap, cfg)
    lines = [f"driver: {r['driver']}", "devices:"]
    for name, d in r["devices"].items():
        n = {k: len(d[k]) for k in ("ai", "ao", "do", "di")}
        lines.append(f"  {name:<10} {d['product_type']:<10} AI {n['ai']:>2}  AO {n['ao']:>2}  "
                     f"DO {n['do']:>2}  DI {n['di']:>2}"
                     + ("  (simulated)" if d.get("simulated") else ""))
    lines.append(f"channel map {r['map']} ({r['topology']} loop): matches the devices")
    lines.append("inputs (read once, on demand; no output driven):")
    for i in r["inputs"]:
        if "iepe_current_ma" in i:
            lines.append(f"  {i['role']:<16} {i['channel']:<22} {'IEPE':>9} "
                         f"{i['iepe_current_ma']:g} mA = {i['value']:.6g} {i['unit']}")
        elif "volts" in i:
            lines.append(f"  {i['role']:<16} {i['channel']:<22} {i['volts']:9.4f} V  "
                         f"= {i['value']:.6g} {i['unit']}")
        else:
            lines.append(f"  {i['role']:<16} {i['channel']:<22} {i['level']:>9}    "
                         f"= {'PRESSED' if i['pressed'] else 'released'}")
    lines += [f"warning: {p}" for p in r["problems"]]
    _emit(r, args.json, "\n".join(lines))
    return 1 if r["problems"] else 0
