"""Amplitude compensator of eq. 2.23, online, over whole cycles (Fig. A-V.2).

Each whole cycle of the running sine, the raw LVDT position is fitted by least squares
to ``d + a sin(phi) + b cos(phi)`` with the generator's own phase, which is exact
whatever the number of samples per cycle.  ``H_res = hypot(a, b)``.  After
``C_COMP_SETTLE`` cycles, ``C_COMP_CYCLES`` cycles are averaged; when their spread is
below ``C_COMP_STEADY_TOL`` the ratio is updated ``R_c <- clamp(R_c * A / H_res)``
(eq. 2.23 applied to the amplitude the generator already uses, i.e. the fixed-point
iteration of ``H_res = G A R_c``).  Any fade, ramp or change freezes it.
"""

from __future__ import annotations

import math

from numba import njit

from hydromodal.control.layout import (
    C_COMP_CONV_TOL,
    C_COMP_CYCLES,
    C_COMP_MAX,
    C_COMP_MIN,
    C_COMP_ON,
    C_COMP_RESET_SEQ,
    C_COMP_SETTLE,
    C_COMP_STEADY_TOL,
    C_GEN_AMP,
    S_AVG_MAX,
    S_AVG_MIN,
    S_AVG_N,
    S_AVG_SUM,
    S_CC,
    S_CCC,
    S_CN,
    S_COMP_CONVERGED,
    S_COMP_ERR,
    S_COMP_RESET_SEEN,
    S_COMP_UPDATES,
    S_CS,
    S_CSC,
    S_CSS,
    S_CY,
    S_CYC,
    S_CYS,
    S_H_RES,
    S_H_STATIC,
    S_RC,
    S_SKIP,
)


@njit(cache=True, error_model="numpy")
def _clear_cycle(cs):
    for k in range(S_CN, S_CYC + 1):
        cs[k] = 0.0


@njit(cache=True, error_model="numpy")
def _clear_average(cs):
    cs[S_AVG_SUM] = 0.0
    cs[S_AVG_N] = 0.0
    cs[S_AVG_MIN] = math.inf
    cs[S_AVG_MAX] = -math.inf


@njit(cache=True, error_model="numpy")
def reset_compensator(cs, cp):
    """R_c back to 1, everything forgotten (a new mode)."""
    cs[S_RC] = 1.0
    cs[S_COMP_UPDATES] = 0.0
    cs[S_COMP_CONVERGED] = 0.0
    cs[S_COMP_ERR] = math.nan
    cs[S_H_RES] = math.nan
    cs[S_H_STATIC] = math.nan
    cs[S_SKIP] = cp[C_COMP_SETTLE]
    _clear_cycle(cs)
    _clear_average(cs)


@njit(cache=True, error_model="numpy")
def _fit_cycle(cs):
    """Solve the 3x3 normal equations of d + a sin + b cos (Cramer's rule)."""
    n, sy, ss, sc = cs[S_CN], cs[S_CY], cs[S_CS], cs[S_CC]
    sss, scc, ssc, sys_, syc = cs[S_CSS], cs[S_CCC], cs[S_CSC], cs[S_CYS], cs[S_CYC]
    # | n   ss  sc  | |d|   |sy |
    # | ss  sss ssc | |a| = |sys|
    # | sc  ssc scc | |b|   |syc|
    det = n * (sss * scc - ssc * ssc) - ss * (ss * scc - ssc * sc) + sc * (ss * ssc - sss * sc)
    if det == 0.0:
        return math.nan, math.nan
    dd = (sy * (sss * scc - ssc * ssc) - ss * (sys_ * scc - ssc * syc)
          + sc * (sys_ * ssc - sss * syc))
    da = n * (sys_ * scc - ssc * syc) - sy * (ss * scc - ssc * sc) + sc * (ss * syc - sys_ * sc)
    db = n * (sss * syc - sys_ * ssc) - ss * (ss * syc - sys_ * sc) + sy * (ss * ssc - sss * sc)
    return dd / det, math.hypot(da / det, db / det)


@njit(cache=True, error_model="numpy")
def compensate(cs, cp, y, phase, wrapped, steady):
    """Feed one sample of the raw feedback ``y`` [m]; update R_c at cycle ends."""
    if cp[C_COMP_RESET_SEQ] != cs[S_COMP_RESET_SEEN]:
        cs[S_COMP_RESET_SEEN] = cp[C_COMP_RESET_SEQ]
        reset_compensator(cs, cp)
    if not steady or cp[C_COMP_ON] < 0.5:
        # switched off or not steady: nothing is estimated (and the per-tick correlation
        # is not paid for); the next estimate starts after the settling cycles
        if cs[S_CN] != 0.0 or cs[S_AVG_N] != 0.0:
            _clear_cycle(cs)
            _clear_average(cs)
        cs[S_COMP_CONVERGED] = 0.0
        if cs[S_SKIP] < cp[C_COMP_SETTLE]:
            cs[S_SKIP] = cp[C_COMP_SETTLE]
        return
    s = math.sin(phase)
    c = math.cos(phase)
    cs[S_CN] += 1.0
    cs[S_CY] += y
    cs[S_CS] += s
    cs[S_CC] += c
    cs[S_CSS] += s * s
    cs[S_CCC] += c * c
    cs[S_CSC] += s * c
    cs[S_CYS] += y * s
    cs[S_CYC] += y * c
    if not wrapped:
        return
    static, h = _fit_cycle(cs)
    _clear_cycle(cs)
    cs[S_H_RES] = h
    cs[S_H_STATIC] = static
    if cs[S_SKIP] > 0.0:
        cs[S_SKIP] -= 1.0
        return
    cs[S_AVG_SUM] += h
    cs[S_AVG_N] += 1.0
    if h < cs[S_AVG_MIN]:
        cs[S_AVG_MIN] = h
    if h > cs[S_AVG_MAX]:
        cs[S_AVG_MAX] = h
    if cs[S_AVG_N] < cp[C_COMP_CYCLES]:
        return
    mean = cs[S_AVG_SUM] / cs[S_AVG_N]
    spread = (cs[S_AVG_MAX] - cs[S_AVG_MIN]) / mean if mean > 0.0 else math.inf
    _clear_average(cs)
    target = cp[C_GEN_AMP]
    err = (target - mean) / target
    cs[S_COMP_ERR] = err
    is_steady = spread <= cp[C_COMP_STEADY_TOL]
    converged = abs(err) <= cp[C_COMP_CONV_TOL] and is_steady
    cs[S_COMP_CONVERGED] = 1.0 if converged else 0.0
    if is_steady and not converged and mean > 0.0:
        rc = cs[S_RC] * target / mean
        if rc > cp[C_COMP_MAX]:
            rc = cp[C_COMP_MAX]
        elif rc < cp[C_COMP_MIN]:
            rc = cp[C_COMP_MIN]
        cs[S_RC] = rc
        cs[S_COMP_UPDATES] += 1.0
        cs[S_SKIP] = cp[C_COMP_SETTLE]
