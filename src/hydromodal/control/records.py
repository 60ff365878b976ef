"""The controller's two records: settings ``cp`` and memories ``cs`` (state is data,
docs/architecture.md).

Each component declares its own numpy structured dtypes next to the code that uses them
(``PID_PARAMS`` / ``PID_STATE`` in :mod:`~hydromodal.control.pid` ...); here they are
nested, under the tick's own top-level fields, into :data:`CONTROLLER_PARAMS` and
:data:`CONTROLLER_STATE`::

    cp.dt, cp.mode, cp.valve_on, cp.manifold_on, cp.amp.*       (tick)
    cp.acq.*  cp.gen.*  cp.comp.*  cp.pid.*  cp.safety.*         (components)
    cs.t, cs.mode, cs.ref, cs.fb, cs.u ...                       (tick)
    cs.acq.*  cs.gen.*  cs.comp.*  cs.pid.*  cs.safety.*

Both are :class:`~hydromodal.typed.Record` s (one-element structured arrays passed to
the compiled code by reference; :mod:`hydromodal.typed`).  ``cp`` is written only
by the slow side between ticks.  Commands that are events rather than levels (a trip
reset, a compensator reset, the heartbeat) are integer sequence counters: the tick acts
when the counter differs from the value it saw last.
"""

from __future__ import annotations

import numpy as np

from hydromodal.control.acquisition import ACQ_PARAMS, ACQ_STATE
from hydromodal.control.compensator import COMP_PARAMS, COMP_STATE
from hydromodal.control.generator import GEN_PARAMS, GEN_STATE
from hydromodal.control.pid import PID_PARAMS, PID_STATE
from hydromodal.control.safety import SAFETY_PARAMS, SAFETY_STATE
from hydromodal.control.tick import TICK_PARAM_FIELDS, TICK_STATE_FIELDS
from hydromodal.typed import Record, new_record

__all__ = ["CONTROLLER_PARAMS", "CONTROLLER_STATE", "Record", "new_record"]

CONTROLLER_PARAMS = np.dtype([
    *TICK_PARAM_FIELDS,
    ("acq", ACQ_PARAMS),
    ("gen", GEN_PARAMS),
    ("comp", COMP_PARAMS),
    ("pid", PID_PARAMS),
    ("safety", SAFETY_PARAMS),
], align=True)

CONTROLLER_STATE = np.dtype([
    *TICK_STATE_FIELDS,
    ("acq", ACQ_STATE),
    ("gen", GEN_STATE),
    ("comp", COMP_STATE),
    ("pid", PID_STATE),
    ("safety", SAFETY_STATE),
], align=True)


