"""Automatic SIMO modal identification that has to explain all of the data.

1. Common-denominator poles for model orders 4...48 (:mod:`.lscf`, any grid, weighted
   by the noise), stabilisation diagram and clustering of the stable poles
   (:mod:`.stabilisation`) give the candidate modes.
2. LSFD with lower and upper residual terms and a joint variable-projection refinement
   of all poles (:mod:`.lsfd`), weighted point by point by ``1 / sigma``.  If the given
   noise does not explain the residual, an error proportional to ``|H|`` is estimated
   and added (:meth:`_Problem.estimate_relative`).
3. Significance: a mode whose frequency the fit does not determine (1-sigma above
   ``zeta f / 2``) is dropped, and so is a mode whose removal (other poles fixed,
   residues refitted) does not raise chi^2 by more than the BIC penalty
   ``(2 + 2 S) ln(2 F S) / 2`` (spurious), one at a time, the least significant first;
   so are in-band modes with ``zeta`` outside ``(0, zeta_max)``.  Poles outside the
   band are residual terms (``ModalFit.residual_poles``), not modes.
4. Residual check (:mod:`.residual`): where the noise-normalised residual stays above
   the noise, a pole is proposed (local single-mode fit of the residual, or the most
   frequent diagram pole there), refitted jointly with the others and kept only if chi^2
   drops by more than the same penalty.  What stays unexplained is returned.

The BLAS runs single-threaded inside :func:`identify` (``threadpoolctl``): the matrices
are small (a few hundred rows by tens of columns per channel) and a multithreaded
OpenBLAS was 20 times slower on a machine whose cores were busy.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from threadpoolctl import threadpool_limits

from hydromodal.analysis.modal import lsfd
from hydromodal.analysis.modal.lscf import lscf
from hydromodal.analysis.modal.residual import Unexplained, unexplained_regions
from hydromodal.analysis.modal.shapes import mpd, real_shape
from hydromodal.analysis.modal.stabilisation import (
    Candidate,
    StabilityCriteria,
    diagram,
    select,
)
from hydromodal.jsonsafe import json_safe


@dataclass
class FitMode:
    """One identified mode."""

    frequency_hz: float  #: undamped natural frequency |lambda| / 2 pi
    damping_ratio: float
    shape: np.ndarray  #: (S,) real, unit norm, largest entry positive
    residues: np.ndarray  #: (S,) complex receptance residues [m/N/s]
    modal_constants: np.ndarray  #: (S,) real phi_s phi_mount / m_r [1/kg]
    frequency_std_hz: float  #: 1-sigma from the fit covariance
    damping_std: float  #: 1-sigma from the fit covariance
    order_scatter_hz: float  #: std of the stable poles across orders (nan if none)
    order_scatter_damping: float
    stable_orders: int  #: orders in which the pole was stable
    mpc: float  #: modal phase collinearity of the modal constants
    significance: float  #: chi^2 increase without the mode / BIC penalty
    confidence: str  #: "high", "medium" or "low"
    source: str  #: "stabilisation" or "residual"
    #: mean phase deviation of the modal constants [deg] (0: normal mode; :func:`.mpd`)
    mpd_deg: float = 0.0

    def to_json(self) -> dict:
        return {
            "frequency_hz": self.frequency_hz, "damping_ratio": self.damping_ratio,
            "frequency_std_hz": self.frequency_std_hz, "damping_std": self.damping_std,
            "order_scatter_hz": _nan_none(self.order_scatter_hz),
            "order_scatter_damping": _nan_none(self.order_scatter_damping),
            "shape": [float(v) for v in self.shape],
            "modal_constants_per_kg": [float(v) for v in self.modal_constants],
            "residues_re": [float(v) for v in self.residues.real],
            "residues_im": [float(v) for v in self.residues.imag],
            "stable_orders": self.stable_orders, "mpc": self.mpc, "mpd_deg": self.mpd_deg,
            "significance": self.significance, "confidence": self.confidence,
            "source": self.source,
        }


def _nan_none(v: float) -> float | None:
    return json_safe(float(v))


@dataclass
class ModalFit:
    """The identification result: modes, model, residual check, stabilisation data."""

    modes: list[FitMode]
    poles: np.ndarray  #: (R,) complex [rad/s]: modes and residual poles, by |pole|
    coef: np.ndarray  #: (S, 2R + 2) linear parameters of :func:`lsfd.design`
    w_ref: float
    freqs_hz: np.ndarray  #: the points used (in the band)
    h: np.ndarray
    sigma: np.ndarray  #: (S, F) the noise used as weight (given or estimated, + relative)
    sensor_names: list[str]
    f_lo_hz: float
    f_hi_hz: float
    unexplained: list[Unexplained]
    stabilisation: dict
    chi2: float  #: sum |H - H_fit|^2 / sigma^2 over channels and points
    dof: float  #: complex points minus half the real parameters
    noise_estimated: bool
    #: relative error of |H| added to the noise (0: the given noise explained the data)
    relative_error: float
    #: out-of-band poles kept as residual terms (frequency_hz, damping_ratio, significance,
    #: their std, and ``mode_like``: a mode just outside the range, see :attr:`outside_modes`)
    residual_poles: list[dict] = field(default_factory=list)
    log: list[str] = field(default_factory=list)

    @property
    def outside_modes(self) -> list[dict]:
        """Out-of-band poles that are modes just outside the range (lightly damped and
        localised: :data:`OUTSIDE_ZETA_MAX`), not residual terms; the range should be
        widened to identify them."""
        return [dict(p) for p in self.residual_poles if p.get("mode_like")]

    @property
    def chi2_reduced(self) -> float:
        """``chi2 / dof``: 1 when the model explains the data to the noise."""
        return self.chi2 / max(self.dof, 1.0)

    @property
    def normalised_residual(self) -> np.ndarray:
        """``(S, F)`` ``|H - H_fit| / sigma`` on the points used."""
        return np.abs(self.h - self.synthesise(self.freqs_hz)) / self.sigma

    def synthesise(self, freqs_hz: np.ndarray) -> np.ndarray:
        """``(S, F)`` complex accelerance of the fitted model (modes + residual terms)."""
        w = 2 * np.pi * np.asarray(freqs_hz, float)
        return lsfd.synthesise(w, self.poles, self.coef, self.w_ref)

    def to_json(self) -> dict:
        st = self.stabilisation
        return {
            "f_lo_hz": self.f_lo_hz, "f_hi_hz": self.f_hi_hz,
            "sensors": list(self.sensor_names),
            "modes": [m.to_json() for m in self.modes],
            "unexplained": [u.to_json() for u in self.unexplained],
            "chi2": self.chi2, "chi2_reduced": self.chi2_reduced, "dof": self.dof,
            "noise_estimated": self.noise_estimated, "points": int(self.freqs_hz.size),
            "relative_error": self.relative_error,
            "residual_poles": list(self.residual_poles),
            "outside_range_modes": self.outside_modes,
            "stabilisation": {k: np.asarray(st[k]).tolist() for k in
                              ("order", "frequency_hz", "damping_ratio", "stable_f",
                               "stable_zeta", "stable_shape", "stable")},
            "log": list(self.log),
        }


def _fz(p: complex) -> tuple[float, float]:
    wn = abs(p)
    return wn / (2 * math.pi), -p.real / wn


def _f_std(fit: lsfd.PoleFit, r: int) -> float:
    """1-sigma of the natural frequency of pole ``r`` [Hz] from the fit covariance."""
    p = fit.poles[r]
    a, b = -p.real / (2 * math.pi), p.imag / (2 * math.pi)
    g = np.array([a, b]) / math.hypot(a, b)
    v = float(g @ fit.cov_x[2 * r:2 * r + 2, 2 * r:2 * r + 2] @ g)
    return math.sqrt(v) if v > 0 else (0.0 if v == 0 else math.inf)


def _pole(f: float, z: float) -> complex:
    wn = 2 * math.pi * f
    return complex(-z * wn, wn * math.sqrt(max(1 - z * z, 1e-12)))


#: LSCF polynomial orders of the stabilisation diagram (default of :func:`identify`)
DEFAULT_ORDERS = tuple(range(4, 49, 2))
#: poles :meth:`_Problem.explain` may add where the residual is above the noise
EXPLAIN_TRIES = 12
#: the most modes one identification can report in its band: the highest order's pole
#: pairs plus the poles explain adds (``ema run`` refuses a structure with more modes
#: in its range up front: issue 24, 300 modes did not finish in 10 min)
MAX_BAND_MODES = DEFAULT_ORDERS[-1] // 2 + EXPLAIN_TRIES


class _Problem:
    """The data of one identification and the fitting steps on it."""

    def __init__(self, f, h, sigma, f_lo, f_hi, crit, max_modes, log):
        self.f, self.h, self.sigma, self.sigma0 = f, h, sigma, sigma
        self.w = 2 * math.pi * f
        self.weight = 1.0 / sigma
        self.eps = 0.0
        self.f_lo, self.f_hi = f_lo, f_hi
        self.w_ref = 2 * math.pi * f_hi
        self.crit, self.max_modes, self.log = crit, max_modes, log
        s, n = h.shape
        self.penalty = 0.5 * (2 + 2 * s) * math.log(2 * n * s)
        self.f_bounds = (0.3 * f_lo, 3.0 * f_hi)
        #: compare a frequency's std with the grid spacing too (:meth:`prune`)
        self.grid_floor = False

    def model(self, fit: lsfd.PoleFit) -> np.ndarray:
        return lsfd.synthesise(self.w, fit.poles, fit.linear.coef, self.w_ref)

    def estimate_relative(self, fit: lsfd.PoleFit) -> float:
        """Relative error ``eps`` such that ``sigma0^2 + eps^2 |H_fit|^2`` is the noise.

        Measured on the second differences of the residual along the grid,
        ``d_j = r_j - (r_(j-1) + r_(j+1)) / 2``: random errors pass, a smooth misfit (a
        missing mode's tail) does not.  ``eps`` makes the *median* of ``|d|^2 / var d``
        equal to ``ln 2`` (complex Gaussian), over all points and over the quarter of
        highest SNR (the larger ``eps`` of the two); 0 while the given noise already
        explains both medians (up to 1.5 times).
        """
        hm = self.model(fit)
        d2 = np.abs(_d2(self.h - hm)) ** 2
        a2, s2 = np.abs(hm) ** 2, self.sigma0**2
        snr = (a2 / s2)[:, 1:-1]
        # all points, and the quarter with the highest SNR (where a relative error
        # dominates: a smooth noise estimate can explain the median of all points)
        subsets = [np.ones(d2.shape, bool), snr >= np.quantile(snr, 0.75)]
        best = 0.0
        for sub in subsets:

            def med(e, sub=sub):
                return float(np.median((d2 / _d2_var(s2 + e * e * a2))[sub]))

            if med(0.0) <= 1.5 * math.log(2):
                continue
            lo, hi = 1e-8, 1.0
            if med(hi) > math.log(2):
                return hi
            for _ in range(50):
                mid = math.sqrt(lo * hi)
                lo, hi = (mid, hi) if med(mid) > math.log(2) else (lo, mid)
            best = max(best, hi)
        return best

    def reweight(self, fit: lsfd.PoleFit, eps: float) -> None:
        """Noise ``sqrt(sigma0^2 + eps^2 |H_fit|^2)`` from now on."""
        self.eps = eps
        self.sigma = np.sqrt(self.sigma0**2 + (eps * np.abs(self.model(fit))) ** 2)
        self.weight = 1.0 / self.sigma

    def spacing(self, f: float) -> float:
        """Local spacing of the measured grid at ``f`` [Hz] (0 on a single point)."""
        if self.f.size < 2:
            return 0.0
        i = int(np.clip(np.searchsorted(self.f, f), 1, self.f.size - 1))
        return float(self.f[i] - self.f[i - 1])

    def in_band(self, p: complex) -> bool:
        return self.f_lo <= _fz(p)[0] <= self.f_hi

    def refine(self, poles) -> lsfd.PoleFit:
        return lsfd.refine_poles(self.w, self.h, self.weight, np.asarray(poles, complex),
                                 self.w_ref, self.f_bounds)

    def chi2_without(self, poles, r) -> float:
        rest = np.delete(poles, r)
        return lsfd.solve_linear(self.w, self.h, self.weight, rest, self.w_ref).chi2

    def significance(self, fit: lsfd.PoleFit) -> np.ndarray:
        return np.array([(self.chi2_without(fit.poles, r) - fit.chi2) / self.penalty
                         for r in range(fit.poles.size)])

    def prune(self, fit: lsfd.PoleFit) -> lsfd.PoleFit:
        """Drop unphysical, out-of-band and insignificant modes, one at a time."""
        while fit.poles.size:
            fz = [_fz(p) for p in fit.poles]
            # in the band a physical damping; outside it a pole is a residual term
            bad = [r for r, (f, z) in enumerate(fz)
                   if not (0 < z < (self.crit.zeta_max if self.f_lo <= f <= self.f_hi
                                    else 0.9))]
            if bad:
                self.log.append(f"drop {fz[bad[0]][0]:.4g} Hz: unphysical damping")
                fit = self.refine(np.delete(fit.poles, bad[0]))
                continue
            # a mode the data do not localise: frequency std above half a half-power
            # half-width (zeta f / 2); for data measured elsewhere (noise not given),
            # above half the local point spacing where the half-power band is narrower
            # than the grid (an under-resolved peak: the grid, not the mode, bounds what
            # is knowable).  Not for our own surveys: the refinement zooms there instead
            # (the floor let a spurious pole through on 1 of 50 suite structures).
            loose = [(_f_std(fit, r) / max(z * f, self.spacing(f) if self.grid_floor
                                           else 0.0), r)
                     for r, (f, z) in enumerate(fz) if self.f_lo <= f <= self.f_hi]
            worst = max(loose, default=(0.0, -1))
            if worst[0] > 0.5:
                r = worst[1]
                self.log.append(f"drop {fz[r][0]:.4g} Hz: frequency not determined "
                                f"(std {worst[0]:.2g} zeta f)")
                fit = self.refine(np.delete(fit.poles, r))
                continue
            sig = self.significance(fit)
            r = int(np.argmin(sig))
            inb = np.array([self.in_band(p) for p in fit.poles])
            too_many = self.max_modes is not None and inb.sum() > self.max_modes
            if too_many and sig[r] >= 1.0:
                r = int(np.nonzero(inb)[0][np.argmin(sig[inb])])
            elif sig[r] >= 1.0:
                break
            self.log.append(f"drop {fz[r][0]:.4g} Hz: significance {sig[r]:.2g}")
            fit = self.refine(np.delete(fit.poles, r))
        return fit

    def q(self, fit: lsfd.PoleFit) -> np.ndarray:
        r = fit.linear.resid
        n = r.shape[1] // 2
        return r[:, :n] ** 2 + r[:, n:] ** 2

    def propose(self, fit: lsfd.PoleFit, reg: Unexplained, diag: dict) -> list[complex]:
        """Starting poles for an unexplained band."""
        out = []
        hfit = lsfd.synthesise(self.w, fit.poles, fit.linear.coef, self.w_ref)
        res = self.h - hfit
        width = max(reg.f_hi_hz - reg.f_lo_hz, 0.02 * reg.f_center_hz)
        band = (self.f >= reg.f_lo_hz - width) & (self.f <= reg.f_hi_hz + width)
        if band.sum() < 4:
            idx = np.argsort(np.abs(self.f - reg.f_center_hz))[:6]
            band = np.zeros_like(band)
            band[idx] = True
        wb, rb, wtb = self.w[band], res[:, band], self.weight[:, band]
        best = None
        fb = (float(self.f[band].min()), float(self.f[band].max()))
        for z0 in (0.003, 0.01, 0.03):
            try:
                pf = lsfd.refine_poles(wb, rb, wtb, np.array([_pole(reg.f_center_hz, z0)]),
                                       self.w_ref, fb, max_nfev=30)
            except (np.linalg.LinAlgError, ValueError):
                continue
            if best is None or pf.chi2 < best.chi2:
                best = pf
        if best is not None:
            out.append(complex(best.poles[0]))
        fd, zd = diag["frequency_hz"], diag["damping_ratio"]
        near = (fd >= fb[0]) & (fd <= fb[1])
        if near.sum():
            fs = fd[near]
            counts = [np.sum(np.abs(fs - v) <= 0.005 * v) for v in fs]
            i = int(np.argmax(counts))
            sel = np.abs(fs - fs[i]) <= 0.005 * fs[i]
            out.append(_pole(float(np.median(fs[sel])), float(np.median(zd[near][sel]))))
        # a band reaching an end of the range: an out-of-band mode (a residual pole)
        edge = 3
        if reg.f_lo_hz <= self.f[min(edge, self.f.size - 1)]:
            out.append(_pole(0.7 * self.f_lo, 0.05))
        if reg.f_hi_hz >= self.f[max(self.f.size - 1 - edge, 0)]:
            out.append(_pole(1.4 * self.f_hi, 0.05))
        return out

    def explain(self, fit: lsfd.PoleFit, diag: dict,
                max_tries: int = EXPLAIN_TRIES) -> lsfd.PoleFit:
        """Add poles where the residual is above the noise while chi^2 improves enough."""
        tried: list[float] = []
        for _ in range(max_tries):
            if self.max_modes is not None and \
                    sum(self.in_band(p) for p in fit.poles) >= self.max_modes:
                break
            regs = unexplained_regions(self.f, self.q(fit), [""] * self.h.shape[0])
            regs = [g for g in regs if not any(abs(g.f_center_hz - t) <= 0.002 * t
                                               for t in tried)]
            if not regs:
                break
            reg = regs[0]
            # rank the proposals by the linear fit with every pole fixed, refine the
            # best two at most (the first that clears the penalty wins)
            props = self.propose(fit, reg, diag)
            props.sort(key=lambda p0: lsfd.solve_linear(
                self.w, self.h, self.weight, np.append(fit.poles, p0), self.w_ref).chi2)
            best = None
            for p0 in props[:2]:
                trial = self.refine(np.append(fit.poles, p0))
                if best is None or trial.chi2 < best.chi2:
                    best = trial
                if fit.chi2 - best.chi2 > self.penalty:
                    break
            if best is not None and fit.chi2 - best.chi2 > self.penalty:
                self.log.append(f"add pole near {reg.f_center_hz:.4g} Hz "
                                f"(chi2 {fit.chi2:.4g} -> {best.chi2:.4g})")
                if self.eps > 0:  # the relative error follows the better model
                    self.reweight(best, self.eps)
                    best = self.refine(best.poles)
                new = self.prune(best)
                if new.poles.size < best.poles.size and new.chi2 >= fit.chi2 - self.penalty:
                    tried.append(reg.f_center_hz)
                fit = new
            else:
                tried.append(reg.f_center_hz)
        return fit


#: an out-of-band pole is reported as a mode outside the range (not a residual term's
#: pseudo-pole) when its damping ratio is at most this and the data localise it
OUTSIDE_ZETA_MAX = 0.05


#: below this damping ratio an in-band pole is a tone (machinery, mains, a harmonic of a
#: nonlinearity), not a mode of a large structure (their damping is 0.1-5 %)
TONE_ZETA = 5e-4


def _precise(f: float, zeta: float, fstd: float, zstd: float) -> bool:
    """Frequency within 0.1 % and damping within 5 % (1 sigma)."""
    return fstd <= 1e-3 * f and zstd <= 0.05 * zeta


def grade(f: float, zeta: float, fstd: float, zstd: float, n_stable: int, sig: float,
          min_orders: int) -> str:
    """A mode's confidence: "high", "medium" or "low" (docs/model-notes.md §40).

    * "high": stable over at least ``min_orders`` model orders, frequency within 0.1 %
      and damping within 5 % (1 sigma), and chi^2 rising by 4 BIC penalties without it;
    * "medium": either the stability or that precision, or -- for a pole the residual
      check proposed (no stabilisation-diagram support: an ambient load scatters the
      diagram's poles) -- one the data *locate*: frequency std at most a fifth of the
      half-power half-width ``zeta f``, damping std at most a quarter of the damping,
      significant (chi^2 without it at least 1.5 BIC penalties higher) and damped as a
      structure is (``zeta >= TONE_ZETA``);
    * "low": the rest -- a candidate to measure again, not a mode.
    """
    good_cov = _precise(f, zeta, fstd, zstd)
    if n_stable >= min_orders and good_cov and sig >= 4:
        return "high"
    located = (zeta >= TONE_ZETA and sig >= 1.5 and fstd <= 0.2 * zeta * f
               and zstd <= 0.25 * zeta)
    if good_cov or n_stable >= min_orders or located:
        return "medium"
    return "low"


def shadows(modes: list[FitMode], min_orders: int) -> list[FitMode]:
    """Poles graded "medium" only because the data locate them (:func:`grade`) that lie
    within one half-power half-width (``zeta f``, the larger of the two) of a "high"
    mode are graded "low": without the stabilisation diagram's support such a pole is
    the confident mode's shadow -- an ambient load, a drift or a nonlinearity distorting
    one peak into two poles (3 of 3 such poles on the field suite's first seeds were) --
    and a single-input test does not separate two modes that close anyway."""
    import dataclasses

    high = [m for m in modes if m.confidence == "high"]
    out = []
    for m in modes:
        located_only = (m.confidence == "medium" and m.stable_orders < min_orders
                        and not _precise(m.frequency_hz, m.damping_ratio,
                                         m.frequency_std_hz, m.damping_std))
        if located_only and any(abs(m.frequency_hz - h.frequency_hz) < max(
                h.damping_ratio * h.frequency_hz, m.damping_ratio * m.frequency_hz)
                for h in high):
            m = dataclasses.replace(m, confidence="low")
        out.append(m)
    return out


def _mode_like(f: float, z: float, fstd: float, zstd: float, prob: _Problem) -> bool:
    """Whether an out-of-band pole is a structural mode just outside the range.

    A residual term's pseudo-pole is broad (it stands for the mass or stiffness line of
    many modes) or undetermined; a mode outside the range shows as a lightly damped
    pole (``zeta <= OUTSIDE_ZETA_MAX``) that the data localise as the in-band rule asks
    (frequency std at most ``zeta f / 2``, damping std at most half the damping) and
    that lies within the fit's pole bounds (0.3 f_lo ... 3 f_hi).
    """
    return bool(0 < z <= OUTSIDE_ZETA_MAX and fstd <= 0.5 * z * f and zstd <= 0.5 * z
                and prob.f_bounds[0] < f < prob.f_bounds[1])


def _d2(r: np.ndarray) -> np.ndarray:
    """Second difference along the grid (high-pass: the noise passes, smooth misfit not)."""
    return r[:, 1:-1] - 0.5 * (r[:, :-2] + r[:, 2:])


def _d2_var(v: np.ndarray) -> np.ndarray:
    """Variance of :func:`_d2` of independent points of variance ``v``."""
    return v[:, 1:-1] + 0.25 * (v[:, :-2] + v[:, 2:])


def estimate_noise(f: np.ndarray, resid: np.ndarray, degree: int = 2) -> np.ndarray:
    """``(S, F)`` noise std from a residual: per channel a smooth trend in ``log f``.

    ``log |d|^2`` of the residual's second differences is fitted by a polynomial of
    ``log f`` (points more than 3 above the trend, i.e. misfit, are dropped and the fit
    repeated); for complex Gaussian noise ``E log |d|^2 = log var d - gamma``.
    """
    d = np.abs(_d2(resid)) ** 2
    x = np.log(f[1:-1])
    out = np.empty(resid.shape)
    for k in range(resid.shape[0]):
        y = np.log(np.maximum(d[k], 1e-300))
        keep = np.isfinite(y)
        for _ in range(4):
            c = np.polyfit(x[keep], y[keep], min(degree, max(keep.sum() - 1, 0)))
            keep = keep & (y - np.polyval(c, x) < 3.0)
        var_d = np.exp(np.polyval(c, np.log(f)) + np.euler_gamma)
        out[k] = np.sqrt(var_d / 1.5)
    return out


def _as_sigma(noise, h: np.ndarray) -> np.ndarray | None:
    if noise is None:
        return None
    s = np.asarray(noise, float)
    s = np.broadcast_to(s if s.ndim == 2 else s[None, :], h.shape).astype(float)
    floor = 1e-12 * max(float(np.max(np.abs(h))), 1e-300)
    return np.maximum(s, floor)


def identify(freqs_hz, H, noise=None, f_lo: float | None = None, f_hi: float | None = None,
             sensor_names: list[str] | None = None, max_modes: int | None = None,
             orders: list[int] | None = None,
             criteria: StabilityCriteria | None = None,
             relative_error: float | str = "auto") -> ModalFit:
    """Identify the modes of SIMO accelerance FRFs.

    Parameters
    ----------
    freqs_hz : (F,) frequencies [Hz], any spacing (sorted here).
    H : (S, F) complex accelerance (response acceleration / force).
    noise : (S, F) or (F,) standard deviation of the *complex* FRF value
        (``E|n|^2 = sigma^2``), or None: estimated per channel from the residual of a
        first fit (:func:`estimate_noise`, a smooth trend over frequency).
    f_lo, f_hi : band to fit [Hz] (default: the data's range).
    sensor_names : names for the report (default ``S1...``).
    max_modes : cap on the number of modes (None: as many as the data need).
    orders : LSCF polynomial orders (default 4, 6, ..., 48).
    criteria : stabilisation and selection tolerances.
    relative_error : an error proportional to ``|H|`` added to ``noise`` (a stepped-sine
        survey's settling error): ``"auto"`` estimates it when the given noise does not
        explain the median residual (see ``ModalFit.relative_error``), a number fixes
        it, 0 turns it off.
    """
    with threadpool_limits(1, user_api="blas"):
        return _identify(freqs_hz, H, noise, f_lo, f_hi, sensor_names, max_modes, orders,
                         criteria, relative_error)


def _identify(freqs_hz, H, noise, f_lo, f_hi, sensor_names, max_modes, orders,
              criteria, relative_error) -> ModalFit:
    f = np.asarray(freqs_hz, float)
    h = np.atleast_2d(np.asarray(H, complex))
    order = np.argsort(f)
    f, h = f[order], h[:, order]
    sig = _as_sigma(noise, h)
    if sig is not None:
        sig = sig[:, order]
    f_lo = float(f[0]) if f_lo is None else float(f_lo)
    f_hi = float(f[-1]) if f_hi is None else float(f_hi)
    band = (f >= f_lo) & (f <= f_hi)
    f, h = f[band], h[:, band]
    if sig is not None:  # the noise of the same points (it kept the whole grid before)
        sig = sig[:, band]
    names = list(sensor_names) if sensor_names is not None else \
        [f"S{k + 1}" for k in range(h.shape[0])]
    crit = criteria or StabilityCriteria()
    orders = list(orders) if orders is not None else list(DEFAULT_ORDERS)
    log: list[str] = []
    estimated = sig is None
    if estimated:
        sig0 = np.broadcast_to(1e-3 * np.max(np.abs(h), axis=1, keepdims=True), h.shape)
        first = _run(f, h, np.array(sig0), f_lo, f_hi, crit, max_modes, orders, log,
                     explain=False, grid_floor=True)
        resid = h - first[0].model(first[1])
        sig = np.maximum(estimate_noise(f, resid), 1e-12 * np.max(np.abs(h)))
        log.append("noise estimated per channel from the residual of a first fit")
    prob, fit, diag, cands = _run(f, h, sig, f_lo, f_hi, crit, max_modes, orders, log,
                                  relative=relative_error, grid_floor=estimated)
    return _result(prob, fit, diag, cands, names, estimated)


def _run(f, h, sig, f_lo, f_hi, crit, max_modes, orders, log, explain=True,
         relative="auto", grid_floor=False):
    prob = _Problem(f, h, sig, f_lo, f_hi, crit, max_modes, log)
    prob.grid_floor = grid_floor
    w_max = 1.1 * 2 * math.pi * max(f_hi, float(f[-1]))
    ops = lscf(prob.w, h, prob.weight, orders, w_max)
    diag = diagram(ops, f_lo, f_hi, crit)
    cands = select(diag, crit)
    log.append(f"stabilisation: {len(cands)} candidate(s) "
               + ", ".join(f"{c.frequency_hz:.4g} Hz" for c in cands))
    fit = prob.refine([c.pole for c in cands])
    fit = prob.prune(fit)
    auto = relative == "auto"
    eps = prob.estimate_relative(fit) if auto else float(relative or 0.0)
    if eps > 0:
        prob.reweight(fit, eps)
        log.append(f"noise: relative error {eps:.3g} of |H| added to sigma")
        fit = prob.prune(prob.refine(fit.poles))
    if explain:
        fit = prob.explain(fit, diag)
        if auto:
            eps2 = prob.estimate_relative(fit)
            if abs(math.log(max(eps2, 1e-9) / max(eps, 1e-9))) > math.log(2):
                prob.reweight(fit, eps2)
                log.append(f"noise: relative error now {eps2:.3g} of |H|")
                fit = prob.explain(prob.prune(prob.refine(fit.poles)), diag)
            elif eps > 0:
                prob.reweight(fit, eps)
                fit = prob.prune(prob.refine(fit.poles))
    return prob, fit, diag, cands


def _result(prob: _Problem, fit: lsfd.PoleFit, diag: dict, cands: list[Candidate],
            names: list[str], estimated: bool) -> ModalFit:
    order = np.argsort(np.abs(fit.poles))
    poles = fit.poles[order]
    if order.size:
        fit = lsfd.PoleFit(poles, lsfd.solve_linear(prob.w, prob.h, prob.weight, poles,
                                                    prob.w_ref), fit.cov_x[np.ix_(
                                                        np.concatenate([[2 * i, 2 * i + 1]
                                                                        for i in order]),
                                                        np.concatenate([[2 * i, 2 * i + 1]
                                                                        for i in order]))],
                           fit.success)
    sig = prob.significance(fit) if poles.size else np.zeros(0)
    res = fit.linear.residues
    modes, residual_poles = [], []
    for r, p in enumerate(poles):
        fr, zr = (float(v) for v in _fz(p))
        a, b = -p.real / (2 * math.pi), p.imag / (2 * math.pi)
        wn = math.hypot(a, b)
        jac = np.array([[a / wn, b / wn], [b * b / wn**3, -a * b / wn**3]])
        cov = jac @ fit.cov_x[2 * r:2 * r + 2, 2 * r:2 * r + 2] @ jac.T
        fstd, zstd = float(np.sqrt(max(cov[0, 0], 0))), float(np.sqrt(max(cov[1, 1], 0)))
        if not prob.in_band(p):
            residual_poles.append({"frequency_hz": float(fr), "damping_ratio": float(zr),
                                   "significance": float(sig[r]),
                                   "frequency_std_hz": fstd, "damping_std": zstd,
                                   "mode_like": _mode_like(fr, zr, fstd, zstd, prob)})
            continue
        near = [c for c in cands if abs(c.frequency_hz - fr) <= prob.crit.cluster_bw
                * max(zr, 1e-3) * fr]
        c = min(near, key=lambda c: abs(c.frequency_hz - fr)) if near else None
        shape, consts, m = real_shape(res[:, r], p)
        n_st = len(c.orders) if c else 0
        conf = grade(fr, zr, fstd, zstd, n_st, float(sig[r]), prob.crit.min_orders)
        modes.append(FitMode(fr, zr, shape, res[:, r], consts, fstd, zstd,
                             c.frequency_std_hz if c else math.nan,
                             c.damping_std if c else math.nan, n_st, m, float(sig[r]), conf,
                             "stabilisation" if c else "residual",
                             mpd(2j * p.imag * res[:, r])))
    modes = shadows(modes, prob.crit.min_orders)
    q = prob.q(fit)
    regions = unexplained_regions(prob.f, q, names)
    n_par = fit.linear.coef.size + 2 * poles.size
    dof = q.size - 0.5 * n_par
    stab = {k: v for k, v in diag.items() if k != "shape"}
    return ModalFit(modes, poles, fit.linear.coef, prob.w_ref, prob.f, prob.h, prob.sigma,
                    names, prob.f_lo, prob.f_hi, regions, stab, float(q.sum()), dof,
                    estimated, prob.eps, residual_poles, prob.log)
