"""``hydromodal serve``: the web front panel (Appendix A-VI)."""

from __future__ import annotations

import argparse
from pathlib import Path

from hydromodal.cli.common import args_config, number
from hydromodal.errors import InputError


def cmd_serve(args: argparse.Namespace) -> int:
    """The web front panel on the simulated rig (or the configured rig)."""
    from hydromodal.ui.panel import Panel, new_token
    from hydromodal.ui.server import is_loopback, serve

    cfg = args_config(args)
    opened = open_dir(args.open) if args.open else None  # refused before anything starts
    token = None if is_loopback(args.host) else new_token()
    from hydromodal.paths import check_output_dir

    runs = check_output_dir(args.runs_dir, "--runs-dir")
    controller = None
    if args.rig != "sim":  # an NI-DAQmx rig (the fake paced to the wall clock)
        from hydromodal.cli.runtime import make_cli_rig
        from hydromodal.runtime.controller import Controller

        controller = Controller(cfg, make_cli_rig(args, cfg, pace=True), realtime=True)
    panel = Panel(cfg, runs_dir=runs, controller=controller)
    desk = None
    if args.rig == "sim":  # the EMA page tests a twin of the structure (hardware: ema run)
        from hydromodal.ema.desk import EmaDesk

        # the EMA page's runs: the --runs-dir, or the folder of the run --open names
        desk = EmaDesk(cfg, runs if opened is None else opened.parent)
        desk.initial_run = opened.name if opened is not None else None
    q = f"?token={token}" if token else ""
    if token:
        print(f"access token (required for every request): {token}", flush=True)
    from hydromodal.ui.server import reachable_hosts

    urls = [f"http://{h}:{args.port}/{q}" for h in reachable_hosts(args.host)]
    print(f"hydromodal front panel on {', '.join(urls)}", flush=True)
    try:
        serve(args.host, args.port, panel, token, ema=desk)
    except KeyboardInterrupt:
        pass
    finally:
        panel.ctl.rig.close()
    return 0


def open_dir(run: str) -> Path:
    """The folder of the run ``--open`` names (the folder, or its ``ema.h5``), checked:
    it must hold a readable ``ema.h5`` of an ``ema run``."""
    from hydromodal.ema.store import load_frf

    p = Path(run)
    d = p.parent if p.name == "ema.h5" or p.suffix == ".h5" else p
    if p.suffix == ".h5" and p.name != "ema.h5":
        raise InputError(f"--open {run}: give an `ema run` folder or its ema.h5")
    load_frf(d / "ema.h5")  # refused with the file and the dataset named
    return d.resolve()


def add_parsers(sub) -> None:
    """Register this group's commands."""
    mass = number(0.0, 1e5)
    sv = sub.add_parser("serve", help="web front panel (Appendix A-VI) on the simulated rig")
    sv.add_argument("--host", default="127.0.0.1")
    sv.add_argument("--port", type=int, default=8080)
    sv.add_argument("--config", metavar="F")
    sv.add_argument("--load-mass", type=mass, metavar="KG")
    sv.add_argument("--runs-dir", default="runs", metavar="DIR",
                    help="where recordings and the EMA page's runs go")
    sv.add_argument("--open", metavar="RUN", help="open this EMA run (its folder or ema.h5) on "
                    "the EMA page; its folder's runs are listed there, new runs go beside it")
    from hydromodal.cli.runtime import add_rig_options

    add_rig_options(sv)
    sv.set_defaults(func=cmd_serve)
