"""Acquisition stage: conditioner clamp, 100 Hz low-pass, volts to metres (§2.3.3, A-V).

Its settings are ``cp.acq`` (:data:`ACQ_PARAMS`) and its memories ``cs.acq``
(:data:`ACQ_STATE`).  :func:`biquad` is the one second-order section of the controller,
also used by the safety's acceleration low-pass: coefficients ``[b0 b1 b2 a1 a2]``
(``a0 = 1``), memories ``[x1 x2 y1 y2]``.
"""

from __future__ import annotations

import numpy as np
from numba import njit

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


def butterworth_sections(order: int, cutoff_hz: float, rate_hz: float) -> np.ndarray:
    """Digital Butterworth low-pass as sections ``[b0, b1, b2, a1, a2]``, each at unity DC
    gain: what ``scipy.signal.butter(order, cutoff_hz, fs=rate_hz, output="sos")`` gives
    (bilinear transform, pre-warped at the cutoff), written out because importing
    ``scipy.signal`` costs every command ~0.4 s of start-up.

    A second-order section of quality factor ``Q_k = 1 / (2 cos((2k + 1 + N mod 2) pi /
    (2 N)))``
    is the bilinear low-pass biquad (``w0 = 2 pi fc / fs``, ``alpha = sin w0 / (2 Q)``):
    ``b = (1 - cos w0) / 2 [1, 2, 1]``, ``a = [1 + alpha, -2 cos w0, 1 - alpha]``; an odd
    order adds the first-order section ``K = tan(w0 / 2)``, ``b = K / (1 + K) [1, 1]``,
    ``a1 = (K - 1) / (K + 1)``.  ``tests/control/test_acquisition.py`` holds them equal
    to scipy's.
    """
    w0 = 2.0 * np.pi * cutoff_hz / rate_hz
    cw, sw = np.cos(w0), np.sin(w0)
    out = []
    for k in range(order // 2):
        q = 1.0 / (2.0 * np.cos((2 * k + 1 + order % 2) * np.pi / (2 * order)))
        alpha = sw / (2.0 * q)
        a0 = 1.0 + alpha
        b0 = (1.0 - cw) / 2.0 / a0
        out.append([b0, 2.0 * b0, b0, -2.0 * cw / a0, (1.0 - alpha) / a0])
    if order % 2:
        kk = np.tan(w0 / 2.0)
        out.append([kk / (1 + kk), kk / (1 + kk), 0.0, (kk - 1) / (kk + 1), 0.0])
    return np.array(out)


def lowpass_coefficients(cutoff_hz: float, rate_hz: float, order: int) -> np.ndarray:
    """Butterworth low-pass of order 1 or 2 as one biquad ``[b0, b1, b2, a1, a2]``.

    A first-order filter is returned with ``b2 = a2 = 0``.
    """
    if order not in (1, 2):
        raise ValueError(f"one biquad holds a filter of order 1 or 2, not {order}")
    return butterworth_sections(order, cutoff_hz, rate_hz)[0]


@njit(cache=True, error_model="numpy")
def volts_to_position(v, acq):
    """Conditioner volts to piston position [m] (inverse of eq. 2.10); ``acq`` is an
    :data:`ACQ_PARAMS` record (``cp.acq``, or the twin's own sensor truth)."""
    return acq.xmin + (v - acq.lv_min) / acq.kw


@njit(cache=True, error_model="numpy")
def position_to_volts(x, acq):
    """Piston position [m] to conditioner volts (eq. 2.10); ``acq`` is an
    :data:`ACQ_PARAMS` record: the controller's ``cp.acq`` and the twin's LVDT truth
    (``rig.rp.acq``) alike."""
    return acq.lv_min + acq.kw * (x - acq.xmin)


@njit(cache=True, error_model="numpy")
def clamp_conditioner(v, acq):
    """Clamp a raw LVDT reading to the conditioner output range (``acq``: ``cp.acq``)."""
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
