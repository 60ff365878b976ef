"""Residual check: where does the fitted model not explain the measured FRFs?

On every channel the squared noise-normalised residual ``q = |H - H_fit|^2 / sigma^2``
(exponentially distributed with mean 1 where the model explains the data) is averaged
over ``window`` adjacent points.  Points where that running mean exceeds ``threshold``
are flagged (for noise alone, 5 points and threshold 5 give a false alarm probability of
about 3e-7 per window); flagged points of all channels closer than ``gap`` points are
joined into regions.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass
class Unexplained:
    """A band where the fit does not explain the data."""

    f_lo_hz: float
    f_hi_hz: float
    f_center_hz: float
    sensors: list[str]
    excess: float  #: RMS noise-normalised residual over the worst window (1 = noise)

    def to_json(self) -> dict:
        return {"f_lo_hz": self.f_lo_hz, "f_hi_hz": self.f_hi_hz,
                "f_center_hz": self.f_center_hz, "sensors": list(self.sensors),
                "excess": self.excess}

    def __getitem__(self, key: str):
        return getattr(self, key)

    def __str__(self) -> str:
        return (f"unexplained response near {self.f_center_hz:.3g} Hz on "
                f"{', '.join(self.sensors)} (x{self.excess:.1f} the noise)")


def running_mean(q: np.ndarray, window: int) -> np.ndarray:
    """Centred running mean along the last axis (shorter windows at the ends)."""
    k = np.ones(window)
    num = np.apply_along_axis(lambda v: np.convolve(v, k, mode="same"), -1, q)
    den = np.convolve(np.ones(q.shape[-1]), k, mode="same")
    return num / den


def unexplained_regions(freqs: np.ndarray, q: np.ndarray, sensor_names: list[str],
                        window: int = 5, threshold: float = 5.0,
                        gap: int = 3) -> list[Unexplained]:
    """Bands of excess residual, worst first.

    Parameters
    ----------
    freqs : (F,) sorted frequencies [Hz].
    q : (S, F) squared noise-normalised residual.
    """
    rm = running_mean(q, min(window, q.shape[-1]))
    flag = rm > threshold
    anyf = np.nonzero(flag.any(axis=0))[0]
    regions = []
    if anyf.size == 0:
        return regions
    groups, start, last = [], anyf[0], anyf[0]
    for i in anyf[1:]:
        if i - last > gap:
            groups.append((start, last))
            start = i
        last = i
    groups.append((start, last))
    for a, b in groups:
        sl = slice(a, b + 1)
        chans = [k for k in range(q.shape[0]) if flag[k, sl].any()]
        tot = q[:, sl].sum(axis=0)
        regions.append(Unexplained(
            float(freqs[a]), float(freqs[b]), float(freqs[a + int(np.argmax(tot))]),
            [sensor_names[k] for k in chans], float(np.sqrt(rm[:, sl].max()))))
    regions.sort(key=lambda r: -r.excess)
    return regions
