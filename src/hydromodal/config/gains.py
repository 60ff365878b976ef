"""Default PID gains chosen by the attached load mass (issue 13: "no preset needed").

The load mass moves the hydraulic poles (Table 2.4: ω_h 244 Hz at 0 kg, 34 Hz at 450 kg),
so one P gain cannot serve every mass: at the 0 kg gain a 450 kg step overshoots far past
K_OS, and at the 450 kg gain the 0 kg rig falls 30 % short at 10 Hz — beyond the
compensator's ±10 % authority (§2.3.5).  Unless a configuration gives its gains, they come
from this table, interpolated linearly in the load mass.

Each row is what :func:`hydromodal.tuning.mass_gains.derive_mass_gains` finds on the
default twin (``tests/tuning/test_mass_gains.py`` derives it again and compares):

* Td = 2 ms, under Table 2.5's servovalve limit of 2.27 ms, no integral action (§2.3.3:
  the plant already has the pole at the origin);
* Kp the largest multiple of 0.1 whose 10 mm step overshoots at most 5 % — half-way from
  K_CD (no overshoot) to K_OS (10 %), so every step stays non-oscillatory (§2.3.3) — and
  with which every row of the Table 2.3 plan needs a compensator ratio R_c inside 80 %
  of ``[compensator.ratio_min, ratio_max]`` (the pre-flight's rule).

Above the last row the last row's gains are kept (the pre-flight then says whether the
plan can be run).  docs/model-notes.md §2b.
"""

from __future__ import annotations

import math

#: (load mass [kg], Kp [thesis units], Ti [s], Td [s]) on the default twin
LOAD_MASS_GAINS: tuple[tuple[float, float, float, float], ...] = (
    (0.0, 2.9, math.inf, 0.002),
    (25.0, 2.5, math.inf, 0.002),
    (50.0, 2.3, math.inf, 0.002),
    (100.0, 2.0, math.inf, 0.002),
    (150.0, 1.8, math.inf, 0.002),
    (200.0, 1.7, math.inf, 0.002),
    (300.0, 1.4, math.inf, 0.002),
    (450.0, 1.2, math.inf, 0.002),
)

#: ``controller.gain_set``: gains from :data:`LOAD_MASS_GAINS`, or as configured
GAIN_SETS = ("load-mass", "fixed")


def gains_for_load_mass(mass_kg: float) -> tuple[float, float, float]:
    """``(Kp, Ti, Td)`` for ``mass_kg``: linear between the table's rows, held beyond."""
    rows = LOAD_MASS_GAINS
    if mass_kg <= rows[0][0]:
        return rows[0][1:]
    for (m0, k0, i0, d0), (m1, k1, i1, d1) in zip(rows, rows[1:], strict=False):
        if mass_kg <= m1:
            w = (mass_kg - m0) / (m1 - m0)
            kp = round(k0 + w * (k1 - k0), 3)
            ti = i0 if i0 == i1 else i0 + w * (i1 - i0)
            return kp, ti, d0 + w * (d1 - d0)
    return rows[-1][1:]
