"""Safety supervisor, evaluated every tick inside the compiled loop (§2.4, A-VI).

A trip is latched in ``cs[S_TRIP]`` with its time and the two values that caused it;
the tick then sends 0 V to the valve, opens the manifold relay and returns to
CONFIGURE in the same tick.  Checks (all configurable, docs/safety.md):

====================  ============================================================
E-stop                button pressed (UI/CLI via ``cp``, or the hardware line ``estop_in``)
LVDT NaN / range      reading is NaN, or within ``C_RAIL_MARGIN`` of a rail
LVDT stuck            identical readings for ``C_STUCK_TICKS`` while ``|I| > C_STUCK_I``
stroke                raw LVDT position outside the soft limits
following error       ``|ref - fb| > abs + rel * A`` for ``C_FE_TICKS``
acceleration          second difference over ``C_ACC_LAG`` ticks of the raw position
                      low-passed (4th order, ``C_AF``), beyond ``C_ACC_MAX`` for
                      ``C_ACC_TICKS``
valve saturation      ``|I| >= 0.98 Isat`` or command at the AO rail for ``C_SAT_TICKS``
supply pressure       outside ``[C_PS_MIN, C_PS_MAX]`` for ``C_PS_TICKS``
overrun               a cycle longer than ``C_OVERRUN_S``
heartbeat             supervisor silent for ``C_HB_TICKS``
====================  ============================================================
"""

from __future__ import annotations

import math

from numba import njit

from hydromodal.control.layout import (
    C_ACC_LAG,
    C_ACC_MAX,
    C_ACC_TICKS,
    C_AF,
    C_AO_MAX,
    C_AO_MIN,
    C_DT,
    C_ESTOP,
    C_FE_ABS,
    C_FE_REL,
    C_FE_TICKS,
    C_HB_TICKS,
    C_HEARTBEAT,
    C_ISAT,
    C_LV_MAX,
    C_LV_MIN,
    C_OVERRUN_S,
    C_PS_MAX,
    C_PS_MIN,
    C_PS_TICKS,
    C_RAIL_MARGIN,
    C_SAT_TICKS,
    C_SOFT_MAX,
    C_SOFT_MIN,
    C_STUCK_I,
    C_STUCK_TICKS,
    RING_LEN,
    S_ACC_CNT,
    S_ACC_EST,
    S_AF,
    S_AMP,
    S_FE_CNT,
    S_HB_CNT,
    S_HB_LAST,
    S_LAST_RAW_V,
    S_PS_CNT,
    S_RAIL_CNT,
    S_RING,
    S_RING_POS,
    S_SAT_CNT,
    S_STUCK_CNT,
    TRIP_ACCEL,
    TRIP_ESTOP,
    TRIP_FOLLOWING,
    TRIP_HEARTBEAT,
    TRIP_LVDT_NAN,
    TRIP_LVDT_RANGE,
    TRIP_LVDT_STUCK,
    TRIP_NONE,
    TRIP_OVERRUN,
    TRIP_PRESSURE,
    TRIP_STROKE,
    TRIP_VALVE_SAT,
)


@njit(cache=True, error_model="numpy")
def reset_monitors(cs):
    """Clear the debounce counters and the acceleration history."""
    cs[S_FE_CNT] = 0.0
    cs[S_SAT_CNT] = 0.0
    cs[S_PS_CNT] = 0.0
    cs[S_HB_CNT] = 0.0
    cs[S_STUCK_CNT] = 0.0
    cs[S_RAIL_CNT] = 0.0
    cs[S_RING_POS] = 0.0
    cs[S_ACC_EST] = 0.0
    cs[S_ACC_CNT] = 0.0


@njit(cache=True, inline="always", error_model="numpy")
def _section(cs, cp, j, x):
    """One biquad section (direct form I) of the acceleration low-pass."""
    c = C_AF + 5 * j
    s = S_AF + 4 * j
    y = (cp[c] * x + cp[c + 1] * cs[s] + cp[c + 2] * cs[s + 1]
         - cp[c + 3] * cs[s + 2] - cp[c + 4] * cs[s + 3])
    cs[s + 1] = cs[s]
    cs[s] = x
    cs[s + 3] = cs[s + 2]
    cs[s + 2] = y
    return y


@njit(cache=True, error_model="numpy")
def _acceleration(cs, cp, x_raw):
    """Second difference over lag M of the low-passed raw position: a(t - M dt - delay).

    The 4th-order Butterworth low-pass (``safety.acceleration_filter_hz``) keeps LVDT
    noise from tripping (the bare second difference turns 0.1 mm of noise into
    ~10 m/s^2 rms); it starts at rest on the current reading.
    """
    m = int(cp[C_ACC_LAG])
    k = int(cs[S_RING_POS])
    if k == 0:
        for j in range(8):
            cs[S_AF + j] = x_raw
    if cp[C_AF] != 0.0:
        x = _section(cs, cp, 1, _section(cs, cp, 0, x_raw))
    else:
        x = x_raw
    cs[S_RING + k % RING_LEN] = x
    cs[S_RING_POS] = k + 1.0
    if k < 2 * m:
        return 0.0
    x1 = cs[S_RING + (k - m) % RING_LEN]
    x2 = cs[S_RING + (k - 2 * m) % RING_LEN]
    h = m * cp[C_DT]
    return (x - 2.0 * x1 + x2) / (h * h)


@njit(cache=True, error_model="numpy")
def check(cs, cp, raw_v, raw_x, fb, ref, u, current, supply, cycle_s, active, estop_in):
    """Return ``(code, value1, value2)`` of the first trip condition met, else code 0.

    ``active`` is true in CONTROL; only the E-stop and a NaN reading trip outside it.
    """
    if cp[C_ESTOP] > 0.5 or estop_in > 0.5:
        return TRIP_ESTOP, cp[C_ESTOP], estop_in
    if math.isnan(raw_v):
        if active:
            return TRIP_LVDT_NAN, raw_v, 0.0
        return TRIP_NONE, 0.0, 0.0
    # rails
    margin = cp[C_RAIL_MARGIN]
    if raw_v >= cp[C_LV_MAX] - margin or raw_v <= cp[C_LV_MIN] + margin:
        cs[S_RAIL_CNT] += 1.0
    else:
        cs[S_RAIL_CNT] = 0.0
    # stuck
    if raw_v == cs[S_LAST_RAW_V] and abs(current) > cp[C_STUCK_I]:
        cs[S_STUCK_CNT] += 1.0
    else:
        cs[S_STUCK_CNT] = 0.0
    cs[S_LAST_RAW_V] = raw_v
    acc = _acceleration(cs, cp, raw_x)
    cs[S_ACC_EST] = acc
    # heartbeat
    if cp[C_HEARTBEAT] != cs[S_HB_LAST]:
        cs[S_HB_LAST] = cp[C_HEARTBEAT]
        cs[S_HB_CNT] = 0.0
    else:
        cs[S_HB_CNT] += 1.0
    if not active:
        return TRIP_NONE, 0.0, 0.0
    if cs[S_RAIL_CNT] >= 1.0:
        return TRIP_LVDT_RANGE, raw_v, cp[C_LV_MAX] if raw_v > 0 else cp[C_LV_MIN]
    if raw_x > cp[C_SOFT_MAX] or raw_x < cp[C_SOFT_MIN]:
        return TRIP_STROKE, raw_x, cp[C_SOFT_MAX] if raw_x > 0 else cp[C_SOFT_MIN]
    if cs[S_STUCK_CNT] >= cp[C_STUCK_TICKS]:
        return TRIP_LVDT_STUCK, raw_v, current
    if cycle_s > cp[C_OVERRUN_S]:
        return TRIP_OVERRUN, cycle_s, cp[C_OVERRUN_S]
    if cs[S_HB_CNT] >= cp[C_HB_TICKS]:
        return TRIP_HEARTBEAT, cs[S_HB_CNT] * cp[C_DT], cp[C_HB_TICKS] * cp[C_DT]
    if supply < cp[C_PS_MIN] or supply > cp[C_PS_MAX] or math.isnan(supply):
        cs[S_PS_CNT] += 1.0
        if cs[S_PS_CNT] >= cp[C_PS_TICKS]:
            return TRIP_PRESSURE, supply, cp[C_PS_MIN] if supply < cp[C_PS_MIN] else cp[C_PS_MAX]
    else:
        cs[S_PS_CNT] = 0.0
    if abs(acc) > cp[C_ACC_MAX]:
        cs[S_ACC_CNT] += 1.0
        if cs[S_ACC_CNT] >= cp[C_ACC_TICKS]:
            return TRIP_ACCEL, acc, cp[C_ACC_MAX]
    else:
        cs[S_ACC_CNT] = 0.0
    limit = cp[C_FE_ABS] + cp[C_FE_REL] * abs(cs[S_AMP])
    if abs(ref - fb) > limit:
        cs[S_FE_CNT] += 1.0
        if cs[S_FE_CNT] >= cp[C_FE_TICKS]:
            return TRIP_FOLLOWING, ref - fb, limit
    else:
        cs[S_FE_CNT] = 0.0
    if abs(current) >= 0.98 * cp[C_ISAT] or u >= cp[C_AO_MAX] or u <= cp[C_AO_MIN]:
        cs[S_SAT_CNT] += 1.0
        if cs[S_SAT_CNT] >= cp[C_SAT_TICKS]:
            return TRIP_VALVE_SAT, current, cp[C_ISAT]
    else:
        cs[S_SAT_CNT] = 0.0
    return TRIP_NONE, 0.0, 0.0
