"""The ``hydromodal`` command: the parser assembled from the command modules, and the
one place where a refused input becomes a one-line message and exit status 2.

Units at this edge are the thesis's: mm, Hz, mm/s, %.  Every command that produces
numbers has ``--json`` (one object on stdout).  Bad input ends with a one-line message
on stderr and exit status 2, before anything runs.

Building the parser imports nothing heavy (numpy, numba, scipy, h5py, matplotlib, the
runtime are imported by the commands that need them): ``--help``, ``plan check`` and
``config`` answer in a fraction of a second.

Command groups, one module each: ``model`` (model, limits, config), ``simulate``,
``tune``, ``calibrate``, ``runtime`` (plan, modal, free, export, recover), ``serve``,
``frf``, ``ema``, ``hardware``, ``warmup``.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

from hydromodal.cli import (
    calibrate,
    ema,
    frf,
    hardware,
    model,
    runtime,
    serve,
    simulate,
    tune,
    warmup,
)
from hydromodal.cli.common import EXIT_FAILURE, EXIT_USAGE, emit, number
from hydromodal.errors import HydromodalError


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of the ``hydromodal`` command."""
    p = argparse.ArgumentParser(
        prog="hydromodal",
        description="Servo-hydraulic exciter for modal analysis: model, simulate, analyse.",
    )
    sub = p.add_subparsers(dest="command", required=True)
    model.add_parsers(sub)
    simulate.add_parsers(sub)
    runtime.add_parsers(sub, number, number(0.0, 1e5))
    tune.add_parsers(sub)
    serve.add_parsers(sub)
    frf.add_parsers(sub)
    ema.add_parser(sub, number)
    calibrate.add_parser(sub)
    hardware.add_parser(sub)
    warmup.add_parsers(sub)
    return p


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``hydromodal`` console script."""
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        if not hasattr(args, "func"):
            return int(runtime.run(args, lambda obj, text: emit(obj, args.json, text)))
        return int(args.func(args))
    except HydromodalError as exc:
        print(f"hydromodal: error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    except OSError as exc:  # a file the checks could not foresee (disk full, permissions)
        import errno

        where = f"{exc.filename}: " if getattr(exc, "filename", None) else ""
        text = str(exc.strerror or exc).strip().splitlines()
        first = text[0] if text else type(exc).__name__
        print(f"hydromodal: error: {where}{first}", file=sys.stderr)
        # a full disk (or an I/O failure) while running is not bad input: exit 1
        runtime_failure = exc.errno in (errno.ENOSPC, errno.EIO, errno.EDQUOT) or \
            "no space" in str(exc).lower()
        return EXIT_FAILURE if runtime_failure else EXIT_USAGE
    except KeyboardInterrupt:
        print("hydromodal: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())



if __name__ == "__main__":
    sys.exit(main())
