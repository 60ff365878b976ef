"""Common-denominator (LSCF-type) SIMO pole estimator on any frequency grid.

The FRFs of all channels are modelled as ``N_s(z) / A(z)`` with ``z = exp(j w dt)``,
real polynomial coefficients and one denominator ``A`` common to every channel
(Guillaume et al., 2003, "A poly-reference implementation of the least-squares complex
frequency-domain estimator").  The linearised equations ``W_s (N_s - H_s A) = 0`` are
condensed to the reduced normal equations of ``A`` alone.  Nothing in this needs a
uniform grid: the basis ``z^k`` is simply evaluated at the measured frequencies (the
uniform-grid FFT/Toeplitz shortcut of sdypy-EMA's ``lscf`` is what restricts it).  The
normal-equation blocks of the highest order contain those of every lower order as leading
sub-blocks, so all orders come from one assembly.  Hand-written: sdypy-EMA assumes a
uniform grid and unit weights.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass
class OrderPoles:
    """Physical-side poles of one model order."""

    order: int
    poles: np.ndarray  #: (m,) complex [rad/s], Im > 0
    shapes: np.ndarray  #: (S, m) complex, numerator at the pole (shape up to a factor)


def lscf(w: np.ndarray, h: np.ndarray, weight: np.ndarray, orders: list[int],
         w_max: float) -> list[OrderPoles]:
    """Poles for every model order.

    Parameters
    ----------
    w : (F,) angular frequencies [rad/s], any spacing, all below ``w_max``.
    h : (S, F) complex FRFs.
    weight : (S, F) weights (``1 / sigma``).
    orders : polynomial orders (even: ``order / 2`` pole pairs at most).
    w_max : the basis' Nyquist frequency [rad/s] (``dt = pi / w_max``).
    """
    dt = np.pi / w_max
    n_max = max(orders)
    z = np.exp(1j * w * dt)
    omega = z[:, None] ** np.arange(n_max + 1)[None, :]  # (F, n+1)
    w2 = weight**2
    wo = omega.conj()
    # R_s = Re(X^H X), S_s = Re(X^H Y), T_s = Re(Y^H Y) with X = W Omega, Y = -W H Omega
    wot = wo.T[None]  # (1, n+1, F)
    rr = ((wot * w2[:, None, :]) @ omega).real
    ss = -((wot * (w2 * h)[:, None, :]) @ omega).real
    tt = ((wot * (w2 * np.abs(h) ** 2)[:, None, :]) @ omega).real
    out = []
    for n in orders:
        k = n + 1
        r, s, t = rr[:, :k, :k], ss[:, :k, :k], tt[:, :k, :k]
        try:
            rinv_s = np.linalg.solve(r, s)
        except np.linalg.LinAlgError:
            rinv_s = np.stack([np.linalg.lstsq(r[i], s[i], rcond=None)[0]
                               for i in range(r.shape[0])])
        m = np.sum(t - np.einsum("skl,skm->slm", s, rinv_s), axis=0)
        try:
            alpha_low = np.linalg.solve(m[:n, :n], -m[:n, n])
        except np.linalg.LinAlgError:
            alpha_low = np.linalg.lstsq(m[:n, :n], -m[:n, n], rcond=None)[0]
        alpha = np.append(alpha_low, 1.0)
        zr = np.roots(alpha[::-1])
        lam = np.log(zr.astype(complex)) / dt
        keep = lam.imag > 0
        lam, zr = lam[keep], zr[keep]
        beta = -(rinv_s @ alpha)  # (S, k)
        num = beta @ (zr[None, :] ** np.arange(k)[:, None])  # (S, m)
        out.append(OrderPoles(n, lam, num))
    return out
