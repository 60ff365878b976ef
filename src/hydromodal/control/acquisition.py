"""Acquisition stage: conditioner clamp, 100 Hz low-pass, volts to metres (§2.3.3, A-V).

Its settings are ``cp.acq`` (:data:`ACQ_PARAMS`) and its memories ``cs.acq``
(:data:`ACQ_STATE`).  :func:`biquad` is the one second-order section of the controller,
also used by the safety's acceleration low-pass: coefficients ``[b0 b1 b2 a1 a2]``
(``a0 = 1``), memories ``[x1 x2 y1 y2]``.
"""

from __future__ import annotations

import numpy as np
from numba import njit
from scipy import signal

#: a biquad's coefficients ``[b0 b1 b2 a1 a2]`` and memories ``[x1 x2 y1 y2]``
BIQUAD_COEFFS = 5
BIQUAD_MEMORY = 4

ACQ_PARAMS = np.dtype([
    ("kw", np.float64),  # transducer sensitivity [V/m], eq. 2.10
    ("xmin", np.float64),  # stroke_min [m]
    ("xmax", np.float64),  # stroke_max [m]
    ("lv_min", np.float64),  # conditioner output range [V]
    ("lv_max", np.float64),
    ("lowpass", np.float64, BIQUAD_COEFFS),  # low-pass of the feedback (one biquad)
], align=True)

ACQ_STATE = np.dtype([
    ("lowpass", np.float64, BIQUAD_MEMORY),  # its memories [V]
], align=True)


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
    acq = cp.acq
    return acq.xmin + (v - acq.lv_min) / acq.kw


@njit(cache=True, error_model="numpy")
def position_to_volts(x, cp):
    """Piston position [m] to conditioner volts (eq. 2.10)."""
    acq = cp.acq
    return acq.lv_min + acq.kw * (x - acq.xmin)


@njit(cache=True, error_model="numpy")
def clamp_conditioner(v, cp):
    """Clamp a raw LVDT reading to the conditioner output range."""
    acq = cp.acq
    if v > acq.lv_max:
        return acq.lv_max
    if v < acq.lv_min:
        return acq.lv_min
    return v


@njit(cache=True, inline="always", error_model="numpy")
def biquad(c, m, x):
    """One step of a biquad (direct form I): coefficients ``c``, memories ``m``."""
    y = c[0] * x + c[1] * m[0] + c[2] * m[1] - c[3] * m[2] - c[4] * m[3]
    m[1] = m[0]
    m[0] = x
    m[3] = m[2]
    m[2] = y
    return y


@njit(cache=True, error_model="numpy")
def lowpass(v, cs, cp, first):
    """One step of the feedback low-pass; starts at rest on ``v``."""
    m = cs.acq.lowpass
    if first:
        m[:] = v
    return biquad(cp.acq.lowpass, m, v)
