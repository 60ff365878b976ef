"""Force appropriation: the multi-exciter force ratios that make one mode respond alone.

Phase-resonance testing (normal-mode tuning, as in ground vibration testing) excites a
normal mode alone by a set of in-phase / antiphase forces at its undamped natural
frequency: every sensor then responds in quadrature with the forces.  With the FRF
matrix ``H(w)`` ``(S, N)`` (receptance or accelerance) and real force ratios ``F``, the
in-phase share of the response,

    ``lambda(F) = ||Re(H F)||^2 / ||H F||^2 = F^T A F / F^T B F``,
    ``A = Re(H)^T Re(H)``,  ``B = Re(H)^T Re(H) + Im(H)^T Im(H)``,

is a Rayleigh quotient; its minimum over ``F`` is the smallest eigenvalue of the
generalised symmetric eigenproblem ``A F = lambda B F`` (Asher's method in its real-MIF
form: the multivariate mode indicator function of Williams, Crowley & Vold 1985; Asher
1958 sought the frequencies where ``det Re(H) = 0``).  The appropriated force is its
eigenvector and the mode indicator it reaches ``MIF = 1 - lambda_min``
(:func:`hydromodal.analysis.modal.mif.mif`).  Per mode, the frequency is tuned too: the
line near the identified frequency where ``lambda_min`` is least (for a normal mode, its
undamped natural frequency).

The MIF alone cannot tell the members of a repeated pair apart (any combination of two
modes at one frequency responds in quadrature too).  With an identified modal model the
force of mode ``r`` also keeps the *other* modes quiet: with ``H_r`` the model's
contribution of mode ``r`` and ``H_o = H - H_r``,

    ``J(F) = (||Re(H F)||^2 + ||H_o F||^2) / ||H F||^2``

is again a Rayleigh quotient (``A = Re(H)^T Re(H) + Re(H_o^H H_o)``, ``B = Re(H^H H)``);
its minimising force is the appropriated one, and the *purity* ``1 - ||H_o F||^2 /
||H F||^2`` (the share of the response that is mode ``r``) is reported with the MIF
(:func:`appropriate_modes`).

Real ratios only: the phase-resonance criterion (90 degrees from *the* force) assumes
forces in phase or in antiphase; complex ratios would only help for non-proportionally
damped (complex) modes, which a dwell cannot isolate by that criterion anyway
(docs/model-notes.md §42).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
import scipy.linalg

from hydromodal.errors import InputError

if TYPE_CHECKING:
    from hydromodal.analysis.modal.polyref import PolyFit


@dataclass
class Appropriation:
    """The appropriated force of one mode."""

    frequency_hz: float  #: the line tuned to [Hz]
    force: np.ndarray  #: (N,) real force ratios, unit norm, largest entry positive
    mif: float  #: 1 - ||Re(H F)||^2 / ||H F||^2 at that line (1: a normal mode alone)
    #: share of the response that is the target mode (nan without a modal model)
    purity: float = float("nan")

    def to_json(self) -> dict:
        return {"frequency_hz": self.frequency_hz,
                "force_ratios": [float(v) for v in self.force], "mif": self.mif,
                "purity": None if np.isnan(self.purity) else self.purity}


def real_force(h_line: np.ndarray) -> tuple[np.ndarray, float]:
    """Real force ratios minimising the in-phase response at one line, and the MIF.

    Parameters
    ----------
    h_line : (S, N) complex FRF matrix at the line (``S >= N``).

    Returns
    -------
    force : (N,) unit norm, largest entry positive.
    mif : ``1 - lambda_min`` of ``Re(H)^T Re(H) F = lambda (Re^T Re + Im^T Im) F``.
    """
    h = np.asarray(h_line, complex)
    if h.ndim != 2 or h.shape[0] < h.shape[1]:
        raise InputError(f"real_force: H {h.shape} must be (S, N) with S >= N sensors")
    a = h.real.T @ h.real
    b = a + h.imag.T @ h.imag
    if not np.trace(b) > 0:
        raise InputError("real_force: the FRF matrix is zero at this line")
    f, lam = _rayleigh_min(a, b)
    return f, float(1.0 - np.clip(lam, 0.0, 1.0))


def appropriate(freqs_hz: np.ndarray, h: np.ndarray, f_lo_hz: float | None = None,
                f_hi_hz: float | None = None) -> Appropriation:
    """The best line in ``[f_lo_hz, f_hi_hz]`` and its appropriated real force.

    Parameters
    ----------
    freqs_hz : (F,) lines [Hz].
    h : (S, N, F) complex FRF matrix (measured, or synthesised from an identification).
    f_lo_hz, f_hi_hz : the search band (default: every line).
    """
    f = np.asarray(freqs_hz, float)
    h = np.asarray(h, complex)
    sel = np.ones(f.size, bool)
    if f_lo_hz is not None:
        sel &= f >= f_lo_hz
    if f_hi_hz is not None:
        sel &= f <= f_hi_hz
    if not sel.any():
        raise InputError(f"appropriate: no line in [{f_lo_hz}, {f_hi_hz}] Hz")
    best = None
    for k in np.nonzero(sel)[0]:
        force, m = real_force(h[:, :, k])
        if best is None or m > best.mif:
            best = Appropriation(float(f[k]), force, m)
    return best


def _rayleigh_min(a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, float]:
    scale = np.trace(b) / b.shape[0]
    lam, vec = scipy.linalg.eigh(a / scale, b / scale + 1e-14 * np.eye(b.shape[0]))
    f = vec[:, 0] / np.linalg.norm(vec[:, 0])
    return (-f if f[np.argmax(np.abs(f))] < 0 else f), float(lam[0])


def pure_force(h_line: np.ndarray, h_other: np.ndarray) -> tuple[np.ndarray, float, float]:
    """Real force ratios that make the target mode respond alone and in quadrature.

    Minimises ``(||Re(H F)||^2 + ||H_o F||^2) / ||H F||^2``.

    Parameters
    ----------
    h_line : (S, N) complex FRF matrix at the line.
    h_other : (S, N) the part of it that is not the target mode.

    Returns
    -------
    force : (N,) unit norm, largest entry positive.
    mif : ``1 - ||Re(H F)||^2 / ||H F||^2``.
    purity : ``1 - ||H_o F||^2 / ||H F||^2``.
    """
    h, ho = np.asarray(h_line, complex), np.asarray(h_other, complex)
    a = h.real.T @ h.real + np.real(ho.conj().T @ ho)
    b = np.real(h.conj().T @ h)
    f, _ = _rayleigh_min(a, b)
    y, yo = h @ f, ho @ f
    tot = float(np.sum(np.abs(y) ** 2))
    return f, 1.0 - float(np.sum(y.real**2)) / tot, 1.0 - float(np.sum(np.abs(yo) ** 2)) / tot


def appropriate_modes(fit: PolyFit, half_widths: float = 2.0, points: int = 201
                      ) -> list[Appropriation]:
    """The appropriated force of every mode of a poly-reference fit.

    The fit's model (:class:`hydromodal.analysis.modal.polyref.PolyFit`) is evaluated on
    ``points`` lines over ``f_r (1 +- half_widths zeta_r)``; at each line the force of
    :func:`pure_force` (the other modes kept quiet), and the line where the sum of the
    in-phase and the other modes' share is least is taken.
    """
    out = []
    for k, m in enumerate(fit.modes):
        u = np.linspace(-half_widths, half_widths, points)
        f = m.frequency_hz * (1 + m.damping_ratio * u)
        h = fit.synthesise(f)
        ho = h - fit.mode_contribution(f, k)
        best, cost = None, np.inf
        for j in range(f.size):
            force, mi, pu = pure_force(h[:, :, j], ho[:, :, j])
            if (1 - mi) + (1 - pu) < cost:
                cost = (1 - mi) + (1 - pu)
                best = Appropriation(float(f[j]), force, mi, pu)
        out.append(best)
    return out
