"""One table of operator-facing limits: gain ranges and the sine envelope.

Everything that accepts gains (configuration, gain schedules, the command line, the
panel, the controller) takes its range from :data:`GAIN_RANGES`; everything that accepts
a sine (plans, ``free sine``, the panel's generator) is checked by
:func:`sine_problems` — the same envelope, the same messages, before anything moves.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

if TYPE_CHECKING:  # config/rig.py reads the gain ranges from here: no import circle
    from hydromodal.config.rig import RigConfig

#: sqrt(3) of the critical speed (eq. 2.19), defined once here (no numpy: the parser needs
#: none); analysis.envelope and runtime.plan import it
SQRT3 = math.sqrt(3.0)


@dataclass(frozen=True)
class Range:
    """A closed or half-open range of one quantity."""

    label: str
    lo: float
    hi: float
    lo_open: bool = False
    inf_ok: bool = False  #: +inf accepted (Ti: no integral action)
    unit: str = ""

    def text(self) -> str:
        """``(0, 1000]`` style."""
        hi = "inf" if self.inf_ok else f"{self.hi:g}"
        return f"{'(' if self.lo_open else '['}{self.lo:g}, {hi}]" + (
            f" {self.unit}" if self.unit else "")

    def problem(self, v) -> str | None:
        """Why ``v`` is refused, or ``None``."""
        if isinstance(v, bool) or not isinstance(v, int | float):
            return f"{self.label} = {v!r} is not a number"
        if math.isnan(v):
            return f"{self.label} is not a number (NaN)"
        if math.isinf(v):
            if v > 0 and self.inf_ok:
                return None
            return f"{self.label} must be finite"
        if v < self.lo or (self.lo_open and v == self.lo) or v > self.hi:
            return f"{self.label} = {v:g} outside {self.text()}"
        return None


#: PID gains of eq. 2.2.  Kp = 0 is refused: nothing would move (the loop is open).
GAIN_RANGES = {
    "kp": Range("Kp", 0.0, 1000.0, lo_open=True),
    "ti_s": Range("Ti", 0.0, math.inf, lo_open=True, inf_ok=True, unit="s"),
    "td_s": Range("Td", 0.0, 10.0, unit="s"),
}


#: what a refused gain's limit adds to its range
GAIN_NOTES = {"kp": " (0 leaves the loop open: nothing would move)",
              "ti_s": " (inf for no integral action)", "td_s": ""}


def bad_gain(kp, ti, td) -> tuple[str, str] | None:
    """``(key, why)`` of the first gain outside :data:`GAIN_RANGES`, or ``None``: the one
    check of a gain set (configuration, controller, panel, gain schedules)."""
    for key, v in (("kp", kp), ("ti_s", ti), ("td_s", td)):
        p = GAIN_RANGES[key].problem(v)
        if p:
            return key, p
    return None


def gain_range_problem(kp, ti, td) -> str | None:
    """Why the first gain outside :data:`GAIN_RANGES` is refused, or ``None``."""
    bad = bad_gain(kp, ti, td)
    return None if bad is None else bad[1]


def sine_problems(cfg: RigConfig, f: float, a_m: float, offset_m: float = 0.0) -> list[str]:
    """The envelope of a sine (frequency, amplitude, offset): every broken rule, named.

    Plans and free sines use this one check: frequency range, usable stroke, maximum
    acceleration w^2 A (with ``limits.acceleration_tolerance``) and the rig's critical
    speed sqrt(3) w A (eq. 2.17-2.19).
    """
    out: list[str] = []
    lim = cfg.limits
    if f < lim.min_frequency_hz:
        out.append(f"frequency {f:g} Hz below the configured minimum "
                   f"{lim.min_frequency_hz:g} Hz (limits.min_frequency_hz: its fades alone "
                   f"would take {2 * cfg.generator.fade_cycles / max(f, 1e-300):.3g} s)")
    if f > lim.max_frequency_hz:
        out.append(f"frequency {f:g} Hz above the configured maximum "
                   f"{lim.max_frequency_hz:g} Hz (limits.max_frequency_hz)")
    half = cfg.usable_half_stroke_m
    if abs(offset_m) + a_m > half + 1e-12:
        what = (f"amplitude {a_m * 1e3:g} mm" if offset_m == 0 else
                f"offset + amplitude {(abs(offset_m) + a_m) * 1e3:g} mm")
        out.append(f"{what} above the usable half stroke {half * 1e3:g} mm (stroke "
                   f"{cfg.actuator.stroke_m * 1e3:g} mm / 2 minus the soft-limit and "
                   "reference margins)")
    w = 2 * math.pi * f
    acc = w * w * a_m
    if acc > lim.max_acceleration_m_s2 * (1 + lim.acceleration_tolerance):
        amax_a = lim.max_acceleration_m_s2 / (w * w)
        out.append(f"acceleration w^2 A = {acc:.3f} m/s^2 above the maximum "
                   f"{lim.max_acceleration_m_s2:g} m/s^2 (limits.max_acceleration_m_s2); at "
                   f"{f:g} Hz the amplitude may be at most {amax_a * 1e3:.3f} mm")
    spc = SQRT3 * w * a_m
    if spc >= cfg.critical_speed_m_s:
        out.append(f"critical speed sqrt(3) w A = {spc * 1e3:.1f} mm/s at or above the rig's "
                   f"{cfg.critical_speed_m_s * 1e3:.1f} mm/s (Qr / (A sqrt 3), eq. 1.20 at "
                   "Pl = 2Ps/3)")
    return out


#: peak of the quintic smoothstep's second derivative, max s''(t) = 10 / sqrt(3)
SMOOTHSTEP5_PEAK_ACC = 10.0 / math.sqrt(3.0)


def step_rise_s(cfg: RigConfig, height_m: float) -> float:
    """Rise time of a quintic-smoothstep step of ``height_m`` whose peak acceleration
    is ``limits.max_acceleration_m_s2`` (the generator shapes steps to the limits)."""
    return math.sqrt(SMOOTHSTEP5_PEAK_ACC * abs(height_m) / cfg.limits.max_acceleration_m_s2)
