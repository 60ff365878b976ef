"""Safety supervisor, evaluated every tick inside the compiled loop (§2.4, A-VI).

A trip is latched in ``cs.safety.trip`` with its time and the two values that caused it;
the tick then sends 0 V to the valve, opens the manifold relay and returns to
CONFIGURE in the same tick.  Checks (all configurable, docs/safety.md):

====================  ============================================================
E-stop                button pressed (UI/CLI via ``cp``, or the hardware line ``estop_in``)
LVDT NaN / range      reading is NaN, or within ``rail_margin`` of a rail
LVDT stuck            identical readings for ``stuck_ticks`` while ``|I| > stuck_i``
stroke                raw LVDT position outside the soft limits
following error       ``|ref - fb| > abs + rel * A`` for ``fe_ticks``
acceleration          second difference over ``acc_lag`` ticks of the raw position
                      low-passed (4th order, ``af``), beyond ``acc_max`` for
                      ``acc_ticks``
valve saturation      ``|I| >= 0.98 Isat`` or command at the AO rail for ``sat_ticks``
supply pressure       outside ``[ps_min, ps_max]`` for ``ps_ticks``
overrun               a cycle longer than ``overrun_s``
heartbeat             supervisor silent for ``hb_ticks``
group                 another exciter of a lockstep group tripped (issue 22): latched
                      by :func:`hydromodal.control.tick.group_trip` in the same tick
====================  ============================================================
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from hydromodal.control.acquisition import BIQUAD_COEFFS, BIQUAD_MEMORY, biquad

# ---- trip codes (``cs.safety.trip``) -------------------------------------------------
TRIP_NONE = 0
TRIP_ESTOP = 1
TRIP_STROKE = 2
TRIP_LVDT_RANGE = 3
TRIP_LVDT_NAN = 4
TRIP_LVDT_STUCK = 5
TRIP_FOLLOWING = 6
TRIP_ACCEL = 7
TRIP_VALVE_SAT = 8
TRIP_PRESSURE = 9
TRIP_OVERRUN = 10
TRIP_HEARTBEAT = 11
#: another exciter of the same lockstep group tripped (docs/model-notes.md §41):
#: ``trip_v1`` is that exciter's number (1-based), ``trip_v2`` its trip code
TRIP_GROUP = 12
TRIP_NAMES = {
    TRIP_ESTOP: "estop",
    TRIP_STROKE: "stroke",
    TRIP_LVDT_RANGE: "lvdt-range",
    TRIP_LVDT_NAN: "lvdt-nan",
    TRIP_LVDT_STUCK: "lvdt-stuck",
    TRIP_FOLLOWING: "following-error",
    TRIP_ACCEL: "acceleration",
    TRIP_VALVE_SAT: "valve-saturation",
    TRIP_PRESSURE: "supply-pressure",
    TRIP_OVERRUN: "overrun",
    TRIP_HEARTBEAT: "heartbeat",
    TRIP_GROUP: "group",
}

#: length of the ring buffer of filtered positions behind the acceleration estimate
RING_LEN = 64
#: sections of the acceleration low-pass (4th order)
ACC_SECTIONS = 2

SAFETY_PARAMS = np.dtype([
    ("on", np.bool_),  # False only for pure simulation (tuning, `simulate`)
    ("estop", np.bool_),  # emergency stop pressed (UI/CLI)
    ("reset_seq", np.int64),  # a trip reset: incremented by the slow side (an event)
    ("heartbeat", np.int64),  # incremented by the supervisor
    ("soft_min", np.float64),  # stroke soft limits [m]
    ("soft_max", np.float64),
    ("fe_abs", np.float64),  # following error limit = abs + rel * amplitude [m]
    ("fe_rel", np.float64),
    ("fe_ticks", np.int64),
    ("acc_max", np.float64),  # acceleration trip level [m/s^2]
    ("acc_lag", np.int64),  # ticks between the three positions of the estimate
    ("acc_ticks", np.int64),  # debounce of the acceleration trip
    ("af", np.float64, (ACC_SECTIONS, BIQUAD_COEFFS)),  # its low-pass (zeros: none)
    ("sat_ticks", np.int64),  # ticks of saturated valve current that trip
    ("isat", np.float64),  # servovalve saturation current [A]
    ("ps_min", np.float64),  # supply pressure range [Pa]
    ("ps_max", np.float64),
    ("ps_ticks", np.int64),  # debounce
    ("overrun_s", np.float64),  # cycle time that trips [s]
    ("hb_ticks", np.int64),  # ticks without heartbeat that trip
    ("stuck_ticks", np.int64),  # identical LVDT readings that count as stuck ...
    ("stuck_i", np.float64),  # ... while |I| exceeds this [A]
    ("rail_margin", np.float64),  # [V] reading within this of a rail is a lost signal
], align=True)

SAFETY_STATE = np.dtype([
    ("trip", np.int64),  # latched trip code (TRIP_*)
    ("trip_t", np.float64),  # its time [s] ...
    ("trip_v1", np.float64),  # ... and the values that caused it
    ("trip_v2", np.float64),
    ("reset_seen", np.int64),
    ("fe_cnt", np.int64),  # debounce counters
    ("sat_cnt", np.int64),
    ("ps_cnt", np.int64),
    ("acc_cnt", np.int64),
    ("rail_cnt", np.int64),
    ("stuck_cnt", np.int64),
    ("hb_last", np.int64),
    ("hb_cnt", np.int64),
    ("last_raw_v", np.float64),
    ("acc_est", np.float64),  # acceleration estimate [m/s^2]
    ("ring_pos", np.int64),
    ("ring", np.float64, RING_LEN),  # filtered positions of the acceleration estimate
    ("af", np.float64, (ACC_SECTIONS, BIQUAD_MEMORY)),  # its low-pass memories
], align=True)


@njit(cache=True, error_model="numpy")
def reset_monitors(s):
    """Clear the debounce counters and the acceleration history of ``s = cs.safety``."""
    s.fe_cnt = 0
    s.sat_cnt = 0
    s.ps_cnt = 0
    s.hb_cnt = 0
    s.stuck_cnt = 0
    s.rail_cnt = 0
    s.ring_pos = 0
    s.acc_est = 0.0
    s.acc_cnt = 0


@njit(cache=True, error_model="numpy")
def _acceleration(s, p, dt, x_raw):
    """Second difference over lag M of the low-passed raw position: a(t - M dt - delay).

    The 4th-order Butterworth low-pass (``safety.acceleration_filter_hz``) keeps LVDT
    noise from tripping (the bare second difference turns 0.1 mm of noise into
    ~10 m/s^2 rms); it starts at rest on the current reading.
    """
    m = p.acc_lag
    k = s.ring_pos
    if k == 0:
        s.af[:, :] = x_raw
    if p.af[0, 0] != 0.0:
        x = biquad(p.af[1], s.af[1], biquad(p.af[0], s.af[0], x_raw))
    else:
        x = x_raw
    s.ring[k % RING_LEN] = x
    s.ring_pos = k + 1
    if k < 2 * m:
        return 0.0
    x1 = s.ring[(k - m) % RING_LEN]
    x2 = s.ring[(k - 2 * m) % RING_LEN]
    h = m * dt
    return (x - 2.0 * x1 + x2) / (h * h)


@njit(cache=True, error_model="numpy")
def _count_every_tick(s, p, raw_v, current, lv_min, lv_max):
    """The monitors that count in CONFIGURE too: LVDT at a rail, LVDT stuck (the same
    reading while the valve is driven), heartbeat."""
    margin = p.rail_margin
    if raw_v >= lv_max - margin or raw_v <= lv_min + margin:
        s.rail_cnt += 1
    else:
        s.rail_cnt = 0
    if raw_v == s.last_raw_v and abs(current) > p.stuck_i:
        s.stuck_cnt += 1
    else:
        s.stuck_cnt = 0
    s.last_raw_v = raw_v
    if p.heartbeat != s.hb_last:
        s.hb_last = p.heartbeat
        s.hb_cnt = 0
    else:
        s.hb_cnt += 1


@njit(cache=True, error_model="numpy")
def check(cs, cp, raw_v, raw_x, fb, ref, u, current, supply, cycle_s, active, estop_in):
    """Return ``(code, value1, value2)`` of the first trip condition met, else code 0.

    ``active`` is true in CONTROL; only the E-stop and a NaN reading trip outside it.
    The safety reads every component's record; it writes only ``cs.safety``.
    """
    s, p, dt = cs.safety, cp.safety, cp.dt
    lv_min, lv_max = cp.acq.lv_min, cp.acq.lv_max
    if p.estop or estop_in:
        return TRIP_ESTOP, 1.0 if p.estop else 0.0, 1.0 if estop_in else 0.0
    if math.isnan(raw_v):
        if active:
            return TRIP_LVDT_NAN, raw_v, 0.0
        return TRIP_NONE, 0.0, 0.0
    _count_every_tick(s, p, raw_v, current, lv_min, lv_max)
    acc = _acceleration(s, p, dt, raw_x)
    s.acc_est = acc
    if not active:
        return TRIP_NONE, 0.0, 0.0
    if s.rail_cnt >= 1:
        return TRIP_LVDT_RANGE, raw_v, lv_max if raw_v > 0 else lv_min
    if raw_x > p.soft_max or raw_x < p.soft_min:
        return TRIP_STROKE, raw_x, p.soft_max if raw_x > 0 else p.soft_min
    if s.stuck_cnt >= p.stuck_ticks:
        return TRIP_LVDT_STUCK, raw_v, current
    if cycle_s > p.overrun_s:
        return TRIP_OVERRUN, cycle_s, p.overrun_s
    if s.hb_cnt >= p.hb_ticks:
        return TRIP_HEARTBEAT, s.hb_cnt * dt, p.hb_ticks * dt
    if supply < p.ps_min or supply > p.ps_max or math.isnan(supply):
        s.ps_cnt += 1
        if s.ps_cnt >= p.ps_ticks:
            return TRIP_PRESSURE, supply, p.ps_min if supply < p.ps_min else p.ps_max
    else:
        s.ps_cnt = 0
    if abs(acc) > p.acc_max:
        s.acc_cnt += 1
        if s.acc_cnt >= p.acc_ticks:
            return TRIP_ACCEL, acc, p.acc_max
    else:
        s.acc_cnt = 0
    limit = p.fe_abs + p.fe_rel * abs(cs.gen.amp.value)
    if abs(ref - fb) > limit:
        s.fe_cnt += 1
        if s.fe_cnt >= p.fe_ticks:
            return TRIP_FOLLOWING, ref - fb, limit
    else:
        s.fe_cnt = 0
    if abs(current) >= 0.98 * p.isat or u >= cp.pid.u_max or u <= cp.pid.u_min:
        s.sat_cnt += 1
        if s.sat_cnt >= p.sat_ticks:
            return TRIP_VALVE_SAT, current, p.isat
    else:
        s.sat_cnt = 0
    return TRIP_NONE, 0.0, 0.0
