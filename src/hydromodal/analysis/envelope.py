"""Operating envelope of sine tests: amplitude per frequency, Sp and Spc (Table 2.3, Fig. 2.11).

For a maximum acceleration ``a_max`` and a stroke limit, the largest amplitude at
frequency ``f`` is ``min(a_max / w^2, stroke / 2)`` (eq. 2.17), its peak speed
``Sp = w A`` (eq. 2.18) and the critical speed ``Spc = sqrt(3) Sp`` (eq. 2.19).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from hydromodal.config.limits import SQRT3
from hydromodal.errors import InputError


@dataclass(frozen=True)
class EnvelopeRow:
    """One frequency of the envelope (SI units)."""

    frequency_hz: float
    amplitude_m: float
    sp_m_s: float
    spc_m_s: float
    limited_by: str  #: "acceleration" or "stroke"

    def to_json(self) -> dict[str, float | str]:
        """Thesis units: mm and mm/s."""
        return {
            "frequency_hz": self.frequency_hz,
            "amplitude_mm": self.amplitude_m * 1e3,
            "sp_mm_s": self.sp_m_s * 1e3,
            "spc_mm_s": self.spc_m_s * 1e3,
            "limited_by": self.limited_by,
        }


def max_amplitude(frequency_hz: float, max_accel_m_s2: float, stroke_m: float) -> float:
    """Largest sine amplitude [m] at a frequency (eq. 2.17 and the stroke)."""
    w = 2 * math.pi * frequency_hz
    return min(max_accel_m_s2 / w**2, 0.5 * stroke_m)


def sp(frequency_hz: float, amplitude_m: float) -> float:
    """Peak speed of a sine, eq. 2.18 [m/s]."""
    return 2 * math.pi * frequency_hz * amplitude_m


def spc(frequency_hz: float, amplitude_m: float) -> float:
    """Critical speed ``sqrt(3) Sp``, eq. 2.19 [m/s]."""
    return SQRT3 * sp(frequency_hz, amplitude_m)


def envelope(frequencies_hz: np.ndarray, max_accel_m_s2: float = 5.0,
             stroke_m: float = 0.206) -> list[EnvelopeRow]:
    """Rows of Table 2.3 for the given frequencies."""
    if not (math.isfinite(max_accel_m_s2) and max_accel_m_s2 > 0):
        raise InputError("maximum acceleration must be > 0 m/s^2")
    if not (math.isfinite(stroke_m) and stroke_m > 0):
        raise InputError("stroke must be > 0 mm")
    rows = []
    for f in np.asarray(frequencies_hz, dtype=float):
        if not (math.isfinite(f) and f > 0):
            raise InputError(f"frequency {f!r} Hz must be > 0")
        a = max_amplitude(f, max_accel_m_s2, stroke_m)
        lim = "stroke" if a < max_accel_m_s2 / (2 * math.pi * f) ** 2 else "acceleration"
        rows.append(EnvelopeRow(float(f), a, sp(f, a), spc(f, a), lim))
    return rows


def parse_range(text: str) -> np.ndarray:
    """``START:STOP:STEP`` (inclusive of STOP) or a comma list, in Hz."""
    try:
        if ":" in text:
            parts = [float(p) for p in text.split(":")]
            if len(parts) != 3:
                raise ValueError
            start, stop, step = parts
            if not (step > 0 and stop >= start > 0):
                raise InputError(f"frequency range {text!r}: need 0 < START <= STOP, STEP > 0")
            n = int(math.floor((stop - start) / step + 1e-9)) + 1
            if n > 10000:
                raise InputError(f"frequency range {text!r} has {n} points (limit 10000)")
            return start + step * np.arange(n)
        vals = np.array([float(p) for p in text.split(",")])
    except ValueError:
        raise InputError(f"frequency range {text!r} is not START:STOP:STEP or a list") from None
    if vals.size == 0 or np.any(~np.isfinite(vals)) or np.any(vals <= 0):
        raise InputError(f"frequency list {text!r} must hold frequencies > 0")
    return vals
