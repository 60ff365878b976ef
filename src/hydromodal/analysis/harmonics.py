"""Harmonic analysis over a whole number of periods (§2.3.4, eq. 2.21-2.22).

The static value and the harmonics ``n f0`` are estimated by least squares on sine and
cosine regressors over the longest whole number of periods in the window.  On a
window of whole periods this equals the DFT at those frequencies; unlike a plain DFT
it stays exact when a period is not a whole number of samples (e.g. 3.5 Hz at 5 kHz).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from hydromodal.errors import InputError


@dataclass(frozen=True)
class Harmonics:
    """Static value, amplitudes and phases of a periodic signal."""

    frequency_hz: float
    static: float  #: H(0)
    amplitudes: np.ndarray  #: H(n f0), n = 1..N (index 0 is the fundamental)
    phases_rad: np.ndarray  #: phase of each harmonic, ``a sin(n w t + phi)``, t from record start
    periods: int  #: whole periods analysed
    samples: int

    @property
    def fundamental(self) -> float:
        """Amplitude of the main harmonic ``H(f0)``."""
        return float(self.amplitudes[0])

    @property
    def thd_pct(self) -> float:
        """Total harmonic distortion ``sqrt(sum H_n^2, n >= 2) / H_1`` in %."""
        return float(np.sqrt(np.sum(self.amplitudes[1:] ** 2)) / self.amplitudes[0] * 100.0)

    def significant(self, threshold: float = 0.02) -> list[dict[str, float]]:
        """Harmonics above ``threshold`` x the fundamental amplitude (2 %, §2.3.4 step 7)."""
        out = []
        ref = self.fundamental
        for n, (a, ph) in enumerate(zip(self.amplitudes, self.phases_rad, strict=True), 1):
            if a > threshold * ref:
                out.append({"order": n, "frequency_hz": n * self.frequency_hz,
                            "amplitude": float(a), "phase_deg": math.degrees(ph)})
        return out


def whole_periods_window(n_samples: int, fs: float, f0: float, last: bool = True) -> slice:
    """Slice of the longest whole number of periods (at least one) at the record's end."""
    per = fs / f0
    k = int(math.floor(n_samples / per + 1e-9))
    if k < 1:
        raise InputError(f"record of {n_samples} samples holds no whole period at {f0:g} Hz")
    m = int(round(k * per))
    m = min(m, n_samples)
    return slice(n_samples - m, n_samples) if last else slice(0, m)


def harmonics(x: np.ndarray, fs: float, f0: float, n_harmonics: int = 10) -> Harmonics:
    """Static value and ``n_harmonics`` harmonics of ``x`` over whole periods at its end."""
    x = np.asarray(x, dtype=float)
    if not (math.isfinite(f0) and f0 > 0):
        raise InputError("fundamental frequency must be > 0 Hz")
    n_harmonics = max(1, min(n_harmonics, int(0.5 * fs / f0) - 1))
    win = whole_periods_window(x.size, fs, f0)
    seg = x[win]
    t = (win.start + np.arange(seg.size)) / fs  # phases refer to the record's start
    cols = [np.ones_like(t)]
    for n in range(1, n_harmonics + 1):
        w = 2 * math.pi * n * f0 * t
        cols += [np.sin(w), np.cos(w)]
    a = np.column_stack(cols)
    # Normal equations: over whole periods the regressors are nearly orthogonal, so this is
    # well conditioned and an order of magnitude faster than an SVD-based lstsq.
    coef = np.linalg.solve(a.T @ a, a.T @ seg)
    s, c = coef[1::2], coef[2::2]
    return Harmonics(
        frequency_hz=f0,
        static=float(coef[0]),
        amplitudes=np.hypot(s, c),
        phases_rad=np.arctan2(c, s),
        periods=int(round(seg.size * f0 / fs)),
        samples=seg.size,
    )


@dataclass(frozen=True)
class HarmonicErrors:
    """Errors of eq. 2.21 and 2.22 between a reference and a response."""

    main_harmonic_error_pct: float
    static_error_pct: float
    thd_pct: float  #: of the response
    phase_lag_deg: float  #: response behind reference at the fundamental
    reference: Harmonics = field(repr=False)
    response: Harmonics = field(repr=False)


def harmonic_errors(ref: np.ndarray, res: np.ndarray, fs: float, f0: float,
                    n_harmonics: int = 10) -> HarmonicErrors:
    """Main-harmonic error (eq. 2.21) and static error (eq. 2.22), in %."""
    hi = harmonics(ref, fs, f0, n_harmonics)
    hr = harmonics(res, fs, f0, n_harmonics)
    h1 = hi.fundamental
    if h1 <= 0:
        raise InputError("reference has no fundamental component")
    lag = math.degrees(hi.phases_rad[0] - hr.phases_rad[0])
    lag = (lag + 180.0) % 360.0 - 180.0
    return HarmonicErrors(
        main_harmonic_error_pct=(h1 - hr.fundamental) / h1 * 100.0,
        static_error_pct=(hi.static - hr.static) / h1 * 100.0,
        thd_pct=hr.thd_pct,
        phase_lag_deg=lag,
        reference=hi,
        response=hr,
    )
