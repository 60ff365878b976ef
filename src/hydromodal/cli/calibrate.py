"""``hydromodal calibrate RUN.h5 [RUN.h5 ...]``: fit the twin's uncertain parameters to
recordings (issue 13; ``hydromodal.tuning.calibrate``)."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path


def add_parser(sub) -> None:
    """Register the ``calibrate`` command."""
    c = sub.add_parser("calibrate", help="fit the twin's plant parameters to recorded runs")
    c.add_argument("runs", nargs="+", metavar="RUN.h5|FRF.json",
                   help="recorded runs (steps, sines) or FRF files of `hydromodal frf --out`")
    c.add_argument("--config", metavar="START", help="starting configuration (default: the "
                   "default twin)")
    c.add_argument("--fit", nargs="+", metavar="NAME", help="dotted parameter names "
                   "(default: all fittable ones)")
    c.add_argument("--out", metavar="rig.toml", help="write the calibrated configuration")
    c.add_argument("--json", action="store_true")
    c.set_defaults(func=cmd_calibrate)


def cmd_calibrate(args: argparse.Namespace) -> int:
    """Load the records, fit, print the table (or JSON), write ``--out``."""
    from hydromodal.config import load_config
    from hydromodal.tuning import calibrate as cal

    names = cal.check_fit_names(args.fit) if args.fit else None
    start = load_config(args.config)
    records = [cal.load_any(p) for p in args.runs]
    result = cal.calibrate(records, start, names)
    if args.out:
        Path(args.out).write_text(cal.calibrated_toml(result, start))
    if args.json:
        out = result.to_json()
        out["out"] = args.out
        print(json.dumps(out, indent=2))
    else:
        print(cal.report_text(result))
        if args.out:
            print(f"calibrated configuration: {args.out}")
    sys.stdout.flush()
    return 0
