"""The one loop body (docs/architecture.md): acquisition -> safety -> generator -> compensator ->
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

The tick's own settings and memories are the top-level fields of the controller's
records (:data:`TICK_PARAM_FIELDS`, :data:`TICK_STATE_FIELDS`); each component's are a
nested record (``cp.pid``, ``cs.gen`` ...), see :mod:`hydromodal.control.records`.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from hydromodal.control.acquisition import (
    clamp_conditioner,
    lowpass,
    position_to_volts,
    volts_to_position,
)
from hydromodal.control.compensator import compensate, reset_compensator
from hydromodal.control.generator import (
    GEN_SINE,
    GEN_WAVE,
    generate,
    generate_wave,
    reset_generator,
)
from hydromodal.control.pid import follow_gains, pid_update, reset_pid, track
from hydromodal.control.safety import TRIP_GROUP, TRIP_NONE, check, reset_monitors

#: controller modes (``cp.mode`` requested, ``cs.mode`` active), Appendix A-VI
CONFIGURE, CONTROL = 0, 1

#: the servo amplifier (eq. 2.11)
AMP_PARAMS = np.dtype([
    ("ksa", np.float64),  # gain [A/V]
    ("in_min", np.float64),  # input range start [V]
    ("out_min", np.float64),  # output range [A]
    ("out_max", np.float64),
], align=True)

TICK_PARAM_FIELDS = [
    ("dt", np.float64),  # tick period [s]
    ("mode", np.int8),  # requested state: CONFIGURE or CONTROL
    ("valve_on", np.bool_),  # servovalve switch
    ("manifold_on", np.bool_),  # manifold switch
    ("amp", AMP_PARAMS),
]

TICK_STATE_FIELDS = [
    ("t", np.float64),  # controller time [s]
    ("init", np.bool_),  # False before the first tick
    ("mode", np.int8),  # active state: CONFIGURE or CONTROL
    ("manifold", np.bool_),  # manifold output
    ("loop_closed", np.bool_),  # CONTROL with the servovalve on (the loop is closed)
    ("ref", np.float64),  # reference [m]
    ("fb", np.float64),  # feedback (filtered) [m]
    ("err", np.float64),  # error [m]
    ("u", np.float64),  # command [V]
    ("raw", np.float64),  # unfiltered feedback [m]
]


@njit(cache=True, error_model="numpy")
def amplifier(u, a):
    """Servo amplifier: command volts to valve current [A] (eq. 2.11), output clamped;
    ``a`` is an :data:`AMP_PARAMS` record: the controller's ``cp.amp`` and the twin's
    amplifier truth (``rig.rp.amp``) alike."""
    i = a.out_min + a.ksa * (u - a.in_min)
    if i > a.out_max:
        return a.out_max
    if i < a.out_min:
        return a.out_min
    return i


@njit(cache=True, error_model="numpy")
def tick(cs, cp, lvdt_v, supply_pa, cycle_s, estop_in=False, wave=None, valve_i=math.nan):
    """One controller cycle.

    Parameters
    ----------
    cs, cp
        Controller state and parameters (records, :mod:`hydromodal.control.records`).
    lvdt_v
        Conditioner output [V] (NaN when the acquisition failed).
    supply_pa
        Supply pressure at the manifold [Pa].
    cycle_s
        Measured time since the previous cycle [s] (the loop-timing indicator).
    estop_in
        Hardware emergency-stop line (True: pressed), read with the other inputs.
    wave
        One period of the ``GEN_WAVE`` waveform (normalised, tick rate); callers that
        never play a waveform omit it and get a tick compiled without that branch.
    valve_i
        Measured servovalve current [A] (the amplifier's shunt); NaN when the rig does
        not measure it, and safety then supervises the current the command implies.

    Returns
    -------
    float
        Command to the servo amplifier [V]; the manifold output is ``cs.manifold``.
    """
    first = not cs.init
    if first:
        reset_compensator(cs.comp, cp.comp)
        cs.safety.last_raw_v = math.nan
    # ---- acquisition ------------------------------------------------------------
    good = not math.isnan(lvdt_v)
    v = clamp_conditioner(lvdt_v, cp.acq) if good else position_to_volts(cs.raw, cp.acq)
    fb_v = lowpass(v, cs, cp, first)
    fb = volts_to_position(fb_v, cp.acq)
    raw_x = volts_to_position(v, cp.acq)
    # ---- state machine ------------------------------------------------------------
    sf = cs.safety  # the trip latch
    if cp.safety.reset_seq != sf.reset_seen:
        sf.reset_seen = cp.safety.reset_seq
        if not cp.safety.estop and not estop_in:
            sf.trip = TRIP_NONE
    want_control = cp.mode == CONTROL and sf.trip == TRIP_NONE
    if want_control and cs.mode != CONTROL:
        cs.mode = CONTROL
        reset_monitors(cs.safety)
    elif not want_control:
        cs.mode = CONFIGURE
    control = cs.mode == CONTROL
    closed = control and cp.valve_on
    if closed and not cs.loop_closed:
        # the loop closes: start from the measured position, PID at rest, gains immediate
        cs.loop_closed = True
        reset_generator(cs.gen, fb)
        reset_compensator(cs.comp, cp.comp)
        reset_pid(cs.pid)
        first = True
    elif not closed:
        cs.loop_closed = False
    # ---- generator and compensator --------------------------------------------------
    g = cp.gen
    if closed:
        amp = g.amp * cs.comp.rc if g.kind == GEN_SINE and cp.comp.on else g.amp
        if wave is not None and g.kind == GEN_WAVE:
            ref = generate_wave(cs.gen, g, cp.dt, amp, wave)
            phase, wrapped, steady = 0.0, False, False
        else:
            ref, phase, wrapped, steady = generate(cs.gen, g, cp.dt, cs.t, amp)
        if g.kind == GEN_SINE:
            compensate(cs.comp, cp.comp, g.amp, raw_x, phase, wrapped, steady)
    else:
        ref = fb  # open loop: nothing generated (closing the loop resets the generator)
        cs.gen.running = False
    # ---- PID ------------------------------------------------------------------------
    follow_gains(cs.pid, cp.pid, cp.dt, first)
    e_v = position_to_volts(ref, cp.acq) - fb_v
    if closed:
        u = pid_update(cs.pid, cp.pid, cp.dt, e_v, fb_v, first)
    else:
        u = 0.0
        track(cs.pid, cp.pid, e_v, fb_v)
    # ---- safety -----------------------------------------------------------------------
    if cp.safety.on and sf.trip == TRIP_NONE:
        current = valve_i if not math.isnan(valve_i) else amplifier(u, cp.amp)
        code, v1, v2 = check(cs, cp, lvdt_v, raw_x, fb, ref, u, current, supply_pa, cycle_s,
                             control, estop_in)
        if code != TRIP_NONE:
            sf.trip = code
            sf.trip_t = cs.t
            sf.trip_v1 = v1
            sf.trip_v2 = v2
    if sf.trip != TRIP_NONE:
        u = 0.0
        cs.mode = CONFIGURE
        cs.loop_closed = False
        reset_pid(cs.pid)
    cs.manifold = cs.mode == CONTROL and cp.manifold_on
    # ---- outputs ------------------------------------------------------------------------
    if good:
        cs.raw = raw_x
    cs.ref = ref
    cs.fb = fb
    cs.err = ref - fb
    cs.u = u
    cs.init = True
    cs.t += cp.dt
    return u


@njit(cache=True, error_model="numpy")
def group_trip(css):
    """Shared safety of a lockstep group (issue 22, docs/model-notes.md §41): when one
    exciter's trip is latched, latch :data:`~hydromodal.control.safety.TRIP_GROUP` on
    every other one, in the same tick.

    ``css`` are the group's controller states (an ``(N,)`` array of ``cs`` rows), each
    just ticked for this sample and before any output reaches an amplifier.  An exciter
    latched here gets what its own trip would have given it: command 0 V, CONFIGURE,
    the loop open, the PID at rest and the manifold closed; ``trip_t`` is the tripping
    exciter's, ``trip_v1`` its number (1-based) and ``trip_v2`` its trip code.  While
    the first exciter (in order) with a trip of its own stays latched no other exciter
    can stay in CONTROL.  Returns that exciter's index, -1 when none has tripped.
    """
    src = -1
    for k in range(css.shape[0]):
        code = css[k].safety.trip
        if code != TRIP_NONE and code != TRIP_GROUP:
            src = k
            break
    if src < 0:
        return -1
    s0 = css[src].safety
    for k in range(css.shape[0]):
        cs = css[k]
        sf = cs.safety
        if sf.trip == TRIP_NONE:
            sf.trip = TRIP_GROUP
            sf.trip_t = s0.trip_t
            sf.trip_v1 = src + 1.0
            sf.trip_v2 = float(s0.trip)
            cs.u = 0.0
            cs.mode = CONFIGURE
            cs.loop_closed = False
            reset_pid(cs.pid)
            cs.manifold = False
    return src
