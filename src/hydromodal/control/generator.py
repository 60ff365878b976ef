"""Signal generator: hold, step and sine references in metres (§2.3.1, Fig. A-V.1).

* Sine: ``r = offset + s5(p) * A_act * sin(phi)`` with its own phase accumulator, so a
  frequency change never steps the reference.  It starts at phase ``phase0`` (0 but in
  a lockstep group's phased sines, issue 22) and fades in over
  ``fade_cycles`` whole cycles; a stop waits for the next cycle boundary and fades out
  over as many cycles.  The envelope ``s5`` is the quintic smoothstep, so reference,
  velocity and acceleration are continuous at start and stop.
* Amplitude changes (the user's or the compensator's R_c) ramp over one cycle, offset
  changes at ``offset_rate`` (at least 0.1 s), both with the same smoothstep.
* Wave: ``r = offset + s5(env) * A * w(phase)`` with ``w`` one period of a normalised
  waveform (peak 1) sampled at the tick rate and read with linear interpolation; the
  envelope fades in over ``fade_cycles`` *seconds* and, on stop, fades out at once over
  as long (a period may last a minute: whole periods would be far too slow).
* Step: offset + amplitude from ``t0`` on while the signal runs.  With
  ``step_rise`` > 0 (the runtime) it rises and, on stop, falls along the quintic
  smoothstep over that time, chosen so its peak acceleration is the configured maximum;
  0 (the thesis's simulation runs) is a true step.
* The reference is clamped to ``[ref_min, ref_max]``: a command never leaves the
  stroke.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

#: generator kinds (``cp.gen.kind``); ``GEN_WAVE`` plays one period of a waveform table
#: (the ``wave`` argument of the tick, ``freq`` = 1 / period) -- the broadband multisine
#: survey of ``ema``
GEN_HOLD, GEN_STEP, GEN_SINE, GEN_WAVE = 0, 1, 2, 3

#: envelope fade (``cs.gen.fade``): none, fading in, fading out, out at the next cycle end
FADE_NONE, FADE_IN, FADE_OUT, FADE_PENDING_OUT = 0, 1, -1, -2

GEN_PARAMS = np.dtype([
    ("kind", np.int8),  # GEN_HOLD, GEN_STEP, GEN_SINE or GEN_WAVE
    ("run", np.bool_),  # run the signal; False stops it (sine fades out over whole cycles)
    ("amp", np.float64),  # target amplitude [m] (before compensation)
    ("freq", np.float64),  # [Hz]
    ("offset", np.float64),  # target offset [m]
    ("t0", np.float64),  # step time [s] (simulation)
    ("fade_cycles", np.float64),  # sine fade-in/out in cycles (0 = abrupt, as the thesis)
    ("offset_rate", np.float64),  # offset ramp speed [m/s]
    ("ref_min", np.float64),  # reference limits [m] (inside the soft stroke limits)
    ("ref_max", np.float64),
    ("step_rise", np.float64),  # rise time of a shaped step [s] (0: a true step)
    ("phase0", np.float64),  # start phase of a sine or wave [rad] in [0, 2 pi) (issue 22)
], align=True)

#: a smoothstep ramp of ``value`` from ``start`` to ``target``, ``progress`` 0..1
RAMP = np.dtype([
    ("start", np.float64),
    ("target", np.float64),
    ("progress", np.float64),
    ("value", np.float64),
], align=True)

GEN_STATE = np.dtype([
    ("running", np.bool_),  # a signal is being generated
    ("fade", np.int8),  # FADE_NONE, FADE_IN, FADE_OUT or FADE_PENDING_OUT
    ("cycles", np.int64),  # whole cycles completed at full envelope
    ("phase", np.float64),  # sine phase [rad]
    ("env", np.float64),  # envelope 0..1
    ("amp", RAMP),  # active amplitude (incl. R_c) [m]
    ("off", RAMP),  # active offset [m] ...
    ("off_dur", np.float64),  # ... and the duration of its ramp [s]
    ("step", RAMP),  # shaped step level 0..1
], align=True)

TWO_PI = 2.0 * math.pi



@njit(cache=True, inline="always", error_model="numpy")
def smoothstep5(t):
    """Quintic smoothstep: 0 -> 1 with zero slope and curvature at both ends."""
    if t <= 0.0:
        return 0.0
    if t >= 1.0:
        return 1.0
    return t * t * t * (10.0 + t * (-15.0 + 6.0 * t))


@njit(cache=True, error_model="numpy")
def reset_generator(g, offset):
    """Stop the generator ``g = cs.gen`` and hold ``offset`` (on entering CONTROL:
    bumpless)."""
    g.running = False
    g.env = 0.0
    g.fade = FADE_NONE
    g.phase = 0.0
    g.cycles = 0
    _hold(g.off, offset)
    g.off_dur = 0.0
    _hold(g.step, 0.0)


@njit(cache=True, inline="always", error_model="numpy")
def _hold(r, value):
    """A ramp at rest on ``value``."""
    r.start = value
    r.target = value
    r.progress = 1.0
    r.value = value


@njit(cache=True, inline="always", error_model="numpy")
def _clamp(ref, p):
    """The reference inside ``[ref_min, ref_max]``: a command never leaves the stroke."""
    if ref > p.ref_max:
        return p.ref_max
    if ref < p.ref_min:
        return p.ref_min
    return ref


@njit(cache=True, inline="always", error_model="numpy")
def _ramp(r, target, dtau):
    """Smoothstep ramp ``r`` to ``target``: restarted from the present value when the
    target changes, its progress (0..1) advancing ``dtau`` a tick."""
    if target != r.target:
        r.start = r.value
        r.target = target
        r.progress = 0.0
    if r.progress < 1.0:
        r.progress += dtau
        r.value = r.start + (r.target - r.start) * smoothstep5(r.progress)
    else:
        r.value = r.target
    return r.value


@njit(cache=True, inline="always", error_model="numpy")
def _start(g, nf, phase0):
    """A sine or wave starts: at ``phase0`` (0 unless a lockstep group sets the phases
    of its exciters' sines, issue 22), envelope fading in (at once when ``nf`` is 0)."""
    g.running = True
    g.phase = phase0
    g.cycles = 0
    g.env = 0.0 if nf > 0.0 else 1.0
    g.fade = FADE_IN if nf > 0.0 else FADE_NONE


@njit(cache=True, inline="always", error_model="numpy")
def _fade(g, step):
    """Envelope one tick on: up to 1 while fading in, down while fading out."""
    if g.fade == FADE_IN:
        g.env += step
        if g.env >= 1.0:
            g.env = 1.0
            g.fade = FADE_NONE
    elif g.fade == FADE_OUT:
        g.env -= step


@njit(cache=True, error_model="numpy")
def _offset(g, p, dt):
    o = g.off
    target = p.offset
    if target != o.target:
        o.start = o.value
        o.target = target
        o.progress = 0.0
        rate = p.offset_rate
        dur = abs(target - o.value) / rate if rate > 0.0 else 0.0
        g.off_dur = dur if dur > 0.1 else 0.1
    if o.progress < 1.0 and g.off_dur > 0.0:
        o.progress += dt / g.off_dur
        o.value = o.start + (o.target - o.start) * smoothstep5(o.progress)
    else:
        o.value = o.target
    return o.value


@njit(cache=True, error_model="numpy")
def generate(g, p, dt, t, amplitude):
    """Reference [m] for this tick (state ``g = cs.gen``, settings ``p = cp.gen``, tick
    period ``dt``, controller time ``t``); ``amplitude`` is the target times R_c (if
    applied).

    Returns ``(ref, phase, wrapped, steady)``: the sine phase used for this sample,
    whether a cycle ended with it, and whether the sine ran at full envelope with no
    ramp in progress (what the compensator may average).
    """
    kind = p.kind
    run = p.run
    if (kind == GEN_SINE and run and g.running and g.fade == FADE_NONE
            and g.env >= 1.0 and g.amp.progress >= 1.0 and g.off.progress >= 1.0
            and amplitude == g.amp.target and p.offset == g.off.target):
        # steady sine, nothing ramping: the common case, kept short
        phase = g.phase
        ref = g.off.value + g.amp.value * math.sin(phase)
        ph = phase + TWO_PI * p.freq * dt
        wrapped = ph >= TWO_PI
        if wrapped:
            ph -= TWO_PI
            g.cycles += 1
        g.phase = ph
        return _clamp(ref, p), phase, wrapped, True
    off = _offset(g, p, dt)
    ref = off
    phase = 0.0
    wrapped = False
    steady = False
    if kind == GEN_SINE:
        f = p.freq
        nf = p.fade_cycles
        if run and not g.running:
            _start(g, nf, p.phase0)
            _hold(g.amp, amplitude)
        if g.running:
            if not run and g.fade >= FADE_NONE:
                g.fade = FADE_PENDING_OUT
            _ramp(g.amp, amplitude, f * dt)
            phase = g.phase
            env = smoothstep5(g.env)
            ref = off + env * g.amp.value * math.sin(phase)
            steady = (g.fade == FADE_NONE and g.env >= 1.0 and g.amp.progress >= 1.0
                      and g.off.progress >= 1.0)
            # advance
            _fade(g, f * dt / nf if nf > 0.0 else 1.0)
            ph = phase + TWO_PI * f * dt
            if ph >= TWO_PI:
                ph -= TWO_PI
                wrapped = True
                if steady:
                    g.cycles += 1
                if g.fade == FADE_PENDING_OUT:
                    g.fade = FADE_OUT if nf > 0.0 else FADE_NONE
                    if nf <= 0.0:
                        g.env = 0.0
            g.phase = ph
            if g.fade == FADE_OUT and g.env <= 0.0 or (nf <= 0.0 and not run and g.env <= 0.0):
                g.env = 0.0
                g.fade = FADE_NONE
                g.running = False
    elif kind == GEN_STEP:
        on = run and t >= p.t0 - 0.5 * dt
        rise = p.step_rise
        if rise <= 0.0:  # a true step (the thesis's §2.3 runs)
            g.running = run
            if on:
                ref = off + amplitude
        else:
            # shaped to the limits: quintic smoothstep up on start, down on stop
            _ramp(g.step, 1.0 if on else 0.0, dt / rise)
            g.running = run or g.step.value > 0.0
            ref = off + amplitude * g.step.value
    return _clamp(ref, p), phase, wrapped, steady


@njit(cache=True, error_model="numpy")
def generate_wave(g, p, dt, amplitude, wave):
    """Reference [m] of a periodic waveform table (``GEN_WAVE``); see the module notes."""
    run = p.run
    nf = p.fade_cycles
    f = p.freq
    off = _offset(g, p, dt)
    n = wave.size
    if n == 0 or f <= 0.0:
        g.running = False
        return off
    if run and not g.running:
        _start(g, nf, p.phase0)
    if not g.running:
        return off
    if not run and g.fade >= FADE_NONE:
        g.fade = FADE_OUT
    pos = g.phase / TWO_PI * n
    k = int(pos)
    frac = pos - k
    k = k % n
    w = wave[k] + frac * (wave[(k + 1) % n] - wave[k])
    ref = off + smoothstep5(g.env) * amplitude * w
    g.amp.value = amplitude
    _fade(g, dt / nf if nf > 0.0 else 1.0)
    if g.fade == FADE_OUT and g.env <= 0.0:  # faded out
        g.env = 0.0
        g.fade = FADE_NONE
        g.running = False
    ph = g.phase + TWO_PI * f * dt
    if ph >= TWO_PI:
        ph -= TWO_PI
        if g.fade == FADE_NONE and g.env >= 1.0:
            g.cycles += 1
    g.phase = ph
    return _clamp(ref, p)
