"""``hydromodal serve``: the web front panel (Appendix A-VI)."""

from __future__ import annotations

import argparse

from hydromodal.cli.common import args_config, number


def cmd_serve(args: argparse.Namespace) -> int:
    """The web front panel on the simulated rig (or the configured rig)."""
    from hydromodal.ui.panel import Panel, new_token
    from hydromodal.ui.server import is_loopback, serve

    cfg = args_config(args)
    token = None if is_loopback(args.host) else new_token()
    from hydromodal.paths import check_output_dir

    runs = check_output_dir(args.runs_dir, "--runs-dir")
    controller = None
    if args.rig != "sim":  # an NI-DAQmx rig (the fake paced to the wall clock)
        from hydromodal.cli.runtime import make_cli_rig
        from hydromodal.runtime.controller import Controller

        controller = Controller(cfg, make_cli_rig(args, cfg, pace=True), realtime=True)
    panel = Panel(cfg, runs_dir=runs, controller=controller)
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
    finally:
        panel.ctl.rig.close()
    return 0


def add_parsers(sub) -> None:
    """Register this group's commands."""
    mass = number(0.0, 1e5)
    sv = sub.add_parser("serve", help="web front panel (Appendix A-VI) on the simulated rig")
    sv.add_argument("--host", default="127.0.0.1")
    sv.add_argument("--port", type=int, default=8080)
    sv.add_argument("--config", metavar="F")
    sv.add_argument("--load-mass", type=mass, metavar="KG")
    sv.add_argument("--runs-dir", default="runs", metavar="DIR", help="where recordings go")
    from hydromodal.cli.runtime import add_rig_options

    add_rig_options(sv)
    sv.set_defaults(func=cmd_serve)
