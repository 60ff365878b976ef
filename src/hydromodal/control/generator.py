"""Signal generator: hold, step and sine references in metres (§2.3.1, Fig. A-V.1).

The sine keeps its own phase accumulator so that a frequency change never steps the
reference.
"""

from __future__ import annotations

import math

from numba import njit

from hydromodal.control.layout import (
    C_DT,
    C_GEN_AMP,
    C_GEN_FREQ,
    C_GEN_KIND,
    C_GEN_OFFSET,
    C_GEN_T0,
    GEN_SINE,
    GEN_STEP,
    S_PHASE,
    S_T,
)

TWO_PI = 2.0 * math.pi


@njit(cache=True)
def reference(cs, cp):
    """Reference position [m] at the current controller time; advances the phase."""
    kind = cp[C_GEN_KIND]
    off = cp[C_GEN_OFFSET]
    if kind == GEN_SINE:
        r = off + cp[C_GEN_AMP] * math.sin(cs[S_PHASE])
        ph = cs[S_PHASE] + TWO_PI * cp[C_GEN_FREQ] * cp[C_DT]
        if ph > TWO_PI:
            ph -= TWO_PI
        cs[S_PHASE] = ph
        return r
    if kind == GEN_STEP:
        if cs[S_T] >= cp[C_GEN_T0] - 0.5 * cp[C_DT]:
            return off + cp[C_GEN_AMP]
        return off
    return off
