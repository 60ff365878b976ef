"""Gain schedule: frequency -> (Kp, Ti, Td), TOML in/out, linear interpolation.

The "adaptive PID" the thesis's conclusions ask for: ``hydromodal tune`` writes one, and
``hydromodal modal run --schedule F`` applies the scheduled gains per mode (bumplessly,
through the tick's gain transition).
"""

from __future__ import annotations

import math
import tomllib
from pathlib import Path

import numpy as np
import tomli_w

from hydromodal.config import RigConfig
from hydromodal.errors import ConfigError


class Schedule:
    """Gains interpolated linearly in frequency between points, held beyond the ends."""

    def __init__(self, points: list[dict], meta: dict | None = None) -> None:
        if not points:
            raise ConfigError("gain schedule has no point")
        pts = sorted(points, key=lambda p: p["frequency_hz"])
        self.points = pts
        self.meta = meta or {}
        self.f = np.array([p["frequency_hz"] for p in pts])
        self.kp = np.array([p["kp"] for p in pts])
        self.td = np.array([p["td_s"] for p in pts])
        self.inv_ti = np.array([0.0 if math.isinf(p["ti_s"]) else 1.0 / p["ti_s"] for p in pts])

    def __call__(self, frequency_hz: float) -> tuple[float, float, float]:
        kp = float(np.interp(frequency_hz, self.f, self.kp))
        td = float(np.interp(frequency_hz, self.f, self.td))
        inv = float(np.interp(frequency_hz, self.f, self.inv_ti))
        return kp, (math.inf if inv == 0.0 else 1.0 / inv), td

    def to_toml(self) -> str:
        """TOML text (``ti_s = inf`` for no integral action)."""
        return "# hydromodal gain schedule: frequency -> PID gains\n" + tomli_w.dumps(
            {**self.meta, "point": self.points})

    def save(self, path: str | Path) -> None:
        """Write the schedule."""
        Path(path).write_text(self.to_toml())


def load_schedule(path: str | Path, cfg: RigConfig) -> Schedule:
    """Read and validate a schedule; every point's gains within the controller's limits."""
    p = Path(path)
    try:
        from hydromodal.config import decode_text

        data = tomllib.loads(decode_text(p.read_bytes(), p, "gain schedule"))
    except OSError as exc:
        raise ConfigError(f"{p}: cannot read schedule ({exc.strerror})") from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{p}: not valid TOML: {exc}") from None
    pts = data.get("point")
    if not isinstance(pts, list) or not pts:
        raise ConfigError(f"{p}: no [[point]] table")
    out = []
    for i, pt in enumerate(pts, 1):
        where = f"{p}: point {i}"
        if not isinstance(pt, dict):
            raise ConfigError(f"{where}: not a table")
        extra = set(pt) - {"frequency_hz", "kp", "ti_s", "td_s"}
        if extra:
            raise ConfigError(f"{where}: unknown key(s) {', '.join(sorted(extra))}")
        try:
            f = float(pt["frequency_hz"])
            kp = float(pt["kp"])
            ti = float(pt.get("ti_s", math.inf))
            td = float(pt.get("td_s", 0.0))
        except (KeyError, TypeError, ValueError) as exc:
            raise ConfigError(f"{where}: needs numeric frequency_hz and kp ({exc})") from None
        if not (math.isfinite(f) and 0 < f <= cfg.limits.max_frequency_hz):
            raise ConfigError(f"{where}: frequency_hz {f:g} outside (0, "
                              f"{cfg.limits.max_frequency_hz:g}] Hz")
        from hydromodal.config.limits import bad_gain

        bad = bad_gain(kp, ti, td)
        if bad is not None:
            raise ConfigError(f"{where}: {bad[0]}: {bad[1]}")
        out.append({"frequency_hz": f, "kp": kp, "ti_s": ti, "td_s": td})
    meta = {k: v for k, v in data.items() if k != "point"}
    return Schedule(out, meta)
