"""Injected faults: parsing ``--fault KIND@TIME[=VALUE]`` and the host's own faults.

Faults of the rig (E-stop line, LVDT loss, pressure drop, a stuck spool, an overrun)
are injected into the rig (:meth:`hydromodal.rig.base.Rig.inject`; the twin takes them).
Two faults are the host's, not the rig's, and are played by :class:`HostFaults` on the
loop runner: ``gain-jump`` (an unstable gain reaches the controller's settings without
validation) and ``heartbeat`` (the supervisor stops beating: a hung host).
"""

from __future__ import annotations

import math

from hydromodal.control.records import Record
from hydromodal.errors import InputError
from hydromodal.faults import FAULT_KINDS, HOST_FAULTS, HW_FAULTS, RIG_FAULTS

__all__ = ["FAULT_KINDS", "HOST_FAULTS", "HW_FAULTS", "RIG_FAULTS", "HostFaults",
           "parse_fault", "split_faults"]

Fault = tuple  # (kind, time_s) or (kind, time_s, value)


def parse_fault(text: str) -> tuple[str, float, float | None]:
    """``KIND@TIME_S`` or ``KIND@TIME_S=VALUE`` -> ``(kind, time, value)``."""
    try:
        kind, rest = text.split("@", 1)
        value = None
        if "=" in rest:
            rest, v = rest.split("=", 1)
            value = float(v)
        t = float(rest)
    except ValueError:
        raise InputError(f"--fault {text!r}: use KIND@TIME_S (e.g. estop@2.5)") from None
    if kind not in FAULT_KINDS:
        raise InputError(f"--fault {text!r}: unknown kind {kind!r} "
                         f"(known: {', '.join(FAULT_KINDS)})")
    if not (math.isfinite(t) and t >= 0):
        raise InputError(f"--fault {text!r}: time must be >= 0 s")
    if value is not None and not math.isfinite(value):
        raise InputError(f"--fault {text!r}: value must be finite")
    return kind, t, value


def split_faults(faults) -> tuple[list[Fault], list[Fault]]:
    """``(rig faults, host faults)`` of a list of fault specifications."""
    rig, host = [], []
    for f in faults:
        (host if f[0] in HOST_FAULTS else rig).append(f)
    return rig, host


class HostFaults:
    """The host's scheduled faults, applied by the loop runner before each block."""

    def __init__(self, faults=()) -> None:
        for f in faults:
            if f[0] not in HOST_FAULTS:
                raise InputError(f"fault {f[0]!r} is not a host fault ({', '.join(HOST_FAULTS)})")
        self.pending = list(faults)
        self.heartbeat_alive = True

    def apply(self, t: float, cp: Record) -> list[str]:
        """Apply what is due at controller time ``t``; returns the events' messages."""
        said = []
        for f in list(self.pending):
            kind, when = f[0], f[1]
            if t + 1e-12 < when:
                continue
            self.pending.remove(f)
            if kind == "gain-jump":
                kp = f[2] if len(f) > 2 and f[2] is not None else 400.0
                cp.pid.kp = kp  # bypasses validation: an unstable gain typed in
                said.append(f"injected gain-jump: Kp {kp:g}")
            else:
                self.heartbeat_alive = False
                said.append("injected heartbeat loss: supervisor stalls")
        return said
