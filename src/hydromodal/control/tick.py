"""The one loop body (DESIGN.md): acquisition -> generator -> PID -> output.

:func:`tick` is compiled once and used by the simulator's block loop and, through the
rig interface, by the real-time runner: one implementation of the controller.
"""

from __future__ import annotations

from numba import njit

from hydromodal.control.acquisition import (
    clamp_conditioner,
    lowpass,
    position_to_volts,
    volts_to_position,
)
from hydromodal.control.generator import reference
from hydromodal.control.layout import (
    C_AMP_IN_MIN,
    C_AMP_OUT_MAX,
    C_AMP_OUT_MIN,
    C_DT,
    C_KSA,
    S_ERR,
    S_FB,
    S_INIT,
    S_RAW,
    S_REF,
    S_T,
    S_U,
)
from hydromodal.control.pid import pid_update


@njit(cache=True)
def tick(cs, cp, lvdt_v):
    """One controller cycle on an LVDT reading [V]; returns the command [V]."""
    first = cs[S_INIT] < 0.5
    v = clamp_conditioner(lvdt_v, cp)
    fb_v = lowpass(v, cs, cp, first)
    ref = reference(cs, cp)
    ref_v = position_to_volts(ref, cp)
    e_v = ref_v - fb_v
    u = pid_update(cs, cp, e_v, fb_v, first)
    fb = volts_to_position(fb_v, cp)
    cs[S_RAW] = volts_to_position(v, cp)
    cs[S_REF] = ref
    cs[S_FB] = fb
    cs[S_ERR] = ref - fb
    cs[S_U] = u
    cs[S_INIT] = 1.0
    cs[S_T] += cp[C_DT]
    return u


@njit(cache=True)
def amplifier(u, cp):
    """Servo amplifier: command volts to valve current [A] (eq. 2.11), output clamped."""
    i = cp[C_AMP_OUT_MIN] + cp[C_KSA] * (u - cp[C_AMP_IN_MIN])
    if i > cp[C_AMP_OUT_MAX]:
        return cp[C_AMP_OUT_MAX]
    if i < cp[C_AMP_OUT_MIN]:
        return cp[C_AMP_OUT_MIN]
    return i
