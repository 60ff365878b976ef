"""Checks of a multi-input FRF matrix: reciprocity and driving-point phase.

* **Reciprocity** (Maxwell-Betti): for a linear, passive structure ``H_ab = H_ba`` --
  the response at point ``a`` to a force at ``b`` equals the response at ``b`` to the
  same force at ``a``, in the same directions.  Where exciter ``i`` also carries a
  sensor ``s_i`` (its driving point), ``H[s_i, j]`` and ``H[s_j, i]`` are compared per
  mode band ``f_r (1 +- k zeta_r)``:

      ``d = ||H[s_i, j] - H[s_j, i]|| / ||(H[s_i, j] + H[s_j, i]) / 2||``

  over the band's lines.  A sensor or load cell with a wrong sensitivity, a swapped
  channel or a nonlinear structure shows as ``d`` above the noise; the issue's limit is
  2 % (:data:`RECIPROCITY_LIMIT`), and ``d`` is also compared with what the FRFs' own
  sigma explains (``expected``: the same norm of the two sigmas).
* **Driving-point phase**: the accelerance at an exciter's own point is ``-w^2`` times a
  receptance whose imaginary part is never positive (the force does net positive work
  on a passive structure), so its phase stays in ``[0, 180]`` degrees, and is 90 degrees
  at a lightly damped mode.  Reported per exciter: the share of lines (where ``|H|`` is
  at least 3 sigma) whose phase is within ``[-tol, 180 + tol]``, the worst excursion and
  the phase at each mode.  A flipped sensor or load cell puts the phase in
  ``[-180, 0]``.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from hydromodal.errors import InputError

#: the issue's reciprocity limit (relative difference per mode band)
RECIPROCITY_LIMIT = 0.02


@dataclass
class ReciprocityCheck:
    """``H[s_a, b]`` against ``H[s_b, a]`` in one mode band."""

    ref_a: int
    ref_b: int
    frequency_hz: float  #: the band's mode
    relative_difference: float
    expected: float  #: the relative difference the FRFs' sigma explain (nan: not given)

    @property
    def ok(self) -> bool:
        return self.relative_difference <= max(RECIPROCITY_LIMIT, 3 * np.nan_to_num(
            self.expected))

    def to_json(self) -> dict:
        return {"ref_a": self.ref_a, "ref_b": self.ref_b, "frequency_hz": self.frequency_hz,
                "relative_difference": self.relative_difference,
                "expected": None if np.isnan(self.expected) else self.expected,
                "ok": self.ok}


def _band(f: np.ndarray, fr: float, zeta: float, half_widths: float) -> np.ndarray:
    sel = np.abs(f - fr) <= half_widths * zeta * fr
    if not sel.any():
        sel = np.abs(f - fr) == np.min(np.abs(f - fr))
    return sel


def reciprocity(freqs_hz: np.ndarray, h: np.ndarray, driving_sensors: Sequence[int | None],
                modes: Sequence[tuple[float, float]], sigma: np.ndarray | None = None,
                half_widths: float = 2.0) -> list[ReciprocityCheck]:
    """Reciprocity of every pair of exciters that both carry a sensor, per mode band.

    Parameters
    ----------
    freqs_hz : (F,) lines [Hz].
    h : (S, N, F) complex FRF matrix.
    driving_sensors : (N,) the sensor index at each exciter's point and direction, or
        None where the exciter has none.
    modes : ``(frequency_hz, damping_ratio)`` of the modes (identified or expected).
    sigma : (S, N, F) std of ``h`` (optional).
    half_widths : the band is ``f_r (1 +- half_widths zeta_r)``.
    """
    f, h = _checked("reciprocity", freqs_hz, h, driving_sensors)
    out = []
    refs = [i for i, s in enumerate(driving_sensors) if s is not None]
    for ia, a in enumerate(refs):
        for b in refs[ia + 1:]:
            sa, sb = driving_sensors[a], driving_sensors[b]
            hab, hba = h[sa, b], h[sb, a]
            for fr, z in modes:
                sel = _band(f, fr, z, half_widths)
                mean = 0.5 * np.linalg.norm(hab[sel] + hba[sel])
                d = float(np.linalg.norm(hab[sel] - hba[sel]) / max(mean, 1e-300))
                exp = np.nan
                if sigma is not None:
                    s2 = sigma[sa, b, sel] ** 2 + sigma[sb, a, sel] ** 2
                    exp = float(np.sqrt(np.sum(s2)) / max(mean, 1e-300))
                out.append(ReciprocityCheck(a, b, float(fr), d, exp))
    return out


def _checked(what: str, freqs_hz, h, driving_sensors) -> tuple[np.ndarray, np.ndarray]:
    """``(f, h)`` as arrays, with one driving sensor (or None) per exciter of ``h``."""
    h = np.asarray(h, complex)
    if len(driving_sensors) != h.shape[1]:
        raise InputError(f"{what}: {len(driving_sensors)} driving sensors for "
                         f"{h.shape[1]} exciters")
    return np.asarray(freqs_hz, float), h


@dataclass
class DrivingPointCheck:
    """The phase of one exciter's driving-point accelerance."""

    ref: int
    share_in_range: float  #: lines with phase in [-tol, 180 + tol] (of those above 3 sigma)
    worst_deg: float  #: the largest excursion outside [0, 180] [deg] (0: none)
    phase_at_modes_deg: list[float]  #: phase at the line nearest each mode [deg]

    @property
    def ok(self) -> bool:
        return self.share_in_range >= 0.95

    def to_json(self) -> dict:
        return {"ref": self.ref, "share_in_range": self.share_in_range,
                "worst_deg": self.worst_deg, "phase_at_modes_deg": self.phase_at_modes_deg,
                "ok": self.ok}


def driving_point_phase(freqs_hz: np.ndarray, h: np.ndarray,
                        driving_sensors: Sequence[int | None],
                        modes: Sequence[tuple[float, float]] = (),
                        sigma: np.ndarray | None = None, tol_deg: float = 10.0
                        ) -> list[DrivingPointCheck]:
    """Driving-point phase of every exciter that carries a sensor.

    Parameters as :func:`reciprocity`; ``tol_deg`` the phase tolerance for noise.
    """
    f, h = _checked("driving_point_phase", freqs_hz, h, driving_sensors)
    out = []
    for i, s in enumerate(driving_sensors):
        if s is None:
            continue
        hd = h[s, i]
        use = np.abs(hd) >= 3 * sigma[s, i] if sigma is not None else np.ones(f.size, bool)
        # in [-90, 270): a driving-point accelerance runs from about 180 deg (below the
        # first mode) to 0, and np.angle's (-180, 180] would wrap a line just past 180
        ph = np.mod(np.degrees(np.angle(hd[use])) + 90.0, 360.0) - 90.0
        outside = np.maximum(-ph, ph - 180.0)  # > 0 outside [0, 180]
        share = float(np.mean(outside <= tol_deg)) if ph.size else 0.0
        worst = float(max(0.0, np.max(outside))) if ph.size else 0.0
        at = [float(np.degrees(np.angle(hd[np.argmin(np.abs(f - fr))]))) for fr, _ in modes]
        out.append(DrivingPointCheck(i, share, worst, at))
    return out
