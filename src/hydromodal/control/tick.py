"""The one loop body (DESIGN.md): acquisition -> safety -> generator -> compensator ->
PID -> output.

:func:`tick` is compiled once and used by the simulator's block loop, by the simulated
rig's block loop and, sample by sample, by the real-time runner that talks to
hardware: one implementation of the controller.

States (Appendix A-VI): CONFIGURE (no command, manifold closed, the reference tracks the
feedback) and CONTROL.  The reference also tracks the feedback in CONTROL while the
servovalve is off.  Closing the loop (CONTROL with the valve on) is bumpless: the
generator starts holding the measured position and ramps to the commanded offset; the
PID starts from rest with the target gains.  A trip latches, zeroes the command and
closes the manifold in the same tick, and forces CONFIGURE until it is reset.
"""

from __future__ import annotations

import math

from numba import njit

from hydromodal.control.acquisition import (
    clamp_conditioner,
    lowpass,
    position_to_volts,
    volts_to_position,
)
from hydromodal.control.compensator import compensate, reset_compensator
from hydromodal.control.generator import generate, generate_wave, reset_generator
from hydromodal.control.layout import (
    C_AMP_IN_MIN,
    C_AMP_OUT_MAX,
    C_AMP_OUT_MIN,
    C_COMP_ON,
    C_DT,
    C_ESTOP,
    C_GEN_AMP,
    C_GEN_KIND,
    C_KSA,
    C_MANIFOLD_ON,
    C_MODE,
    C_RESET_SEQ,
    C_SAFETY_ON,
    C_VALVE_ON,
    GEN_SINE,
    GEN_WAVE,
    S_ERR,
    S_FB,
    S_INIT,
    S_LAST_RAW_V,
    S_LOOP_CLOSED,
    S_MANIFOLD,
    S_MODE,
    S_RAW,
    S_RC,
    S_REF,
    S_RESET_SEEN,
    S_RUNNING,
    S_T,
    S_TRIP,
    S_TRIP_T,
    S_TRIP_V1,
    S_TRIP_V2,
    S_U,
)
from hydromodal.control.pid import follow_gains, pid_update, reset_pid, track
from hydromodal.control.safety import check, reset_monitors


@njit(cache=True, error_model="numpy")
def amplifier(u, cp):
    """Servo amplifier: command volts to valve current [A] (eq. 2.11), output clamped."""
    i = cp[C_AMP_OUT_MIN] + cp[C_KSA] * (u - cp[C_AMP_IN_MIN])
    if i > cp[C_AMP_OUT_MAX]:
        return cp[C_AMP_OUT_MAX]
    if i < cp[C_AMP_OUT_MIN]:
        return cp[C_AMP_OUT_MIN]
    return i


@njit(cache=True, error_model="numpy")
def tick(cs, cp, lvdt_v, supply_pa, cycle_s, estop_in=0.0, wave=None, valve_i=math.nan):
    """One controller cycle.

    Parameters
    ----------
    cs, cp
        Controller state and parameters (``hydromodal.control.layout``).
    lvdt_v
        Conditioner output [V] (NaN when the acquisition failed).
    supply_pa
        Supply pressure at the manifold [Pa].
    cycle_s
        Measured time since the previous cycle [s] (the loop-timing indicator).
    estop_in
        Hardware emergency-stop line (1.0 pressed), read with the other inputs.
    wave
        One period of the ``GEN_WAVE`` waveform (normalised, tick rate); callers that
        never play a waveform omit it and get a tick compiled without that branch.
    valve_i
        Measured servovalve current [A] (the amplifier's shunt); NaN when the rig does
        not measure it, and safety then supervises the current the command implies.

    Returns
    -------
    float
        Command to the servo amplifier [V]; the manifold output is ``cs[S_MANIFOLD]``.
    """
    first = cs[S_INIT] < 0.5
    if first:
        reset_compensator(cs, cp)
        cs[S_LAST_RAW_V] = math.nan
    # ---- acquisition ------------------------------------------------------------
    good = not math.isnan(lvdt_v)
    if good:
        v = clamp_conditioner(lvdt_v, cp)
    else:
        v = position_to_volts(cs[S_RAW], cp)  # hold the last good reading
    fb_v = lowpass(v, cs, cp, first)
    fb = volts_to_position(fb_v, cp)
    raw_x = volts_to_position(v, cp)
    # ---- state machine ------------------------------------------------------------
    if cp[C_RESET_SEQ] != cs[S_RESET_SEEN]:
        cs[S_RESET_SEEN] = cp[C_RESET_SEQ]
        if cp[C_ESTOP] < 0.5 and estop_in < 0.5:
            cs[S_TRIP] = 0.0
    want_control = cp[C_MODE] > 0.5 and cs[S_TRIP] == 0.0
    if want_control and cs[S_MODE] < 0.5:
        cs[S_MODE] = 1.0
        reset_monitors(cs)
    elif not want_control:
        cs[S_MODE] = 0.0
    control = cs[S_MODE] > 0.5
    closed = control and cp[C_VALVE_ON] > 0.5
    if closed and cs[S_LOOP_CLOSED] < 0.5:
        # the loop closes: start from the measured position, PID at rest, gains immediate
        cs[S_LOOP_CLOSED] = 1.0
        reset_generator(cs, fb)
        reset_compensator(cs, cp)
        reset_pid(cs)
        first = True
    elif not closed:
        cs[S_LOOP_CLOSED] = 0.0
    # ---- generator and compensator --------------------------------------------------
    if closed:
        amp = cp[C_GEN_AMP]
        if cp[C_GEN_KIND] == GEN_SINE and cp[C_COMP_ON] > 0.5:
            amp *= cs[S_RC]
        if wave is not None and cp[C_GEN_KIND] == GEN_WAVE:
            ref = generate_wave(cs, cp, amp, wave)
            phase, wrapped, steady = 0.0, False, False
        else:
            ref, phase, wrapped, steady = generate(cs, cp, amp)
        if cp[C_GEN_KIND] == GEN_SINE:
            compensate(cs, cp, raw_x, phase, wrapped, steady)
    else:
        ref = fb  # open loop: nothing generated (closing the loop resets the generator)
        cs[S_RUNNING] = 0.0
    # ---- PID ------------------------------------------------------------------------
    follow_gains(cs, cp, first)
    e_v = position_to_volts(ref, cp) - fb_v
    if closed:
        u = pid_update(cs, cp, e_v, fb_v, first)
    else:
        u = 0.0
        track(cs, cp, e_v, fb_v)
    # ---- safety -----------------------------------------------------------------------
    if cp[C_SAFETY_ON] > 0.5 and cs[S_TRIP] == 0.0:
        current = valve_i if not math.isnan(valve_i) else amplifier(u, cp)
        code, v1, v2 = check(cs, cp, lvdt_v, raw_x, fb, ref, u, current, supply_pa, cycle_s,
                             control, estop_in)
        if code != 0:
            cs[S_TRIP] = code
            cs[S_TRIP_T] = cs[S_T]
            cs[S_TRIP_V1] = v1
            cs[S_TRIP_V2] = v2
    if cs[S_TRIP] != 0.0:
        u = 0.0
        cs[S_MODE] = 0.0
        cs[S_LOOP_CLOSED] = 0.0
        reset_pid(cs)
    cs[S_MANIFOLD] = 1.0 if (cs[S_MODE] > 0.5 and cp[C_MANIFOLD_ON] > 0.5) else 0.0
    # ---- outputs ------------------------------------------------------------------------
    if good:
        cs[S_RAW] = raw_x
    cs[S_REF] = ref
    cs[S_FB] = fb
    cs[S_ERR] = ref - fb
    cs[S_U] = u
    cs[S_INIT] = 1.0
    cs[S_T] += cp[C_DT]
    return u
