"""Acquisition stage: conditioner clamp, 100 Hz low-pass, volts to metres (§2.3.3, A-V)."""

from __future__ import annotations

import numpy as np
from numba import njit
from scipy import signal

from hydromodal.control.layout import (
    C_FA1,
    C_FA2,
    C_FB0,
    C_FB1,
    C_FB2,
    C_KW,
    C_LV_MAX,
    C_LV_MIN,
    C_XMIN,
    S_FX1,
    S_FX2,
    S_FY1,
    S_FY2,
)


def lowpass_coefficients(cutoff_hz: float, rate_hz: float, order: int) -> np.ndarray:
    """Butterworth low-pass as one biquad ``[b0, b1, b2, a1, a2]`` (scipy.signal.butter).

    A first-order filter is returned with ``b2 = a2 = 0``.
    """
    b, a = signal.butter(order, cutoff_hz, btype="low", fs=rate_hz)
    b = np.pad(b / a[0], (0, 3 - len(b)))
    a = np.pad(a / a[0], (0, 3 - len(a)))
    return np.array([b[0], b[1], b[2], a[1], a[2]])


@njit(cache=True, error_model="numpy")
def volts_to_position(v, cp):
    """Conditioner volts to piston position [m] (inverse of eq. 2.10)."""
    return cp[C_XMIN] + (v - cp[C_LV_MIN]) / cp[C_KW]


@njit(cache=True, error_model="numpy")
def position_to_volts(x, cp):
    """Piston position [m] to conditioner volts (eq. 2.10)."""
    return cp[C_LV_MIN] + cp[C_KW] * (x - cp[C_XMIN])


@njit(cache=True, error_model="numpy")
def clamp_conditioner(v, cp):
    """Clamp a raw LVDT reading to the conditioner output range."""
    if v > cp[C_LV_MAX]:
        return cp[C_LV_MAX]
    if v < cp[C_LV_MIN]:
        return cp[C_LV_MIN]
    return v


@njit(cache=True, error_model="numpy")
def lowpass(v, cs, cp, first):
    """One step of the biquad low-pass (direct form I); starts at rest on ``v``."""
    if first:
        cs[S_FX1] = v
        cs[S_FX2] = v
        cs[S_FY1] = v
        cs[S_FY2] = v
    y = (
        cp[C_FB0] * v
        + cp[C_FB1] * cs[S_FX1]
        + cp[C_FB2] * cs[S_FX2]
        - cp[C_FA1] * cs[S_FY1]
        - cp[C_FA2] * cs[S_FY2]
    )
    cs[S_FX2] = cs[S_FX1]
    cs[S_FX1] = v
    cs[S_FY2] = cs[S_FY1]
    cs[S_FY1] = y
    return y
