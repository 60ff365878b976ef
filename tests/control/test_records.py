"""The controller's records are the components' declared dtypes, nested; fields are
typed (bool / int / float / sub-arrays) and the tick's writes reach the slow side."""

import math
import pickle

import numpy as np
import pytest

from hydromodal.config import RigConfig
from hydromodal.control import acquisition, compensator, generator, pid, safety, tick
from hydromodal.control.params import controller_params, controller_state
from hydromodal.control.records import CONTROLLER_PARAMS, CONTROLLER_STATE, Record

COMPONENTS = {
    "acq": (acquisition.ACQ_PARAMS, acquisition.ACQ_STATE),
    "gen": (generator.GEN_PARAMS, generator.GEN_STATE),
    "comp": (compensator.COMP_PARAMS, compensator.COMP_STATE),
    "pid": (pid.PID_PARAMS, pid.PID_STATE),
    "safety": (safety.SAFETY_PARAMS, safety.SAFETY_STATE),
}


def test_records_nest_what_the_components_declare():
    for name, (p, s) in COMPONENTS.items():
        assert CONTROLLER_PARAMS.fields[name][0] == p
        assert CONTROLLER_STATE.fields[name][0] == s
    own_p = [n for n, *_ in tick.TICK_PARAM_FIELDS]
    own_s = [n for n, *_ in tick.TICK_STATE_FIELDS]
    assert list(CONTROLLER_PARAMS.names) == own_p + list(COMPONENTS)
    assert list(CONTROLLER_STATE.names) == own_s + list(COMPONENTS)
    cp, cs = controller_params(RigConfig()), controller_state()
    assert cp.dtype.fields.keys() == CONTROLLER_PARAMS.fields.keys()
    assert cs.dtype.fields.keys() == CONTROLLER_STATE.fields.keys()


def _all_names(dt, prefix=""):
    for n in dt.names:
        sub = dt.fields[n][0]
        yield prefix + n, sub
        if sub.names:
            yield from _all_names(sub, prefix + n + ".")


def test_every_field_is_an_attribute_and_typos_raise():
    cp, cs = controller_params(RigConfig()), controller_state()
    for rec, dt in ((cp, CONTROLLER_PARAMS), (cs, CONTROLLER_STATE)):
        for path, sub in _all_names(dt):
            *parents, leaf = path.split(".")
            assert leaf not in Record.__slots__ + ("dtype", "copy"), path
            r = rec
            for p in parents:
                r = getattr(r, p)
            v = getattr(r, leaf)
            if sub.names:
                assert isinstance(v, Record) and v.dtype == sub
            elif sub.subdtype is not None:
                assert isinstance(v, np.ndarray) and v.shape == sub.shape
            else:
                assert type(v) is {"b": bool, "i": int, "f": float}[sub.kind], path
    with pytest.raises(AttributeError):
        cp.pid.kP = 3.0  # noqa: B010 (a typo)


def test_flags_are_bool_counts_and_enums_are_int_buffers_are_subarrays():
    cp, cs = controller_params(RigConfig(), runtime=True), controller_state()
    assert CONTROLLER_PARAMS.fields["valve_on"][0] == np.bool_
    assert CONTROLLER_PARAMS.fields["mode"][0].kind == "i"
    for f in ("on", "estop"):
        assert cp.safety.dtype.fields[f][0] == np.bool_
    for f in ("reset_seq", "heartbeat", "fe_ticks", "acc_lag", "hb_ticks"):
        assert cp.safety.dtype.fields[f][0].kind == "i", f
    assert cp.gen.dtype.fields["kind"][0].kind == "i"
    assert cp.gen.dtype.fields["run"][0] == np.bool_
    assert cp.comp.dtype.fields["reset_seq"][0].kind == "i"
    assert cs.safety.dtype.fields["trip"][0].kind == "i"
    assert cs.gen.dtype.fields["fade"][0].kind == "i"
    assert cs.gen.dtype.fields["running"][0] == np.bool_
    assert cs.comp.dtype.fields["converged"][0] == np.bool_
    assert cs.safety.ring.shape == (safety.RING_LEN,)
    assert cs.safety.af.shape == (safety.ACC_SECTIONS, acquisition.BIQUAD_MEMORY)
    assert cp.safety.af.shape == (safety.ACC_SECTIONS, acquisition.BIQUAD_COEFFS)
    assert cp.acq.lowpass.shape == (acquisition.BIQUAD_COEFFS,)
    assert cp.safety.on and not cp.valve_on and cp.mode == tick.CONFIGURE
    assert cp.safety.hb_ticks == round(RigConfig().safety.heartbeat_timeout_s * 5000)


def test_tick_writes_reach_the_record_and_a_reset_through_it_takes():
    cfg = RigConfig()
    cp, cs = controller_params(cfg), controller_state()
    assert not cs.init
    for _ in range(50):
        tick.tick(cs, cp, 0.1, 2e7, cp.dt)
    assert cs.init and cs.mode == tick.CONTROL and cs.loop_closed and cs.manifold
    assert cs.t == pytest.approx(50 * cp.dt)
    assert cs.acq.lowpass[0] == 0.1  # x1: the last reading
    pid.reset_pid(cs.pid)  # a component reset through the nested record
    assert cs.pid.integral == 0.0 and cs.pid.d == 0.0
    safety.reset_monitors(cs.safety)
    assert cs.safety.ring_pos == 0
    # the slow side writes a field, the compiled tick sees it
    cp.safety.estop = True
    cp.safety.on = True
    tick.tick(cs, cp, 0.1, 2e7, cp.dt)
    assert cs.safety.trip == safety.TRIP_ESTOP and cs.mode == tick.CONFIGURE
    assert cs.u == 0.0 and not cs.manifold
    cp.safety.estop = False
    cp.safety.reset_seq += 1  # an event: a counter
    tick.tick(cs, cp, 0.1, 2e7, cp.dt)
    assert cs.safety.trip == safety.TRIP_NONE and cs.safety.reset_seen == 1


def test_a_copied_record_is_independent():
    cp = controller_params(RigConfig())
    c2 = cp.copy()
    for _ in range(20):  # byte for byte, padding included (numpy's copy skips it)
        assert cp.copy().array.tobytes() == cp.array.tobytes()
    c2.pid.kp = 123.0
    assert cp.pid.kp != 123.0 and not math.isnan(cp.pid.kp)
    assert pickle.loads(pickle.dumps(cp)).pid.kp == cp.pid.kp


def test_a_record_argument_passes_by_reference():
    """The compiled tick writes the caller's record (no copy): its time advances by one
    period per call.  (Its cost is measured by benchmarks/bench_closed_loop.py; no unit
    test depends on wall time.)"""
    cp, cs = controller_params(RigConfig()), controller_state()
    for _ in range(3):
        tick.tick(cs, cp, 0.1, 2e7, cp.dt)
    assert cs.t == pytest.approx(3 * cp.dt)
