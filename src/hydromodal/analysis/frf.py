"""Frequency response function estimates (ch. 4, Figs. 4.12, 4.13).

* :func:`sine_frf` — the thesis's procedure: several records of a sine test at one
  frequency; in each record input and output are projected on the test frequency over
  whole periods, and H1 = Σ X* Y / Σ |X|² with the ordinary coherence
  |Σ X* Y|² / (Σ|X|² Σ|Y|²) across records.
* :func:`broadband_frf` — Welch H1, H2 and coherence (scipy.signal.csd/welch) for random
  or multisine records.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy import signal

from hydromodal.analysis.harmonics import whole_periods_window
from hydromodal.errors import InputError


@dataclass(frozen=True)
class FrfPoint:
    """One frequency of a sine-record FRF."""

    frequency_hz: float
    h: complex  #: H1 estimate (output / input)
    coherence: float
    records: int

    @property
    def magnitude_db(self) -> float:
        """20 log10 |H|."""
        return 20.0 * math.log10(abs(self.h))

    @property
    def phase_deg(self) -> float:
        """Phase of H in degrees (-180, 180]."""
        return math.degrees(np.angle(self.h))


def fourier_coefficient(x: np.ndarray, fs: float, f0: float) -> complex:
    """Complex amplitude of ``x`` at ``f0`` over the whole periods at its end (``a e^{jφ}``
    for ``a cos(ωt + φ)`` with t from the record's start)."""
    win = whole_periods_window(x.size, fs, f0)
    seg = np.asarray(x[win], dtype=float)
    t = (win.start + np.arange(seg.size)) / fs
    w = 2 * math.pi * f0 * t
    a = np.column_stack([np.ones_like(t), np.cos(w), np.sin(w)])
    c = np.linalg.solve(a.T @ a, a.T @ seg)
    return complex(c[1], -c[2])


def sine_frf(records: list[tuple[np.ndarray, np.ndarray]], fs: float, f0: float) -> FrfPoint:
    """H1 and coherence at ``f0`` from ``[(input, output), ...]`` records."""
    if not records:
        raise InputError("sine_frf needs at least one record")
    xs = np.array([fourier_coefficient(x, fs, f0) for x, _ in records])
    ys = np.array([fourier_coefficient(y, fs, f0) for _, y in records])
    sxy = np.sum(np.conj(xs) * ys)
    sxx = np.sum(np.abs(xs) ** 2)
    syy = np.sum(np.abs(ys) ** 2)
    if sxx == 0:
        raise InputError(f"no input at {f0:g} Hz")
    coh = float(abs(sxy) ** 2 / (sxx * syy)) if syy > 0 else 0.0
    return FrfPoint(f0, complex(sxy / sxx), coh, len(records))


@dataclass(frozen=True)
class BroadbandFrf:
    """Welch estimates on a uniform frequency grid."""

    frequency_hz: np.ndarray
    h1: np.ndarray
    h2: np.ndarray
    coherence: np.ndarray


def broadband_frf(x: np.ndarray, y: np.ndarray, fs: float, nperseg: int,
                  window: str = "hann") -> BroadbandFrf:
    """H1 = Sxy/Sxx, H2 = Syy/Syx and coherence with Welch averaging."""
    f, sxy = signal.csd(x, y, fs=fs, nperseg=nperseg, window=window)
    _, sxx = signal.welch(x, fs=fs, nperseg=nperseg, window=window)
    _, syy = signal.welch(y, fs=fs, nperseg=nperseg, window=window)
    with np.errstate(divide="ignore", invalid="ignore"):
        h1 = sxy / sxx
        h2 = syy / np.conj(sxy)
        coh = np.abs(sxy) ** 2 / (sxx * syy)
    return BroadbandFrf(f, h1, h2, np.real(coh))
