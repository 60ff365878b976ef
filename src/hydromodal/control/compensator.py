"""Amplitude compensator of eq. 2.23, online, over whole cycles (Fig. A-V.2).

Each whole cycle of the running sine, the raw LVDT position is fitted by least squares
to ``d + a sin(phi) + b cos(phi)`` with the generator's own phase, which is exact
whatever the number of samples per cycle.  ``H_res = hypot(a, b)``.  After
``settle`` cycles, ``cycles`` cycles are averaged; when their spread is
below ``steady_tol`` the ratio is updated ``R_c <- clamp(R_c * A / H_res)``
(eq. 2.23 applied to the amplitude the generator already uses, i.e. the fixed-point
iteration of ``H_res = G A R_c``).  Any fade, ramp or change freezes it.

Settings ``cp.comp`` (:data:`COMP_PARAMS`), memories ``cs.comp`` (:data:`COMP_STATE`).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

COMP_PARAMS = np.dtype([
    ("on", np.bool_),  # amplitude compensator switch
    ("rc_min", np.float64),  # R_c clamp (thesis: 0.9 .. 1.1)
    ("rc_max", np.float64),
    ("cycles", np.int64),  # cycles averaged per update
    ("settle", np.int64),  # cycles skipped after an update or a change
    ("steady_tol", np.float64),  # relative spread of the averaged cycles that is steady
    ("conv_tol", np.float64),  # |A - H_res| / A below which it reports convergence
    ("reset_seq", np.int64),  # a reset: incremented by the slow side (an event)
], align=True)

#: per-cycle least-squares sums of the raw feedback y against sin and cos of the phase
CYCLE_SUMS = np.dtype([
    ("n", np.float64), ("y", np.float64), ("s", np.float64), ("c", np.float64),
    ("ss", np.float64), ("cc", np.float64), ("sc", np.float64), ("ys", np.float64),
    ("yc", np.float64),
], align=True)

COMP_STATE = np.dtype([
    ("rc", np.float64),  # compensation ratio R_c (eq. 2.23)
    ("reset_seen", np.int64),
    ("sums", CYCLE_SUMS),
    ("h_res", np.float64),  # last whole-cycle response amplitude [m]
    ("h_static", np.float64),  # last whole-cycle static value [m]
    ("avg_sum", np.float64),  # sum / min / max of H_res over the cycles being averaged
    ("avg_min", np.float64),
    ("avg_max", np.float64),
    ("avg_n", np.int64),
    ("skip", np.int64),  # cycles still to skip
    ("updates", np.int64),
    ("converged", np.bool_),
    ("err", np.float64),  # last averaged (A - H_res) / A
], align=True)


@njit(cache=True, error_model="numpy")
def _clear_cycle(c):
    m = c.sums
    m.n = 0.0
    m.y = 0.0
    m.s = 0.0
    m.c = 0.0
    m.ss = 0.0
    m.cc = 0.0
    m.sc = 0.0
    m.ys = 0.0
    m.yc = 0.0


@njit(cache=True, error_model="numpy")
def _clear_average(c):
    c.avg_sum = 0.0
    c.avg_n = 0
    c.avg_min = math.inf
    c.avg_max = -math.inf


@njit(cache=True, error_model="numpy")
def reset_compensator(c, p):
    """R_c back to 1, everything forgotten (a new mode); ``c = cs.comp``, ``p = cp.comp``."""
    c.rc = 1.0
    c.updates = 0
    c.converged = False
    c.err = math.nan
    c.h_res = math.nan
    c.h_static = math.nan
    c.skip = p.settle
    _clear_cycle(c)
    _clear_average(c)


@njit(cache=True, error_model="numpy")
def _fit_cycle(m):
    """Solve the 3x3 normal equations of d + a sin + b cos (Cramer's rule)."""
    n, sy, ss, sc = m.n, m.y, m.s, m.c
    sss, scc, ssc, sys_, syc = m.ss, m.cc, m.sc, m.ys, m.yc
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
def compensate(c, p, target, y, phase, wrapped, steady):
    """Feed one sample of the raw feedback ``y`` [m]; update R_c at cycle ends.

    ``c = cs.comp``, ``p = cp.comp``, ``target`` the generator's target amplitude [m].
    """
    if p.reset_seq != c.reset_seen:
        c.reset_seen = p.reset_seq
        reset_compensator(c, p)
    m = c.sums
    if not steady or not p.on:
        # switched off or not steady: nothing is estimated (and the per-tick correlation
        # is not paid for); the next estimate starts after the settling cycles
        if m.n != 0.0 or c.avg_n != 0:
            _clear_cycle(c)
            _clear_average(c)
        c.converged = False
        if c.skip < p.settle:
            c.skip = p.settle
        return
    s = math.sin(phase)
    co = math.cos(phase)
    m.n += 1.0
    m.y += y
    m.s += s
    m.c += co
    m.ss += s * s
    m.cc += co * co
    m.sc += s * co
    m.ys += y * s
    m.yc += y * co
    if not wrapped:
        return
    static, h = _fit_cycle(m)
    _clear_cycle(c)
    c.h_res = h
    c.h_static = static
    if c.skip > 0:
        c.skip -= 1
        return
    c.avg_sum += h
    c.avg_n += 1
    if h < c.avg_min:
        c.avg_min = h
    if h > c.avg_max:
        c.avg_max = h
    if c.avg_n < p.cycles:
        return
    mean = c.avg_sum / c.avg_n
    spread = (c.avg_max - c.avg_min) / mean if mean > 0.0 else math.inf
    _clear_average(c)
    err = (target - mean) / target
    c.err = err
    is_steady = spread <= p.steady_tol
    converged = abs(err) <= p.conv_tol and is_steady
    c.converged = converged
    if is_steady and not converged and mean > 0.0:
        rc = c.rc * target / mean
        if rc > p.rc_max:
            rc = p.rc_max
        elif rc < p.rc_min:
            rc = p.rc_min
        c.rc = rc
        c.updates += 1
        c.skip = p.settle
