"""PID of thesis eq. 2.2 in its standard (Kp, Ti, Td) form, discretised per tick.

``u = Kp (e + 1/Ti ∫e dt + Td de/dt)`` with

* derivative through a first-order filter of time constant ``Td / N`` (backward
  difference, Astrom & Hagglund), on the error (eq. 2.2) or on the measurement;
* integral by forward Euler with back-calculation anti-windup (tracking time
  ``Tt = sqrt(Ti Td)``, or ``Ti`` without derivative action); ``Ti = inf`` disables it;
* output clamped to the analog-output range;
* the gains used are the *active* ones in ``cs`` (``S_KP, S_TI, S_TD``), which the tick
  moves towards the targets in ``cp`` (bumpless changes, :func:`follow_gains`); with
  ``Ti = inf`` a remaining integral term bleeds out over the same time constant.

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
    C_GAIN_TAU,
    C_KP,
    C_N,
    C_TD,
    C_TI,
    S_D,
    S_DX_PREV,
    S_I,
    S_KP,
    S_TD,
    S_TI,
)


@njit(cache=True, error_model="numpy")
def follow_gains(cs, cp, immediate):
    """Move the active gains towards the targets (first order, ``C_GAIN_TAU``)."""
    tau = cp[C_GAIN_TAU]
    if immediate or tau <= 0.0:
        cs[S_KP] = cp[C_KP]
        cs[S_TI] = cp[C_TI]
        cs[S_TD] = cp[C_TD]
        return
    a = cp[C_DT] / (tau + cp[C_DT])
    cs[S_KP] += a * (cp[C_KP] - cs[S_KP])
    cs[S_TD] += a * (cp[C_TD] - cs[S_TD])
    # Ti acts through 1/Ti: blend the reciprocal so that inf is reachable.
    inv_t = 0.0 if math.isinf(cp[C_TI]) else 1.0 / cp[C_TI]
    inv_a = 0.0 if math.isinf(cs[S_TI]) else 1.0 / cs[S_TI]
    inv = inv_a + a * (inv_t - inv_a)
    if inv_t == 0.0 and inv < 1e-6:  # Ti beyond 1e6 s: no integral action
        inv = 0.0
    cs[S_TI] = math.inf if inv == 0.0 else 1.0 / inv


@njit(cache=True, error_model="numpy")
def track(cs, cp, e, y):
    """While no command is sent (valve off, CONFIGURE): memories at rest, and the
    derivative input kept current so that switching on does not kick."""
    cs[S_I] = 0.0
    cs[S_D] = 0.0
    cs[S_DX_PREV] = -y if cp[C_D_ON_MEAS] > 0.5 else e


@njit(cache=True, error_model="numpy")
def reset_pid(cs):
    """Clear integral and derivative memories (valve off, CONFIGURE)."""
    cs[S_I] = 0.0
    cs[S_D] = 0.0


@njit(cache=True, error_model="numpy")
def pid_update(cs, cp, e, y, first):
    """One PID step on error ``e`` and measurement ``y`` [V]; returns the clamped command."""
    kp = cs[S_KP]
    ti = cs[S_TI]
    td = cs[S_TD]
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
    if math.isinf(cp[C_TI]):
        # integral action switched off: the remaining term bleeds out (bumpless)
        if cs[S_I] != 0.0:
            tau = cp[C_GAIN_TAU]
            cs[S_I] *= 1.0 - dt / (tau + dt) if tau > 0.0 else 0.0
    elif not math.isinf(ti):
        tt = math.sqrt(ti * td) if td > 0.0 else ti
        cs[S_I] += kp * dt / ti * e + dt / tt * (u - v)
        if cs[S_I] > hi:
            cs[S_I] = hi
        elif cs[S_I] < lo:
            cs[S_I] = lo
    return u
