"""PID of thesis eq. 2.2 in its standard (Kp, Ti, Td) form, discretised per tick.

``u = Kp (e + 1/Ti ∫e dt + Td de/dt)`` with

* derivative through a first-order filter of time constant ``Td / N`` (backward
  difference, Astrom & Hagglund), on the error (eq. 2.2) or on the measurement;
* integral by forward Euler with back-calculation anti-windup (tracking time
  ``Tt = sqrt(Ti Td)``, or ``Ti`` without derivative action); ``Ti = inf`` disables it;
* output clamped to the analog-output range.

Everything is in volts: the thesis's PID is voltage in, voltage out (§2.3.1).
"""

from __future__ import annotations

import math

from numba import njit

from hydromodal.control.layout import (
    C_AO_MAX,
    C_AO_MIN,
    C_D_ON_MEAS,
    C_DT,
    C_KP,
    C_N,
    C_TD,
    C_TI,
    S_D,
    S_DX_PREV,
    S_I,
)


@njit(cache=True)
def pid_update(cs, cp, e, y, first):
    """One PID step on error ``e`` and measurement ``y`` [V]; returns the clamped command."""
    kp = cp[C_KP]
    ti = cp[C_TI]
    td = cp[C_TD]
    dt = cp[C_DT]
    p_term = kp * e
    # Derivative, filtered: D = Tf/(Tf+h) D + Kp Td/(Tf+h) (x - x_prev)
    x = -y if cp[C_D_ON_MEAS] > 0.5 else e
    if first:
        cs[S_DX_PREV] = x
    if td > 0.0:
        tf = td / cp[C_N]
        cs[S_D] = tf / (tf + dt) * cs[S_D] + kp * td / (tf + dt) * (x - cs[S_DX_PREV])
    else:
        cs[S_D] = 0.0
    cs[S_DX_PREV] = x
    v = p_term + cs[S_I] + cs[S_D]
    u = v
    lo = cp[C_AO_MIN]
    hi = cp[C_AO_MAX]
    if u > hi:
        u = hi
    elif u < lo:
        u = lo
    if not math.isinf(ti):
        tt = math.sqrt(ti * td) if td > 0.0 else ti
        cs[S_I] += kp * dt / ti * e + dt / tt * (u - v)
        if cs[S_I] > hi:
            cs[S_I] = hi
        elif cs[S_I] < lo:
            cs[S_I] = lo
    return u
