"""Derive the load-mass gain table of ``config/gains.py`` on a twin (issue 13).

For each load mass: Td fixed (2 ms, under Table 2.5's servovalve limit), no integral
action; Kp the largest multiple of ``step`` whose step of ``step_amplitude_m`` overshoots
at most ``max_overshoot_pct`` (half-way from K_CD to K_OS, §2.3.3), lowered further until
every row of the plan needs a compensator ratio inside the pre-flight's usable range.
"""

from __future__ import annotations

import math

from hydromodal.config import RigConfig
from hydromodal.runtime.plan import Plan
from hydromodal.runtime.preflight import AUTHORITY_USE, mode_prediction
from hydromodal.tuning.procedure import Evaluator


def derive_mass_gain(cfg: RigConfig, plan: Plan, td: float = 0.002,
                     max_overshoot_pct: float = 5.0, step_amplitude_m: float = 0.01,
                     step: float = 0.1, kp_max: float = 6.0) -> float | None:
    """Kp for ``cfg``'s load mass by the rule above; ``None`` when no multiple of ``step``
    meets it."""
    ev = Evaluator(cfg, "nonlinear", 1.0, step_amplitude_m)

    def overshoot(n: int) -> float:
        return ev.step(n * step, td)[0].overshoot_pct

    lo, hi = 1, int(round(kp_max / step))  # overshoot grows with Kp: bisect the grid
    if overshoot(lo) > max_overshoot_pct:
        return None
    while hi - lo > 1:
        mid = (lo + hi) // 2
        if overshoot(mid) <= max_overshoot_pct:
            lo = mid
        else:
            hi = mid
    cm = cfg.compensator
    rc_lo = 1 - AUTHORITY_USE * (1 - cm.ratio_min)
    rc_hi = 1 + AUTHORITY_USE * (cm.ratio_max - 1)
    for n in range(lo, 0, -1):
        kp = round(n * step, 10)
        rcs = [mode_prediction(cfg, m.frequency_hz, m.amplitude_m, kp, math.inf, td).needed_rc
               for m in plan.dwells]
        if all(rc_lo <= r <= rc_hi for r in rcs):
            return kp
    return None


def derive_mass_gains(cfg: RigConfig, plan: Plan, masses: list[float],
                      td: float = 0.002) -> list[tuple[float, float | None]]:
    """``[(mass, Kp), …]`` of :func:`derive_mass_gain` for each mass."""
    return [(m, derive_mass_gain(cfg.with_load_mass(m), plan, td)) for m in masses]
