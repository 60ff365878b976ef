"""Step-response metrics of §2.3.3 and Fig. 2.8: rise, settling, overshoot, decay, Sr."""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

from hydromodal.errors import InputError
from hydromodal.jsonsafe import json_safe


@dataclass(frozen=True)
class StepMetrics:
    """Metrics of one step response (SI units; percentages of the step size)."""

    amplitude_m: float  #: commanded step size
    final_value_m: float  #: steady-state response (mean of the last 5 % of the record)
    rise_time_s: float  #: 10 % -> 90 % of the final value
    settling_time_s: float  #: last exit from the ±2 % band around the final value
    overshoot_pct: float  #: (first maximum - final) / final
    decay_ratio: float  #: ratio of two consecutive error maxima (nan if fewer than two)
    steady_state_error_pct: float  #: (amplitude - final) / amplitude
    response_speed_m_s: float  #: Sr = 0.8 A / tr (eq. 2.16)

    def to_json(self) -> dict[str, float | None]:
        """Thesis units (mm, mm/s, %) with ``None`` for undefined values."""
        d = asdict(self)
        out = {
            "amplitude_mm": d["amplitude_m"] * 1e3,
            "final_value_mm": d["final_value_m"] * 1e3,
            "rise_time_s": d["rise_time_s"],
            "settling_time_s": d["settling_time_s"],
            "overshoot_pct": d["overshoot_pct"],
            "decay_ratio": d["decay_ratio"],
            "steady_state_error_pct": d["steady_state_error_pct"],
            "response_speed_mm_s": d["response_speed_m_s"] * 1e3,
        }
        return json_safe(out)


def _crossing(t: np.ndarray, y: np.ndarray, level: float) -> float:
    """First time ``y`` reaches ``level`` (linear interpolation), nan if never."""
    idx = np.nonzero(y >= level)[0]
    if idx.size == 0:
        return math.nan
    k = int(idx[0])
    if k == 0:
        return float(t[0])
    y0, y1 = y[k - 1], y[k]
    return float(t[k - 1] + (level - y0) / (y1 - y0) * (t[k] - t[k - 1]))


def step_metrics(
    t: np.ndarray,
    y: np.ndarray,
    amplitude: float,
    start_s: float = 0.0,
    initial: float | None = None,
    band: float = 0.02,
) -> StepMetrics:
    """Measure a step response.

    Parameters
    ----------
    t, y
        Time [s] and response (any unit) samples.
    amplitude
        The commanded step size, same unit as ``y`` (negative steps are mirrored).
    start_s
        Time of the step.
    initial
        Response before the step; by default the value at ``start_s``.
    band
        Settling band as a fraction of the step (2 % by default, §2.3.3).
    """
    t = np.asarray(t, dtype=float)
    y = np.asarray(y, dtype=float)
    if t.shape != y.shape or t.size < 10:
        raise InputError("step_metrics needs matching t and y with at least 10 samples")
    if amplitude == 0 or not math.isfinite(amplitude):
        raise InputError("step amplitude must be finite and non-zero")
    sel = t >= start_s - 1e-12
    t, y = t[sel] - start_s, y[sel]
    y0 = float(y[0]) if initial is None else initial
    sgn = 1.0 if amplitude > 0 else -1.0
    r = sgn * (y - y0)  # normalised response, rising
    a = abs(amplitude)
    tail = max(int(0.05 * r.size), 1)
    final = float(np.mean(r[-tail:]))
    tr = math.nan
    if final > 0:
        tr = _crossing(t, r, 0.9 * final) - _crossing(t, r, 0.1 * final)
    outside = np.nonzero(np.abs(r - final) > band * a)[0]
    if outside.size == 0:
        ts = 0.0
    elif outside[-1] == r.size - 1:
        ts = math.nan
    else:
        ts = float(t[outside[-1] + 1])
    peak = float(np.max(r))
    overshoot = max(peak - final, 0.0) / final * 100.0 if final > 0 else math.nan
    # Decay ratio: consecutive local maxima of the error above the final value.
    dev = r - final
    inner = (dev[1:-1] > dev[:-2]) & (dev[1:-1] >= dev[2:]) & (dev[1:-1] > 1e-6 * a)
    peaks = dev[1:-1][inner]
    decay = float(peaks[1] / peaks[0]) if peaks.size >= 2 else math.nan
    ess = (a - final) / a * 100.0
    sr = 0.8 * a / tr if tr and math.isfinite(tr) and tr > 0 else math.nan
    return StepMetrics(
        amplitude_m=amplitude,
        final_value_m=sgn * final + y0,
        rise_time_s=tr,
        settling_time_s=ts,
        overshoot_pct=overshoot,
        decay_ratio=decay,
        steady_state_error_pct=ess,
        response_speed_m_s=sr,
    )
