"""Signal generator: hold, step and sine references in metres (§2.3.1, Fig. A-V.1).

* Sine: ``r = offset + s5(p) * A_act * sin(phi)`` with its own phase accumulator, so a
  frequency change never steps the reference.  It starts at phase 0 and fades in over
  ``C_FADE_CYCLES`` whole cycles; a stop waits for the next cycle boundary and fades out
  over as many cycles.  The envelope ``s5`` is the quintic smoothstep, so reference,
  velocity and acceleration are continuous at start and stop.
* Amplitude changes (the user's or the compensator's R_c) ramp over one cycle, offset
  changes at ``C_OFFSET_RATE`` (at least 0.1 s), both with the same smoothstep.
* Wave: ``r = offset + s5(env) * A * w(phase)`` with ``w`` one period of a normalised
  waveform (peak 1) sampled at the tick rate and read with linear interpolation; the
  envelope fades in over ``C_FADE_CYCLES`` *seconds* and, on stop, fades out at once over
  as long (a period may last a minute: whole periods would be far too slow).
* Step: offset + amplitude from ``C_GEN_T0`` on while the signal runs.  With
  ``C_STEP_RISE`` > 0 (the runtime) it rises and, on stop, falls along the quintic
  smoothstep over that time, chosen so its peak acceleration is the configured maximum;
  0 (the thesis's simulation runs) is a true step.
* The reference is clamped to ``[C_REF_MIN, C_REF_MAX]``: a command never leaves the
  stroke.
"""

from __future__ import annotations

import math

from numba import njit

from hydromodal.control.layout import (
    C_DT,
    C_FADE_CYCLES,
    C_GEN_FREQ,
    C_GEN_KIND,
    C_GEN_OFFSET,
    C_GEN_RUN,
    C_GEN_T0,
    C_OFFSET_RATE,
    C_REF_MAX,
    C_REF_MIN,
    C_STEP_RISE,
    GEN_SINE,
    GEN_STEP,
    S_AMP,
    S_AMP_FROM,
    S_AMP_TAU,
    S_AMP_TO,
    S_CYCLES,
    S_ENV,
    S_FADE,
    S_OFF,
    S_OFF_DUR,
    S_OFF_FROM,
    S_OFF_TAU,
    S_OFF_TO,
    S_PHASE,
    S_RUNNING,
    S_STEP_FROM,
    S_STEP_LVL,
    S_STEP_TAU,
    S_STEP_TO,
    S_T,
)

TWO_PI = 2.0 * math.pi
FADE_PENDING_OUT = -2.0


@njit(cache=True, inline="always", error_model="numpy")
def smoothstep5(t):
    """Quintic smoothstep: 0 -> 1 with zero slope and curvature at both ends."""
    if t <= 0.0:
        return 0.0
    if t >= 1.0:
        return 1.0
    return t * t * t * (10.0 + t * (-15.0 + 6.0 * t))


@njit(cache=True, error_model="numpy")
def reset_generator(cs, offset):
    """Stop the generator and hold ``offset`` (used on entering CONTROL: bumpless)."""
    cs[S_RUNNING] = 0.0
    cs[S_ENV] = 0.0
    cs[S_FADE] = 0.0
    cs[S_PHASE] = 0.0
    cs[S_CYCLES] = 0.0
    cs[S_OFF] = offset
    cs[S_OFF_FROM] = offset
    cs[S_OFF_TO] = offset
    cs[S_OFF_TAU] = 1.0
    cs[S_OFF_DUR] = 0.0
    cs[S_STEP_LVL] = 0.0
    cs[S_STEP_FROM] = 0.0
    cs[S_STEP_TO] = 0.0
    cs[S_STEP_TAU] = 1.0


@njit(cache=True, inline="always", error_model="numpy")
def _clamp(ref, cp):
    """The reference inside ``[C_REF_MIN, C_REF_MAX]``: a command never leaves the stroke."""
    if ref > cp[C_REF_MAX]:
        return cp[C_REF_MAX]
    if ref < cp[C_REF_MIN]:
        return cp[C_REF_MIN]
    return ref


@njit(cache=True, inline="always", error_model="numpy")
def _ramp(cs, i_from, i_to, i_tau, i_val, target, dtau):
    """Smoothstep ramp of ``cs[i_val]`` to ``target``: restarted from the present value
    when the target changes, its progress ``cs[i_tau]`` (0..1) advancing ``dtau`` a tick."""
    if target != cs[i_to]:
        cs[i_from] = cs[i_val]
        cs[i_to] = target
        cs[i_tau] = 0.0
    if cs[i_tau] < 1.0:
        cs[i_tau] += dtau
        cs[i_val] = cs[i_from] + (cs[i_to] - cs[i_from]) * smoothstep5(cs[i_tau])
    else:
        cs[i_val] = cs[i_to]
    return cs[i_val]


@njit(cache=True, inline="always", error_model="numpy")
def _start(cs, nf):
    """A sine or wave starts: phase 0, envelope fading in (at once when ``nf`` is 0)."""
    cs[S_RUNNING] = 1.0
    cs[S_PHASE] = 0.0
    cs[S_CYCLES] = 0.0
    cs[S_ENV] = 0.0 if nf > 0.0 else 1.0
    cs[S_FADE] = 1.0 if nf > 0.0 else 0.0


@njit(cache=True, inline="always", error_model="numpy")
def _fade(cs, step):
    """Envelope one tick on: up to 1 while fading in, down while fading out."""
    if cs[S_FADE] == 1.0:
        cs[S_ENV] += step
        if cs[S_ENV] >= 1.0:
            cs[S_ENV] = 1.0
            cs[S_FADE] = 0.0
    elif cs[S_FADE] == -1.0:
        cs[S_ENV] -= step


@njit(cache=True, error_model="numpy")
def _offset(cs, cp):
    dt = cp[C_DT]
    target = cp[C_GEN_OFFSET]
    if target != cs[S_OFF_TO]:
        cs[S_OFF_FROM] = cs[S_OFF]
        cs[S_OFF_TO] = target
        cs[S_OFF_TAU] = 0.0
        rate = cp[C_OFFSET_RATE]
        dur = abs(target - cs[S_OFF]) / rate if rate > 0.0 else 0.0
        cs[S_OFF_DUR] = dur if dur > 0.1 else 0.1
    if cs[S_OFF_TAU] < 1.0 and cs[S_OFF_DUR] > 0.0:
        cs[S_OFF_TAU] += dt / cs[S_OFF_DUR]
        cs[S_OFF] = cs[S_OFF_FROM] + (cs[S_OFF_TO] - cs[S_OFF_FROM]) * smoothstep5(cs[S_OFF_TAU])
    else:
        cs[S_OFF] = cs[S_OFF_TO]
    return cs[S_OFF]


@njit(cache=True, error_model="numpy")
def generate(cs, cp, amplitude):
    """Reference [m] for this tick; ``amplitude`` is the target times R_c (if applied).

    Returns ``(ref, phase, wrapped, steady)``: the sine phase used for this sample,
    whether a cycle ended with it, and whether the sine ran at full envelope with no
    ramp in progress (what the compensator may average).
    """
    dt = cp[C_DT]
    kind = cp[C_GEN_KIND]
    run = cp[C_GEN_RUN] > 0.5
    if (kind == GEN_SINE and run and cs[S_RUNNING] > 0.5 and cs[S_FADE] == 0.0
            and cs[S_ENV] >= 1.0 and cs[S_AMP_TAU] >= 1.0 and cs[S_OFF_TAU] >= 1.0
            and amplitude == cs[S_AMP_TO] and cp[C_GEN_OFFSET] == cs[S_OFF_TO]):
        # steady sine, nothing ramping: the common case, kept short
        phase = cs[S_PHASE]
        ref = cs[S_OFF] + cs[S_AMP] * math.sin(phase)
        ph = phase + TWO_PI * cp[C_GEN_FREQ] * dt
        wrapped = ph >= TWO_PI
        if wrapped:
            ph -= TWO_PI
            cs[S_CYCLES] += 1.0
        cs[S_PHASE] = ph
        return _clamp(ref, cp), phase, wrapped, True
    off = _offset(cs, cp)
    ref = off
    phase = 0.0
    wrapped = False
    steady = False
    if kind == GEN_SINE:
        f = cp[C_GEN_FREQ]
        nf = cp[C_FADE_CYCLES]
        if run and cs[S_RUNNING] < 0.5:
            _start(cs, nf)
            cs[S_AMP] = amplitude
            cs[S_AMP_FROM] = amplitude
            cs[S_AMP_TO] = amplitude
            cs[S_AMP_TAU] = 1.0
        if cs[S_RUNNING] > 0.5:
            if not run and cs[S_FADE] >= 0.0:
                cs[S_FADE] = FADE_PENDING_OUT
            _ramp(cs, S_AMP_FROM, S_AMP_TO, S_AMP_TAU, S_AMP, amplitude, f * dt)
            phase = cs[S_PHASE]
            env = smoothstep5(cs[S_ENV])
            ref = off + env * cs[S_AMP] * math.sin(phase)
            steady = cs[S_FADE] == 0.0 and cs[S_ENV] >= 1.0 and cs[S_AMP_TAU] >= 1.0 and (
                cs[S_OFF_TAU] >= 1.0
            )
            # advance
            _fade(cs, f * dt / nf if nf > 0.0 else 1.0)
            ph = phase + TWO_PI * f * dt
            if ph >= TWO_PI:
                ph -= TWO_PI
                wrapped = True
                if steady:
                    cs[S_CYCLES] += 1.0
                if cs[S_FADE] == FADE_PENDING_OUT:
                    cs[S_FADE] = -1.0 if nf > 0.0 else 0.0
                    if nf <= 0.0:
                        cs[S_ENV] = 0.0
            cs[S_PHASE] = ph
            if cs[S_FADE] == -1.0 and cs[S_ENV] <= 0.0 or (
                nf <= 0.0 and not run and cs[S_ENV] <= 0.0
            ):
                cs[S_ENV] = 0.0
                cs[S_FADE] = 0.0
                cs[S_RUNNING] = 0.0
    elif kind == GEN_STEP:
        on = run and cs[S_T] >= cp[C_GEN_T0] - 0.5 * dt
        rise = cp[C_STEP_RISE]
        if rise <= 0.0:  # a true step (the thesis's §2.3 runs)
            cs[S_RUNNING] = 1.0 if run else 0.0
            if on:
                ref = off + amplitude
        else:
            # shaped to the limits: quintic smoothstep up on start, down on stop
            _ramp(cs, S_STEP_FROM, S_STEP_TO, S_STEP_TAU, S_STEP_LVL, 1.0 if on else 0.0,
                  dt / rise)
            cs[S_RUNNING] = 1.0 if (run or cs[S_STEP_LVL] > 0.0) else 0.0
            ref = off + amplitude * cs[S_STEP_LVL]
    return _clamp(ref, cp), phase, wrapped, steady


@njit(cache=True, error_model="numpy")
def generate_wave(cs, cp, amplitude, wave):
    """Reference [m] of a periodic waveform table (``GEN_WAVE``); see the module notes."""
    dt = cp[C_DT]
    run = cp[C_GEN_RUN] > 0.5
    nf = cp[C_FADE_CYCLES]
    f = cp[C_GEN_FREQ]
    off = _offset(cs, cp)
    n = wave.size
    if n == 0 or f <= 0.0:
        cs[S_RUNNING] = 0.0
        return off
    if run and cs[S_RUNNING] < 0.5:
        _start(cs, nf)
    if cs[S_RUNNING] < 0.5:
        return off
    if not run and cs[S_FADE] >= 0.0:
        cs[S_FADE] = -1.0
    pos = cs[S_PHASE] / TWO_PI * n
    k = int(pos)
    frac = pos - k
    k = k % n
    w = wave[k] + frac * (wave[(k + 1) % n] - wave[k])
    ref = off + smoothstep5(cs[S_ENV]) * amplitude * w
    cs[S_AMP] = amplitude
    _fade(cs, dt / nf if nf > 0.0 else 1.0)
    if cs[S_FADE] == -1.0 and cs[S_ENV] <= 0.0:  # faded out
        cs[S_ENV] = 0.0
        cs[S_FADE] = 0.0
        cs[S_RUNNING] = 0.0
    ph = cs[S_PHASE] + TWO_PI * f * dt
    if ph >= TWO_PI:
        ph -= TWO_PI
        if cs[S_FADE] == 0.0 and cs[S_ENV] >= 1.0:
            cs[S_CYCLES] += 1.0
    cs[S_PHASE] = ph
    return _clamp(ref, cp)
