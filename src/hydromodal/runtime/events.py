"""Events of a run (trips, state changes, operator commands) and the trip messages."""

from __future__ import annotations

import math
from dataclasses import dataclass

from hydromodal.control.safety import TRIP_NAMES
from hydromodal.jsonsafe import json_safe


@dataclass
class Event:
    """Something that happened: a trip, a state change, an operator command."""

    time_s: float
    kind: str
    message: str
    value1: float = math.nan
    value2: float = math.nan
    trip: bool = False

    def to_json(self) -> dict:
        """JSON-ready dict (NaN as null)."""
        d = {"time_s": self.time_s, "kind": self.kind, "message": self.message,
             "trip": self.trip}
        for k in ("value1", "value2"):
            v = getattr(self, k)
            d[k] = json_safe(v)
        return d


def trip_message(name: str, v1: float, v2: float) -> str:
    """The operator's sentence for a latched trip and the two values that caused it."""
    if name == "stroke":
        return f"position {v1 * 1e3:.2f} mm beyond the soft limit {v2 * 1e3:.2f} mm"
    if name == "following-error":
        return f"following error {v1 * 1e3:.2f} mm beyond {v2 * 1e3:.2f} mm"
    if name == "acceleration":
        return f"acceleration {v1:.2f} m/s^2 beyond {v2:.2f} m/s^2"
    if name == "supply-pressure":
        return f"supply pressure {v1 * 1e-6:.2f} MPa outside the range (limit {v2 * 1e-6:.2f})"
    if name == "lvdt-range":
        return f"LVDT reading {v1:.3f} V at the conditioner rail ({v2:g} V): signal lost"
    if name == "lvdt-nan":
        return "LVDT reading is not a number: acquisition lost"
    if name == "lvdt-stuck":
        return f"LVDT reading frozen at {v1:.4f} V while the valve current is {v2 * 1e3:.2f} mA"
    if name == "valve-saturation":
        return f"valve current {v1 * 1e3:.1f} mA saturated (Isat {v2 * 1e3:.0f} mA) too long"
    if name == "overrun":
        return f"loop cycle {v1 * 1e3:.1f} ms beyond {v2 * 1e3:.1f} ms"
    if name == "heartbeat":
        return f"no supervisor heartbeat for {v1:.3f} s (limit {v2:.3f} s)"
    if name == "estop":
        return "emergency stop (hardware line)" if v2 > 0.5 else "emergency stop"
    if name == "group":
        other = TRIP_NAMES.get(int(v2), f"trip-{int(v2)}") if math.isfinite(v2) else "?"
        return (f"stopped with the group: exciter {int(v1) if math.isfinite(v1) else '?'} "
                f"tripped ({other}) in this tick")
    return name
