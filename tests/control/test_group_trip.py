"""The group trip (issue 22, docs/model-notes.md §41): one exciter's latched trip latches
TRIP_GROUP on every other one, with the outputs of a trip, in the same tick."""

import numpy as np

from hydromodal.config import RigConfig
from hydromodal.control.params import controller_params, controller_state
from hydromodal.control.safety import TRIP_GROUP, TRIP_NONE, TRIP_PRESSURE
from hydromodal.control.tick import CONFIGURE, CONTROL, group_trip, tick
from hydromodal.typed import stack_records


def _three_running():
    cfg = RigConfig()
    cps, cp_rows = stack_records([controller_params(cfg, runtime=True) for _ in range(3)])
    css, cs_rows = stack_records([controller_state() for _ in range(3)])
    for cp in cp_rows:
        cp.mode = CONTROL
        cp.valve_on = cp.manifold_on = True
    for _ in range(3):  # into CONTROL, the loop closed
        for k in range(3):
            tick(cs_rows[k], cp_rows[k], 0.01, 20e6, 1 / cfg.controller.rate_hz)
    assert all(cs.mode == CONTROL and cs.manifold for cs in cs_rows)
    return css, cs_rows


def test_nothing_happens_while_no_exciter_has_tripped():
    css, rows = _three_running()
    before = css.view(np.uint8).copy()  # bytes: numpy's copy skips the padding
    assert group_trip(css) == -1
    assert np.array_equal(css.view(np.uint8), before)


def test_one_trip_latches_every_other_exciter_with_the_outputs_of_a_trip():
    css, rows = _three_running()
    for cs in rows:
        cs.u = 1.5  # what each tick commanded this sample
        cs.pid.integral = 0.2
    src = rows[1].safety
    src.trip, src.trip_t = TRIP_PRESSURE, 4.25
    rows[1].u, rows[1].mode, rows[1].manifold = 0.0, CONFIGURE, False  # its own tick did
    assert group_trip(css) == 1
    for k in (0, 2):
        cs, sf = rows[k], rows[k].safety
        assert (sf.trip, sf.trip_t, sf.trip_v1, sf.trip_v2) == (TRIP_GROUP, 4.25, 2.0,
                                                               float(TRIP_PRESSURE))
        assert cs.u == 0.0 and cs.mode == CONFIGURE and not cs.manifold
        assert not cs.loop_closed and cs.pid.integral == 0.0
    assert rows[1].safety.trip == TRIP_PRESSURE  # its own trip stays its own
    # a group trip alone is no source: nothing changes any more
    snap = css.view(np.uint8).copy()
    assert group_trip(css) == 1
    assert np.array_equal(css.view(np.uint8), snap)


def test_the_first_exciter_with_a_trip_of_its_own_is_the_source():
    css, rows = _three_running()
    rows[2].safety.trip = TRIP_PRESSURE
    rows[0].safety.trip = TRIP_GROUP  # a leftover group trip is not a source
    assert group_trip(css) == 2
    assert rows[1].safety.trip == TRIP_GROUP and rows[1].safety.trip_v1 == 3.0
    assert rows[0].safety.trip_v1 == 0.0  # an exciter already latched is left alone
    assert np.all(css["safety"]["trip"] != TRIP_NONE)
