"""PID of thesis eq. 2.2 in its standard (Kp, Ti, Td) form, discretised per tick.

``u = Kp (e + 1/Ti ∫e dt + Td de/dt)`` with

* derivative through a first-order filter of time constant ``Td / N`` (backward
  difference, Astrom & Hagglund), on the error (eq. 2.2) or on the measurement;
* integral by forward Euler with back-calculation anti-windup (tracking time
  ``Tt = sqrt(Ti Td)``, or ``Ti`` without derivative action); ``Ti = inf`` disables it;
* output clamped to the analog-output range;
* the gains used are the *active* ones in ``cs.pid`` (``kp, ti, td``), which the tick
  moves towards the targets in ``cp.pid`` (bumpless changes, :func:`follow_gains`); with
  ``Ti = inf`` a remaining integral term bleeds out over the same time constant.

Everything is in volts: the thesis's PID is voltage in, voltage out (§2.3.1).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

PID_PARAMS = np.dtype([
    ("kp", np.float64),  # target gains; the active ones follow them smoothly (bumpless)
    ("ti", np.float64),  # [s], inf = no integral action
    ("td", np.float64),  # [s]
    ("n", np.float64),  # derivative filter factor
    ("d_on_meas", np.bool_),  # derivative on the measurement (else on the error, eq. 2.2)
    ("gain_tau", np.float64),  # time constant of the gain transition [s] (0 = immediate)
    ("u_min", np.float64),  # output clamp [V]: the analog output range
    ("u_max", np.float64),
], align=True)

PID_STATE = np.dtype([
    ("kp", np.float64),  # active gains
    ("ti", np.float64),
    ("td", np.float64),
    ("integral", np.float64),  # integral term [V]
    ("d", np.float64),  # filtered derivative term [V]
    ("dx_prev", np.float64),  # previous derivative input [V]
], align=True)


@njit(cache=True, error_model="numpy")
def follow_gains(s, p, dt, immediate):
    """Move the active gains ``s = cs.pid`` towards the targets ``p = cp.pid`` (first
    order, ``p.gain_tau``)."""
    tau = p.gain_tau
    if immediate or tau <= 0.0:
        s.kp = p.kp
        s.ti = p.ti
        s.td = p.td
        return
    a = dt / (tau + dt)
    s.kp += a * (p.kp - s.kp)
    s.td += a * (p.td - s.td)
    # Ti acts through 1/Ti: blend the reciprocal so that inf is reachable.
    inv_t = 0.0 if math.isinf(p.ti) else 1.0 / p.ti
    inv_a = 0.0 if math.isinf(s.ti) else 1.0 / s.ti
    inv = inv_a + a * (inv_t - inv_a)
    if inv_t == 0.0 and inv < 1e-6:  # Ti beyond 1e6 s: no integral action
        inv = 0.0
    s.ti = math.inf if inv == 0.0 else 1.0 / inv


@njit(cache=True, error_model="numpy")
def track(s, p, e, y):
    """While no command is sent (valve off, CONFIGURE): memories at rest, and the
    derivative input kept current so that switching on does not kick."""
    s.integral = 0.0
    s.d = 0.0
    s.dx_prev = -y if p.d_on_meas else e


@njit(cache=True, error_model="numpy")
def reset_pid(s):
    """Clear integral and derivative memories (valve off, CONFIGURE)."""
    s.integral = 0.0
    s.d = 0.0


@njit(cache=True, error_model="numpy")
def pid_update(s, p, dt, e, y, first):
    """One PID step on error ``e`` and measurement ``y`` [V] with state ``s = cs.pid``,
    settings ``p = cp.pid`` and tick period ``dt``; returns the clamped command."""
    kp = s.kp
    ti = s.ti
    td = s.td
    p_term = kp * e
    # Derivative, filtered: D = Tf/(Tf+h) D + Kp Td/(Tf+h) (x - x_prev)
    x = -y if p.d_on_meas else e
    if first:
        s.dx_prev = x
    if td > 0.0:
        tf = td / p.n
        s.d = tf / (tf + dt) * s.d + kp * td / (tf + dt) * (x - s.dx_prev)
    else:
        s.d = 0.0
    s.dx_prev = x
    v = p_term + s.integral + s.d
    u = v
    lo = p.u_min
    hi = p.u_max
    if u > hi:
        u = hi
    elif u < lo:
        u = lo
    if math.isinf(p.ti):
        # integral action switched off: the remaining term bleeds out (bumpless)
        if s.integral != 0.0:
            tau = p.gain_tau
            s.integral *= 1.0 - dt / (tau + dt) if tau > 0.0 else 0.0
    elif not math.isinf(ti):
        tt = math.sqrt(ti * td) if td > 0.0 else ti
        s.integral += kp * dt / ti * e + dt / tt * (u - v)
        if s.integral > hi:
            s.integral = hi
        elif s.integral < lo:
            s.integral = lo
    return u
