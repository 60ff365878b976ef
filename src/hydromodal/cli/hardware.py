"""``hydromodal hardware check``: what the NI-DAQmx driver sees and what the inputs read."""

from __future__ import annotations

import argparse


def add_parser(sub) -> None:
    """Register ``hardware check`` on the main parser."""
    hw = sub.add_parser("hardware", help="NI-DAQmx hardware (docs/hardware.md)")
    hsub = hw.add_subparsers(dest="hardware_cmd", required=True)
    c = hsub.add_parser("check", help="devices and their capabilities, the [daqmx] map, the "
                                      "watchdog's guard, the loop's tasks committed (not "
                                      "started) and their rates, every input read once "
                                      "(valve off)")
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
    _emit(r, args.json, "\n".join(check_table(r["rows"])))
    return 1 if r["problems"] else 0


def check_table(rows: list[dict]) -> list[str]:
    """The check as one table: status, item, what was found; the action under a line
    that is not ok."""
    w = max([len(r["item"]) for r in rows], default=4)
    out = [f"{'STATUS':<6}  {'CHECK':<{w}}  RESULT"]
    for r in rows:
        out.append(f"{r['status']:<6}  {r['item']:<{w}}  {r['detail']}")
        if r["action"] and r["status"] != "ok":
            out.append(f"{'':<6}  {'':<{w}}  -> {r['action']}")
        elif r["action"] and r["item"] == "watchdog guard":
            out.append(f"{'':<6}  {'':<{w}}  -> {r['action']}")
    bad = sum(r["status"] == "FAIL" for r in rows)
    out.append(f"{len(rows)} checks: {bad} FAIL, "
               f"{sum(r['status'] == 'warn' for r in rows)} warn "
               f"({'not ready: act on the FAIL lines' if bad else 'ready for the dry run'})")
    return out
