"""Least-squares frequency-domain fit of a pole-residue accelerance model.

Model, per channel ``s`` (accelerance, one reference)::

    H_s(w) = sum_r (jw)^2 [A_sr / (jw - l_r) + conj(A_sr) / (jw - conj(l_r))]
             + L_s - U_s (w / w_ref)^2

with poles ``l_r = -a_r + j b_r`` common to all channels, complex residues ``A_sr``
(receptance residues), a real lower residual ``L_s`` (mass line of the modes below the
band) and a real upper residual ``U_s`` (stiffness line of the modes above it).

Two solvers, both hand-written (no library fits a common-pole model on a non-uniform grid
with per-point noise weights):

* :func:`solve_linear` -- LSFD: the residues and residual terms for fixed poles, every
  channel weighted by ``1 / sigma`` point by point (batched QR over channels);
* :func:`refine_poles` -- variable projection: all poles together by nonlinear least
  squares (``scipy.optimize.least_squares``), the linear part eliminated, Kaufman's
  Jacobian computed analytically, so close modes are fitted jointly.

Noise convention: ``sigma`` is the standard deviation of the *complex* value,
``E|n|^2 = sigma^2`` (real and imaginary parts each ``sigma / sqrt(2)``), so for a model
that explains the data ``|H - H_fit|^2 / sigma^2`` has mean 1 at every point.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import optimize

#: real parameters per mode and channel (Re, Im of the residue)
PER_MODE = 2
#: real residual-term parameters per channel (lower, upper)
N_RESIDUAL = 2


def mode_columns(w: np.ndarray, poles: np.ndarray) -> np.ndarray:
    """``(F, 2R)`` complex columns: for each pole the Re- and Im-residue columns."""
    jw = 1j * w[:, None]
    g = jw**2 / (jw - poles[None, :])
    gt = jw**2 / (jw - np.conj(poles)[None, :])
    cols = np.empty((w.size, 2 * poles.size), complex)
    cols[:, 0::2] = g + gt
    cols[:, 1::2] = 1j * (g - gt)
    return cols


def design(w: np.ndarray, poles: np.ndarray, w_ref: float) -> np.ndarray:
    """``(F, 2R + 2)`` complex design matrix: mode columns, lower and upper residual."""
    res = np.column_stack([np.ones_like(w), -((w / w_ref) ** 2)]).astype(complex)
    return np.hstack([mode_columns(w, poles), res])


def _stack(cplx: np.ndarray, weight: np.ndarray, shared: bool = False) -> np.ndarray:
    """Real stacking ``[Re; Im]`` along the frequency axis with weights ``(S, F)``.

    ``cplx`` is ``(S, F)`` or ``(S, F, P)``, or ``(F, P)`` shared by the channels
    (``shared``).
    """
    if shared:
        cplx = np.broadcast_to(cplx, (weight.shape[0], *cplx.shape))
    wt = weight if cplx.ndim == 2 else weight[:, :, None]
    return np.concatenate([cplx.real * wt, cplx.imag * wt], axis=1)


@dataclass
class LinearSolution:
    """Residues and residual terms for fixed poles."""

    coef: np.ndarray  #: (S, 2R + 2) real: Re/Im residue per mode, then L_s, U_s
    resid: np.ndarray  #: (S, 2F) weighted real residual
    q: np.ndarray  #: (S, 2F, P) orthonormal basis of the weighted design (per channel)
    cov_scale: np.ndarray  #: (S, P, P) (A^T A)^-1 of the weighted design

    @property
    def residues(self) -> np.ndarray:
        """``(S, R)`` complex residues."""
        c = self.coef[:, : self.coef.shape[1] - N_RESIDUAL]
        return c[:, 0::2] + 1j * c[:, 1::2]

    @property
    def chi2(self) -> float:
        """``sum |H - H_fit|^2 / sigma^2`` (complex points; mean 1 per point for noise)."""
        return float(np.sum(self.resid**2))


def solve_linear(w: np.ndarray, h: np.ndarray, weight: np.ndarray, poles: np.ndarray,
                 w_ref: float, covariance: bool = False) -> LinearSolution:
    """LSFD: residues and residual terms of every channel for the given poles.

    Parameters
    ----------
    w : (F,) angular frequencies [rad/s], any spacing.
    h : (S, F) complex accelerance.
    weight : (S, F) ``1 / sigma``.
    poles : (R,) complex poles, ``Im > 0``.
    w_ref : scale of the upper residual term [rad/s].
    covariance : also return ``(A^T A)^-1`` per channel.
    """
    phi = design(w, poles, w_ref)
    a = _stack(phi, weight, shared=True)  # (S, 2F, P)
    b = _stack(h, weight)  # (S, 2F)
    norms = np.linalg.norm(a, axis=1)  # (S, P)
    norms[norms == 0] = 1.0
    an = a / norms[:, None, :]
    q, r = np.linalg.qr(an)
    qt = np.swapaxes(q, 1, 2)
    qtb = (qt @ b[:, :, None])[:, :, 0]
    try:
        cn = np.linalg.solve(r, qtb[:, :, None])[:, :, 0]
    except np.linalg.LinAlgError:
        cn = np.stack([np.linalg.lstsq(r[k], qtb[k], rcond=None)[0] for k in range(len(r))])
    coef = cn / norms
    resid = b - (q @ qtb[:, :, None])[:, :, 0]
    cov = np.empty((0,))
    if covariance:
        rinv = np.linalg.pinv(r)
        cov = np.einsum("spq,srq->spr", rinv, rinv) / (norms[:, :, None] * norms[:, None, :])
    return LinearSolution(coef, resid, q, cov)


def synthesise(w: np.ndarray, poles: np.ndarray, coef: np.ndarray, w_ref: float) -> np.ndarray:
    """``(S, F)`` complex model FRFs."""
    phi = design(w, poles, w_ref)
    return coef @ phi.T


def poles_from_x(x: np.ndarray) -> np.ndarray:
    """Parameter vector ``[a_1/2pi, b_1/2pi, ...]`` (Hz) to complex poles [rad/s]."""
    x = np.asarray(x, float).reshape(-1, 2)
    return 2 * np.pi * (-x[:, 0] + 1j * x[:, 1])


def x_from_poles(poles: np.ndarray) -> np.ndarray:
    """Inverse of :func:`poles_from_x`."""
    p = np.asarray(poles) / (2 * np.pi)
    return np.column_stack([-p.real, p.imag]).ravel()


def _jacobian(w: np.ndarray, poles: np.ndarray, sol: LinearSolution,
              weight: np.ndarray) -> np.ndarray:
    """Kaufman's VP Jacobian of the stacked weighted residual w.r.t. ``x`` (Hz units)."""
    s_n, r_n = sol.coef.shape[0], poles.size
    jw = 1j * w[:, None]
    gp = jw**2 / (jw - poles[None, :]) ** 2  # (F, R)
    gtp = jw**2 / (jw - np.conj(poles)[None, :]) ** 2
    res = sol.residues  # (S, R)
    # d m_sr / d a_r and d m_sr / d b_r, (S, F, R) each
    t1 = res[:, None, :] * gp[None]
    t2 = np.conj(res)[:, None, :] * gtp[None]
    dm_da = -(t1 + t2)
    dm_db = 1j * (t1 - t2)
    d = np.empty((s_n, w.size, 2 * r_n), complex)
    d[:, :, 0::2] = dm_da
    d[:, :, 1::2] = dm_db
    ds = _stack(d, weight)  # (S, 2F, 2R)
    proj = ds - sol.q @ (np.swapaxes(sol.q, 1, 2) @ ds)
    return -2 * np.pi * proj.reshape(s_n * 2 * w.size, 2 * r_n)


@dataclass
class PoleFit:
    """Result of the joint pole refinement."""

    poles: np.ndarray  #: (R,) complex [rad/s]
    linear: LinearSolution
    cov_x: np.ndarray  #: (2R, 2R) covariance of ``[a/2pi, b/2pi]`` per mode
    success: bool

    @property
    def chi2(self) -> float:
        return self.linear.chi2


def refine_poles(w: np.ndarray, h: np.ndarray, weight: np.ndarray, poles0: np.ndarray,
                 w_ref: float, f_bounds: tuple[float, float],
                 max_nfev: int = 60) -> PoleFit:
    """Variable projection: every pole at once, residues and residuals eliminated.

    Parameters
    ----------
    poles0 : (R,) starting poles.
    f_bounds : damped natural frequencies are kept in this band [Hz].
    """
    poles0 = np.asarray(poles0, complex)
    if poles0.size == 0:
        lin = solve_linear(w, h, weight, poles0, w_ref)
        return PoleFit(poles0, lin, np.zeros((0, 0)), True)
    x0 = x_from_poles(poles0)
    lo = np.tile([1e-6, f_bounds[0]], poles0.size)
    hi = np.tile([0.5 * f_bounds[1], f_bounds[1]], poles0.size)
    x0 = np.clip(x0, lo * (1 + 1e-9) + 1e-12, hi * (1 - 1e-9))
    scale = np.repeat(np.maximum(x0[0::2], 2e-4 * x0[1::2]), 2)
    cache: dict = {}

    def lin(x):
        key = x.tobytes()
        if key not in cache:
            cache.clear()
            cache[key] = solve_linear(w, h, weight, poles_from_x(x), w_ref)
        return cache[key]

    def fun(x):
        return lin(x).resid.ravel()

    def jac(x):
        return _jacobian(w, poles_from_x(x), lin(x), weight)

    sol = optimize.least_squares(fun, x0, jac=jac, bounds=(lo, hi), x_scale=scale,
                                 method="trf", xtol=1e-10, ftol=1e-10, gtol=1e-10,
                                 max_nfev=max_nfev)
    poles = poles_from_x(sol.x)
    linear = solve_linear(w, h, weight, poles, w_ref, covariance=True)
    jm = _jacobian(w, poles, linear, weight)
    n_obs = linear.resid.size
    n_par = sol.x.size + linear.coef.size
    # residual components have variance 1/2 for a correct noise model
    red = max(1.0, linear.chi2 / max(1.0, 0.5 * (n_obs - n_par)))
    try:
        cov = np.linalg.pinv(jm.T @ jm) * 0.5 * red
    except np.linalg.LinAlgError:
        cov = np.full((sol.x.size, sol.x.size), np.nan)
    return PoleFit(poles, linear, cov, bool(sol.success))
