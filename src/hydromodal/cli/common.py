"""What every command module shares: argument types, output, the configuration."""

from __future__ import annotations

import argparse
import json
import math
from typing import Any

from hydromodal.config import RigConfig, load_config

EXIT_USAGE = 2
#: a failure while running (a full disk), not bad input
EXIT_FAILURE = 1


def number(lo: float | None = None, hi: float | None = None, *, lo_open: bool = False,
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


def integer(lo: int, hi: int):
    """An argparse type: a whole number in ``[lo, hi]`` (the limit named when refused)."""
    def conv(text: str) -> int:
        try:
            v = int(text.strip(), 10) if "_" not in text else None
        except ValueError:
            v = None
        if v is None:
            raise argparse.ArgumentTypeError(f"{text!r} is not a whole number")
        if not lo <= v <= hi:
            raise argparse.ArgumentTypeError(f"{text} outside [{lo}, {hi}]")
        return v

    return conv


def gain_list(text: str) -> list[float]:
    conv = number(0.0, 1000.0, lo_open=True)
    vals = [conv(p) for p in text.split(",") if p.strip()]
    if not vals:
        raise argparse.ArgumentTypeError("give at least one gain")
    return vals


def clean(obj: Any) -> Any:
    """JSON-safe copy: numpy to Python, non-finite floats to null."""
    from hydromodal.jsonsafe import json_safe

    return json_safe(obj)


def emit(obj: dict[str, Any], as_json: bool, text: str) -> None:
    if as_json:
        print(json.dumps(clean(obj), indent=2))
    else:
        print(text)


def fmt(v: Any, spec: str = ".4g") -> str:
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "—"
    return format(v, spec)


def args_config(args: argparse.Namespace) -> RigConfig:
    cfg = load_config(getattr(args, "config", None))
    if getattr(args, "load_mass", None) is not None:
        cfg = cfg.with_load_mass(args.load_mass)
    return cfg


def check_plot_path(path: str | None) -> None:
    if path is None:
        return
    from hydromodal.paths import check_output

    check_output(path, "--plot", suffixes=(".png", ".pdf", ".svg"), overwrite=True)

