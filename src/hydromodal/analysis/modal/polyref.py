"""Poly-reference modal identification: pLSCF poles and participation, poly-reference LSFD.

The ``S x N`` accelerance matrix of ``N`` references (exciters) and ``S`` sensors is
identified in three steps (docs/model-notes.md §42):

1. **pLSCF** (poly-reference least-squares complex frequency domain estimator; Guillaume,
   Verboven, Vanlanduit, Van der Auweraer & Peeters 2003; Peeters, Van der Auweraer,
   Guillaume & Leuridan 2004, "The PolyMAX frequency-domain method").  Per output ``o``
   the row ``H_o(w)`` ``(1 x N)`` is a right matrix-fraction model

       ``H_o(w) = N_o(z) D(z)^-1``,  ``D(z) = sum_k alpha_k z^k``,  ``N_o(z) = sum_k
       beta_ok z^k``,  ``z = exp(j w dt)``,

   with real ``N x N`` matrices ``alpha_k`` common to all outputs and real ``1 x N``
   ``beta_ok``.  The linearised weighted equations ``W_o (N_o - H_o D) = 0`` are reduced
   to the normal equations of ``alpha`` alone, ``M = sum_o (T_o - S_o^T R_o^-1 S_o)``,
   solved with the constraint ``alpha_n = I`` (PolyMAX's least-squares solution).  As the
   one-reference :func:`~hydromodal.analysis.modal.lscf.lscf` it works on any grid, and
   all orders come from one assembly (leading sub-blocks).  The poles are the
   eigenvalues of the block companion matrix of ``D(z)^T``; its eigenvectors' first
   block are the *participation factors* ``L_r`` (left null vectors of ``D(z_r)``), the
   last block of its left eigenvectors the right null vectors ``v_r``, and ``N_o(z_r)
   v_r`` the shape ``psi_r``: the pole's residue matrix is ``psi_r L_r^T`` (rank one).
   A pole of ``D`` may have multiplicity up to ``N``: two modes at one frequency are two
   eigenvalues with different participation vectors.
2. **Stabilisation** as for one reference (:mod:`.stabilisation`), the shape compared
   between orders being the vectorised residue matrix ``vec(psi_r L_r^T)`` (shape *and*
   participation) and the lower order's pole matched by shape among those within the
   frequency tolerance (``diagram(by_shape=True)``): a repeated pair is two clusters.
3. **Poly-reference LSFD** with the poles and participation factors: per output the
   model

       ``H_oi(w) = sum_r (jw)^2 [psi_or L_ri / (jw - l_r) + conj(psi_or L_ri) /
       (jw - conj(l_r))] + LR_oi - UR_oi (w / w_ref)^2``

   is linear in the shapes ``psi_or`` and the residual terms (lower and upper, per output
   and reference, as :mod:`.lsfd`); then the poles and the participation factors are
   refined together by variable projection (shapes and residual terms eliminated,
   ``scipy.optimize.least_squares``), and modes whose removal does not raise chi^2 by
   the BIC penalty ``(2 + 2 (N - 1) + 2 S) ln(2 F S N) / 2`` are dropped one at a time.

Weights: the pLSCF takes one weight per output and line (``1 / rms_i sigma_oi``), the
LSFD ``1 / sigma_oi`` per point.  Noise convention of :mod:`.lsfd`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import scipy.linalg
from scipy import optimize
from threadpoolctl import threadpool_limits

from hydromodal.analysis.modal import lsfd
from hydromodal.analysis.modal.lscf import OrderPoles
from hydromodal.analysis.modal.shapes import real_shape
from hydromodal.analysis.modal.stabilisation import StabilityCriteria, diagram, select
from hydromodal.errors import InputError

DEFAULT_ORDERS = tuple(range(2, 41, 2))
#: the stabilisation tolerances of the poly-reference: as for one reference, but a MAC of
#: 0.8 between orders (the residue vector ``vec(psi L^T)`` of one member of a close pair
#: scatters more between orders than a one-reference shape: 0.95 lost the 5.192 Hz
#: member of symmetric seed 3 at a 1 % error, docs/model-notes.md §42)
POLY_CRITERIA = StabilityCriteria(mac_min=0.8)


@dataclass
class PolyOrderPoles(OrderPoles):
    """Poles of one pLSCF order, with their participation factors and shapes."""

    participation: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)))  #: (N, m)
    psi: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)))  #: (S, m)


def plscf(w: np.ndarray, h: np.ndarray, weight: np.ndarray, orders: list[int],
          w_max: float) -> list[PolyOrderPoles]:
    """Poles, participation factors and shapes for every model order (pLSCF).

    Parameters
    ----------
    w : (F,) angular frequencies [rad/s], any spacing, below ``w_max``.
    h : (S, N, F) complex FRF matrix (outputs, references, lines).
    weight : (S, F) weight per output and line (``1 / sigma``).
    orders : matrix-polynomial orders ``n`` (``n N`` poles, half of them pairs).
    w_max : the basis' Nyquist frequency [rad/s] (``dt = pi / w_max``).

    Returns
    -------
    list of PolyOrderPoles, ``shapes`` holding ``vec(psi_r L_r^T)`` ``(S N, m)``.
    """
    h = np.asarray(h, complex)
    s_n, n_in, _ = h.shape
    dt = np.pi / w_max
    kmax = max(orders) + 1
    z = np.exp(1j * w * dt)
    om = z[:, None] ** np.arange(kmax)[None, :]  # (F, K)
    wot = om.conj().T[None]  # (1, K, F)
    w2 = weight**2
    rr = ((wot * w2[:, None, :]) @ om).real  # (S, K, K)
    # S_o[k, (l, j)] = -Re sum_f w2 conj(z^k) z^l H_oj
    ss = np.stack([-((wot * (w2 * h[:, j])[:, None, :]) @ om).real for j in range(n_in)],
                  axis=-1).reshape(s_n, kmax, kmax * n_in)
    tt = np.zeros((s_n, kmax, n_in, kmax, n_in))
    for i in range(n_in):
        for j in range(n_in):
            p = w2 * np.conj(h[:, i]) * h[:, j]
            tt[:, :, i, :, j] = ((wot * p[:, None, :]) @ om).real
    tt = tt.reshape(s_n, kmax * n_in, kmax * n_in)
    out = []
    for n in orders:
        k, kn = n + 1, (n + 1) * n_in
        r, sx, t = rr[:, :k, :k], ss[:, :k, :kn], tt[:, :kn, :kn]
        try:
            rinv_s = np.linalg.solve(r, sx)
        except np.linalg.LinAlgError:
            rinv_s = np.stack([np.linalg.lstsq(r[o], sx[o], rcond=None)[0]
                               for o in range(s_n)])
        m = np.sum(t - np.einsum("okl,okm->olm", sx, rinv_s), axis=0)
        nn = n * n_in
        try:
            a_low = np.linalg.solve(m[:nn, :nn], -m[:nn, nn:])
        except np.linalg.LinAlgError:
            a_low = np.linalg.lstsq(m[:nn, :nn], -m[:nn, nn:], rcond=None)[0]
        alpha = np.vstack([a_low, np.eye(n_in)])  # ((n + 1) N, N), rows (k, i)
        beta = -(rinv_s @ alpha)  # (S, k, N)
        out.append(_order_poles(n, alpha, beta, dt, n_in))
    return out


def _order_poles(n: int, alpha: np.ndarray, beta: np.ndarray, dt: float,
                 n_in: int) -> PolyOrderPoles:
    """Poles, participation and shapes from the matrix polynomials of one order."""
    blocks = alpha.reshape(n + 1, n_in, n_in)  # alpha_k[i, j]
    comp = np.zeros((n * n_in, n * n_in))
    if n > 1:
        comp[:-n_in, n_in:] = np.eye((n - 1) * n_in)
    comp[-n_in:, :] = -np.hstack([blocks[k].T for k in range(n)])
    zr, vl, vr = scipy.linalg.eig(comp, left=True, right=True)
    lam = np.log(zr.astype(complex)) / dt
    keep = (lam.imag > 0) & np.isfinite(lam)
    lam, zr, vl, vr = lam[keep], zr[keep], vl[:, keep], vr[:, keep]
    part = vr[:n_in]  # (N, m): u_r, D(z_r)^T u_r = 0
    v = np.conj(vl[-n_in:])  # (N, m): D(z_r) v_r = 0
    zk = zr[None, :] ** np.arange(n + 1)[:, None]  # (k, m)
    num = np.einsum("skj,km->sjm", beta, zk)  # N_o(z_r) (S, N, m)
    psi = np.einsum("sjm,jm->sm", num, v)
    shapes = (psi[:, None, :] * part[None, :, :]).reshape(-1, lam.size)
    return PolyOrderPoles(n, lam, shapes, part, psi)


# ---- poly-reference LSFD ------------------------------------------------------------------
@dataclass
class PolyLinear:
    """Shapes and residual terms of every output for fixed poles and participation."""

    psi: np.ndarray  #: (S, R) complex shapes (receptance residue ``psi L^T``)
    residual: np.ndarray  #: (S, N, 2) real lower and upper residual per output, reference
    resid: np.ndarray  #: (S, 2 N F) weighted real residual ([Re, Im] per reference)
    chi2: float  #: sum |H - H_fit|^2 / sigma^2
    #: (S, N F, P) complex weighted design and (S, P, P) inverse of its real Gram matrix
    #: (for the variable-projection Jacobian)
    wd: np.ndarray | None = None
    gram_inv: np.ndarray | None = None


def _design(w: np.ndarray, poles: np.ndarray, part: np.ndarray, w_ref: float) -> np.ndarray:
    """``(N, F, 2R + 2N)`` complex design of the poly-reference model (per reference's
    rows): the Re/Im-shape columns of each mode, then lower/upper residual per reference."""
    n_in = part.shape[1]
    g = lsfd.mode_columns(w, poles)  # (F, 2R): G1 = g + gt, G2 = j (g - gt)
    g1, g2 = g[:, 0::2], g[:, 1::2]
    r = poles.size
    d = np.zeros((n_in, w.size, 2 * r + 2 * n_in), complex)
    c, e = part.real.T, part.imag.T  # (N, R)
    d[:, :, 0:2 * r:2] = c[:, None, :] * g1[None] + e[:, None, :] * g2[None]
    d[:, :, 1:2 * r:2] = -e[:, None, :] * g1[None] + c[:, None, :] * g2[None]
    for i in range(n_in):
        d[i, :, 2 * r + 2 * i] = 1.0
        d[i, :, 2 * r + 2 * i + 1] = -((w / w_ref) ** 2)
    return d


def _stack(v: np.ndarray) -> np.ndarray:
    """``(S, N, F, ...)`` complex to ``(S, 2 N F, ...)`` real, ``[Re, Im]`` per reference."""
    out = np.concatenate([v.real, v.imag], axis=2)
    return out.reshape(v.shape[0], -1, *v.shape[3:])


def solve_polyref(w: np.ndarray, h: np.ndarray, weight: np.ndarray, poles: np.ndarray,
                  part: np.ndarray, w_ref: float) -> PolyLinear:
    """Poly-reference LSFD: shapes and residual terms for fixed poles and participation.

    Weighted linear least squares per output, solved by its normal equations with the
    columns scaled to unit norm (``P = 2R + 2N`` unknowns).

    Parameters
    ----------
    w : (F,) [rad/s]; h : (S, N, F) accelerance; weight : (S, N, F) ``1 / sigma``.
    poles : (R,) complex, ``Im > 0``; part : (R, N) complex participation factors.
    w_ref : scale of the upper residual term [rad/s].
    """
    s_n, n_in, nf = h.shape
    d = _design(w, np.asarray(poles, complex), np.asarray(part, complex), w_ref)
    wd = (weight[:, :, :, None] * d[None]).reshape(s_n, n_in * nf, -1)  # (S, NF, P)
    wh = (weight * h).reshape(s_n, n_in * nf)
    wdh = np.conj(np.swapaxes(wd, 1, 2))
    gram = (wdh @ wd).real  # (S, P, P)
    rhs = (wdh @ wh[:, :, None])[:, :, 0].real
    nrm = np.sqrt(np.maximum(np.einsum("spp->sp", gram), 1e-300))
    gs = gram / (nrm[:, :, None] * nrm[:, None, :])
    try:
        gs_inv = np.linalg.inv(gs)
    except np.linalg.LinAlgError:
        gs_inv = np.linalg.pinv(gs)
    gram_inv = gs_inv / (nrm[:, :, None] * nrm[:, None, :])
    coef = (gram_inv @ rhs[:, :, None])[:, :, 0]
    e = wh - (wd @ coef[:, :, None].astype(complex))[:, :, 0]
    resid = _stack(e.reshape(s_n, n_in, nf))
    r = poles.size
    psi = coef[:, 0:2 * r:2] + 1j * coef[:, 1:2 * r:2]
    return PolyLinear(psi, coef[:, 2 * r:].reshape(s_n, n_in, 2), resid,
                      float(np.sum(resid**2)), wd, gram_inv)


def _vp_jacobian(w: np.ndarray, weight: np.ndarray, poles: np.ndarray, part: np.ndarray,
                 free: np.ndarray, lin: PolyLinear) -> np.ndarray:
    """Kaufman's variable-projection Jacobian of the weighted residual with respect to
    ``[a_r / 2pi, b_r / 2pi]`` per pole (``l = 2 pi (-a + j b)``), then the real and then
    the imaginary parts of the free participation entries (``free``, row-major)."""
    s_n, n_in, nf = weight.shape
    jw = 1j * w
    den = jw[None, :] - poles[:, None]
    dent = jw[None, :] - np.conj(poles)[:, None]
    g, gt = jw**2 / den, jw**2 / dent  # (R, F)
    gp, gtp = jw**2 / den**2, jw**2 / dent**2
    psi = lin.psi  # (S, R)
    cols = []
    for r in range(poles.size):
        a = psi[:, r, None] * part[r][None, :]  # (S, N)
        t1 = a[:, :, None] * gp[r][None, None]
        t2 = np.conj(a)[:, :, None] * gtp[r][None, None]
        cols.append(-2 * np.pi * (t1 + t2))  # d m / d (a / 2pi)
        cols.append(2j * np.pi * (t1 - t2))  # d m / d (b / 2pi)
    for imag in (False, True):
        for r, i in zip(*np.nonzero(free), strict=True):
            v = np.zeros((s_n, n_in, nf), complex)
            u1 = psi[:, r, None] * g[r][None]
            u2 = np.conj(psi[:, r])[:, None] * gt[r][None]
            v[:, i] = 1j * (u1 - u2) if imag else u1 + u2
            cols.append(v)
    dm = (np.stack(cols, axis=-1) * weight[..., None]).reshape(s_n, n_in * nf, -1)
    proj = (np.conj(np.swapaxes(lin.wd, 1, 2)) @ dm).real
    dm = dm - lin.wd @ (lin.gram_inv @ proj).astype(complex)
    return -_stack(dm.reshape(s_n, n_in, nf, -1)).reshape(-1, dm.shape[-1])


def synthesise_polyref(w: np.ndarray, poles: np.ndarray, part: np.ndarray, psi: np.ndarray,
                       residual: np.ndarray, w_ref: float) -> np.ndarray:
    """``(S, N, F)`` complex model accelerance of the poly-reference modal model."""
    d = _design(w, np.asarray(poles, complex), np.asarray(part, complex), w_ref)
    r = poles.size
    coef = np.concatenate([np.stack([psi.real, psi.imag], axis=-1).reshape(psi.shape[0], -1),
                           residual.reshape(residual.shape[0], -1)], axis=1)  # (S, P)
    full = np.einsum("ifp,sp->sif", d[:, :, :2 * r], coef[:, :2 * r])
    n_in = part.shape[1]
    for i in range(n_in):
        full[:, i] += np.einsum("fp,sp->sf", d[i, :, 2 * r + 2 * i:2 * r + 2 * i + 2],
                                residual[:, i])
    return full


# ---- the identification -------------------------------------------------------------------
@dataclass
class PolyMode:
    """One mode of the poly-reference identification."""

    frequency_hz: float  #: undamped natural frequency |lambda| / 2 pi
    damping_ratio: float
    shape: np.ndarray  #: (S,) real, unit norm, largest entry positive
    participation: np.ndarray  #: (N,) complex, unit norm, largest entry real positive
    residues: np.ndarray  #: (S, N) complex receptance residues psi L^T [m/N/s]
    mpc: float  #: modal phase collinearity of the residues of the strongest reference
    significance: float  #: chi^2 increase without the mode / BIC penalty
    stable_orders: int  #: orders of the stabilisation cluster (0: none)
    #: one of a repeated root (:func:`repeated_roots`): its shape is one vector of the
    #: principal basis of the root's residues, the pair's subspace is what is determined
    repeated_root: bool = False

    def to_json(self) -> dict:
        return {"frequency_hz": self.frequency_hz, "damping_ratio": self.damping_ratio,
                "shape": [float(v) for v in self.shape],
                "participation_re": [float(v) for v in self.participation.real],
                "participation_im": [float(v) for v in self.participation.imag],
                "mpc": self.mpc, "significance": self.significance,
                "stable_orders": self.stable_orders, "repeated_root": self.repeated_root}


@dataclass
class PolyFit:
    """The poly-reference identification result."""

    modes: list[PolyMode]
    poles: np.ndarray  #: (R,) complex [rad/s], the modes' poles by frequency
    participation: np.ndarray  #: (R, N) complex
    linear: PolyLinear
    w_ref: float
    freqs_hz: np.ndarray  #: the points used (in the band)
    f_lo_hz: float
    f_hi_hz: float
    stabilisation: dict
    log: list[str] = field(default_factory=list)

    def synthesise(self, freqs_hz: np.ndarray) -> np.ndarray:
        """``(S, N, F)`` complex accelerance of the fitted model."""
        w = 2 * np.pi * np.asarray(freqs_hz, float)
        return synthesise_polyref(w, self.poles, self.participation, self.linear.psi,
                                  self.linear.residual, self.w_ref)

    def mode_contribution(self, freqs_hz: np.ndarray, k: int) -> np.ndarray:
        """``(S, N, F)`` complex accelerance of mode ``k`` alone (no residual terms)."""
        w = 2 * np.pi * np.asarray(freqs_hz, float)
        s_n, n_in = self.linear.psi.shape[0], self.participation.shape[1]
        return synthesise_polyref(w, self.poles[k:k + 1], self.participation[k:k + 1],
                                  self.linear.psi[:, k:k + 1], np.zeros((s_n, n_in, 2)),
                                  self.w_ref)

    def to_json(self) -> dict:
        return {"f_lo_hz": self.f_lo_hz, "f_hi_hz": self.f_hi_hz,
                "modes": [m.to_json() for m in self.modes], "chi2": self.linear.chi2,
                "log": list(self.log)}


def _fz(p: complex) -> tuple[float, float]:
    wn = abs(p)
    return wn / (2 * math.pi), -p.real / wn


class _PolyProblem:
    def __init__(self, f, h, sigma, f_lo, f_hi, crit):
        self.f, self.h, self.w = f, h, 2 * math.pi * f
        self.weight = 1.0 / sigma
        self.w_ref = 2 * math.pi * f_hi
        self.f_lo, self.f_hi, self.crit = f_lo, f_hi, crit
        s_n, n_in, nf = h.shape
        self.n_in = n_in
        self.penalty = 0.5 * (2 + 2 * (n_in - 1) + 2 * s_n) * math.log(2 * nf * s_n * n_in)
        self.f_bounds = (0.3 * f_lo, 3.0 * f_hi)

    def solve(self, poles, part) -> PolyLinear:
        return solve_polyref(self.w, self.h, self.weight, np.asarray(poles, complex),
                             np.asarray(part, complex), self.w_ref)

    def refine(self, poles, part, max_nfev: int = 60):
        """Poles and participation together (variable projection, Kaufman's Jacobian:
        :func:`_vp_jacobian`); each mode's largest participation entry is held at 1."""
        poles, part = np.asarray(poles, complex), np.asarray(part, complex)
        r, n_in = part.shape
        if r == 0:
            return poles, part
        piv = np.argmax(np.abs(part), axis=1)
        part = part / part[np.arange(r), piv][:, None]
        free = np.ones((r, n_in), bool)
        free[np.arange(r), piv] = False
        x0p = lsfd.x_from_poles(poles)
        lo = np.tile([1e-6, self.f_bounds[0]], r)
        hi = np.tile([0.5 * self.f_bounds[1], self.f_bounds[1]], r)
        x0p = np.clip(x0p, lo * (1 + 1e-9) + 1e-12, hi * (1 - 1e-9))
        lf = part[free]
        x0 = np.concatenate([x0p, lf.real, lf.imag])
        nl = lf.size
        lo_all = np.concatenate([lo, np.full(2 * nl, -np.inf)])
        hi_all = np.concatenate([hi, np.full(2 * nl, np.inf)])
        scale = np.concatenate([np.repeat(np.maximum(x0p[0::2], 2e-4 * x0p[1::2]), 2),
                                np.full(2 * nl, 0.1)])

        def unpack(x):
            p = lsfd.poles_from_x(x[:2 * r])
            lv = part.copy()
            lv[free] = x[2 * r:2 * r + nl] + 1j * x[2 * r + nl:]
            return p, lv

        cache: dict = {}

        def lin(x):
            key = x.tobytes()
            if key not in cache:
                cache.clear()
                cache[key] = self.solve(*unpack(x))
            return cache[key]

        def fun(x):
            return lin(x).resid.ravel()

        def jac(x):
            p, lv = unpack(x)
            return _vp_jacobian(self.w, self.weight, p, lv, free, lin(x))

        sol = optimize.least_squares(fun, x0, jac=jac, bounds=(lo_all, hi_all),
                                     x_scale=scale, method="trf", xtol=1e-8, ftol=1e-9,
                                     gtol=1e-9, max_nfev=max_nfev)
        return unpack(sol.x)

    def significance(self, poles, part, chi2) -> np.ndarray:
        return np.array([(self.solve(np.delete(poles, k), np.delete(part, k, axis=0)).chi2
                          - chi2) / self.penalty for k in range(poles.size)])

    def split_repeated(self, poles, part, sig, log):
        """A second mode at a mode's pole, where the data need it.

        The stabilisation may see a repeated root as one pole (the residue vectors of an
        equal-pole pair are arbitrary combinations of the two modes, and wander between
        orders).  For each mode a copy of its pole with a participation vector orthogonal
        to its own is tried (linear fit first); it is kept when chi^2 drops by more than
        the BIC penalty and, after the joint refinement, every mode stays significant.
        """
        tried = 0
        k = 0
        while k < poles.size and tried < 2 * max(poles.size, 1):
            lk = part[k]
            u = scipy.linalg.null_space(lk.conj()[None, :])
            if u.shape[1] == 0:
                k += 1
                continue
            chi2 = self.solve(poles, part).chi2
            p_try = np.append(poles, poles[k])
            l_try = np.vstack([part, u[:, 0]])
            if chi2 - self.solve(p_try, l_try).chi2 <= self.penalty:
                k += 1
                continue
            tried += 1
            p_new, l_new = self.refine(p_try, l_try)
            sig_new = self.significance(p_new, l_new, self.solve(p_new, l_new).chi2)
            if np.all(sig_new >= 1.0):
                log.append(f"second mode at {_fz(poles[k])[0]:.4g} Hz (a repeated root: "
                           "chi^2 needs it)")
                poles, part, sig = p_new, l_new, sig_new
            k += 1
        return poles, part, sig

    def prune(self, poles, part, log):
        while poles.size:
            fz = [_fz(p) for p in poles]
            bad = [k for k, (f, z) in enumerate(fz)
                   if not (self.f_lo <= f <= self.f_hi and 0 < z < self.crit.zeta_max)]
            if bad:
                log.append(f"drop {fz[bad[0]][0]:.4g} Hz: outside the band or unphysical")
                poles, part = self.refine(np.delete(poles, bad[0]),
                                          np.delete(part, bad[0], axis=0))
                continue
            sig = self.significance(poles, part, self.solve(poles, part).chi2)
            k = int(np.argmin(sig))
            if sig[k] >= 1.0:
                return poles, part, sig
            log.append(f"drop {fz[k][0]:.4g} Hz: significance {sig[k]:.2g}")
            poles, part = self.refine(np.delete(poles, k), np.delete(part, k, axis=0))
        return poles, part, np.zeros(0)


#: poles within this share of ``zeta`` in damping and of ``zeta f`` in frequency of each
#: other are one repeated root (docs/model-notes.md §42)
REPEATED_TOL = 0.02


def repeated_roots(poles: np.ndarray, tol: float = REPEATED_TOL) -> list[list[int]]:
    """Groups of pole indices that are one repeated root: every member within ``tol
    zeta f`` in frequency and ``tol zeta`` in damping of the group's first pole."""
    groups, used = [], set()
    for a in range(len(poles)):
        if a in used:
            continue
        fa, za = _fz(poles[a])
        g = [a] + [b for b in range(a + 1, len(poles)) if b not in used
                   and abs(_fz(poles[b])[0] - fa) <= tol * za * fa
                   and abs(_fz(poles[b])[1] - za) <= tol * za]
        if len(g) > 1:
            groups.append(g)
            used.update(g)
    return groups


def _beyond_multiplicity(prob: _PolyProblem, poles: np.ndarray, part: np.ndarray,
                         groups: list[list[int]]) -> list[int]:
    """Members of repeated roots beyond the ``N`` modes ``N`` references can separate (the
    weakest residues ``||psi|| ||L||`` of each group)."""
    n_in = part.shape[1]
    lin = prob.solve(poles, part)
    out = []
    for g in groups:
        if len(g) > n_in:
            size = [np.linalg.norm(lin.psi[:, k]) * np.linalg.norm(part[k]) for k in g]
            out += [g[i] for i in np.argsort(size)[:len(g) - n_in]]
    return sorted(out)


def _principal_basis(prob: _PolyProblem, poles: np.ndarray, part: np.ndarray,
                     group: list[int]) -> tuple[np.ndarray, np.ndarray]:
    """One repeated root in the principal basis of its summed residue matrix.

    With equal poles only the sum ``R = sum_k psi_k L_k^T`` is determined (any basis of
    its column space is a valid set of modes); the SVD ``R = U S V^H`` gives the basis
    with shapes orthogonal at the sensors and participations orthogonal: the members get
    the group's mean pole and ``L_k = (V^H)_k``, and the shapes are solved again."""
    lin = prob.solve(poles, part)
    res = sum(lin.psi[:, k, None] * part[k][None, :] for k in group)
    vh = np.linalg.svd(res)[2]
    poles, part = poles.copy(), part.copy()
    mean = np.mean(poles[group])
    for j, k in enumerate(group):
        poles[k] = mean
        part[k] = vh[j]
    return poles, part


def _as_sigma(noise, h: np.ndarray) -> np.ndarray:
    if noise is None:
        raise InputError("identify_polyref: the noise (sigma per point) is required")
    sig = np.broadcast_to(np.asarray(noise, float), h.shape).copy()
    if not np.all(np.isfinite(sig)) or np.any(sig <= 0):
        raise InputError("identify_polyref: noise must be finite and > 0 at every point")
    return sig


def identify_polyref(freqs_hz, H, noise, f_lo: float | None = None,
                     f_hi: float | None = None, orders: list[int] | None = None,
                     criteria: StabilityCriteria | None = None) -> PolyFit:
    """Identify the modes of an ``S x N`` accelerance FRF matrix (poly-reference).

    Parameters
    ----------
    freqs_hz : (F,) frequencies [Hz], any spacing (sorted here).
    H : (S, N, F) complex accelerance, sensor acceleration / force of each reference.
    noise : (S, N, F) (or broadcastable) std of the complex FRF value.
    f_lo, f_hi : band [Hz] (default: the data's range).
    orders : pLSCF matrix-polynomial orders (default 2, 4, ..., 40: up to 40 N poles).
    criteria : stabilisation and selection tolerances (default :data:`POLY_CRITERIA`).

    Returns
    -------
    PolyFit
    """
    with threadpool_limits(1, user_api="blas"):
        return _identify(freqs_hz, H, noise, f_lo, f_hi, orders, criteria)


def _identify(freqs_hz, H, noise, f_lo, f_hi, orders, criteria) -> PolyFit:
    f = np.asarray(freqs_hz, float)
    h = np.asarray(H, complex)
    if h.ndim != 3 or h.shape[2] != f.size:
        raise InputError(f"identify_polyref: H {h.shape} must be (S, N, F) with F = "
                         f"{f.size} frequencies")
    sig = _as_sigma(noise, h)
    o = np.argsort(f)
    f, h, sig = f[o], h[:, :, o], sig[:, :, o]
    f_lo = float(f[0]) if f_lo is None else float(f_lo)
    f_hi = float(f[-1]) if f_hi is None else float(f_hi)
    band = (f >= f_lo) & (f <= f_hi)
    f, h, sig = f[band], h[:, :, band], sig[:, :, band]
    crit = criteria or POLY_CRITERIA
    orders = list(orders) if orders is not None else list(DEFAULT_ORDERS)
    log: list[str] = []
    prob = _PolyProblem(f, h, sig, f_lo, f_hi, crit)
    w_out = 1.0 / np.sqrt(np.mean(sig**2, axis=1))  # (S, F)
    ops = plscf(prob.w, h, w_out, orders, 1.1 * 2 * math.pi * max(f_hi, float(f[-1])))
    diag = diagram(ops, f_lo, f_hi, crit, by_shape=True)
    cands = select(diag, crit)
    log.append(f"stabilisation: {len(cands)} candidate(s) "
               + ", ".join(f"{c.frequency_hz:.4g} Hz" for c in cands))
    n_in = h.shape[1]
    part0 = []
    for c in cands:
        res = c.shape.reshape(h.shape[0], n_in)
        part0.append(np.linalg.svd(res)[2][0])  # residue = psi u^T: u^T the first row
    poles = np.array([c.pole for c in cands], complex)
    part = np.array(part0, complex).reshape(len(cands), n_in)
    poles, part = prob.refine(poles, part)
    poles, part, sig_m = prob.prune(poles, part, log)
    poles, part, sig_m = prob.split_repeated(poles, part, sig_m, log)
    order = np.argsort(np.abs(poles))
    poles, part, sig_m = poles[order], part[order], sig_m[order]
    groups = repeated_roots(poles)
    extra = _beyond_multiplicity(prob, poles, part, groups)
    if extra:
        log.append("drop " + ", ".join(f"{_fz(poles[k])[0]:.4g}" for k in extra)
                   + f" Hz: a repeated root has at most {n_in} modes (the references)")
        poles, part = prob.refine(np.delete(poles, extra), np.delete(part, extra, axis=0))
        order = np.argsort(np.abs(poles))
        poles, part = poles[order], part[order]
        sig_m = prob.significance(poles, part, prob.solve(poles, part).chi2)
        groups = repeated_roots(poles)
    for g in groups:
        poles, part = _principal_basis(prob, poles, part, g)
        log.append("repeated root at " + ", ".join(f"{_fz(poles[k])[0]:.4g}" for k in g)
                   + " Hz: the principal basis of its residues")
    lin = prob.solve(poles, part)
    in_group = {k for g in groups for k in g}
    modes = []
    for k, p in enumerate(poles):
        fr, zr = _fz(p)
        res = lin.psi[:, k, None] * part[k][None, :]
        i_max = int(np.argmax(np.abs(part[k])))
        shape, _, m = real_shape(res[:, i_max], p)
        lv = part[k] / np.linalg.norm(part[k])
        lv = lv * np.exp(-1j * np.angle(lv[np.argmax(np.abs(lv))]))
        near = [c for c in cands if abs(c.frequency_hz - fr) <= crit.cluster_bw
                * max(zr, 1e-3) * fr]
        n_st = max((len(c.orders) for c in near), default=0)
        modes.append(PolyMode(fr, zr, shape, lv, res, m,
                              float(sig_m[k]), n_st, k in in_group))
    return PolyFit(modes, poles, part, lin, prob.w_ref, f, f_lo, f_hi,
                   {k: v for k, v in diag.items() if k != "shape"}, log)
