import json
import math

import numpy as np
import pytest

from hydromodal.config import RigConfig
from hydromodal.control.params import Signal
from hydromodal.errors import InputError
from hydromodal.rig.base import RECORD_FIELDS
from hydromodal.runtime.controller import Controller, ControllerState
from hydromodal.runtime.faults import parse_fault

F = {name: k for k, name in enumerate(RECORD_FIELDS)}


def _ctl(**kw):
    blocks = []
    ctl = Controller.on_twin(RigConfig(), on_block=blocks.append, **kw)
    return ctl, blocks


def test_power_on_state():
    ctl, blocks = _ctl()
    ctl.advance(0.1)
    assert ctl.state == "CONFIGURE"
    assert not ctl.valve_on and not ctl.manifold_on and not ctl.compensator_on
    d = np.concatenate(blocks, axis=1)
    assert np.all(d[F["command"]] == 0.0) and np.all(d[F["manifold"]] == 0.0)


def test_switches_need_control():
    ctl, _ = _ctl()
    with pytest.raises(InputError, match="CONTROL"):
        ctl.set_valve(True)
    with pytest.raises(InputError, match="CONTROL"):
        ctl.set_manifold(True)
    with pytest.raises(InputError, match="CONTROL"):
        ctl.start_signal()


def test_entering_control_restores_default_gains_and_is_bumpless():
    cfg = RigConfig()
    ctl, blocks = _ctl()
    ctl.rig.z.x = 0.02  # the piston rests 20 mm off centre at power-on
    ctl.advance(0.1)
    ctl.cp.pid.kp = 3.0  # leftover gain from an earlier session
    ctl.start_motion()
    ctl.advance(3.5)
    assert ctl.cp.pid.kp == cfg.controller.kp
    d = np.concatenate(blocks, axis=1)
    on = d[F["mode"]] > 0.5
    # the reference starts at the measured position: no jump of reference or command ...
    k = int(np.argmax(on))
    assert d[F["reference"]][k] == pytest.approx(0.02, abs=1e-4)
    assert abs(d[F["command"]][k]) < 1e-3
    assert np.max(np.abs(np.diff(d[F["command"]][on]))) < 5e-3
    # ... then ramps at generator.offset_rate_m_s to the commanded offset (0)
    assert np.max(np.abs(np.diff(d[F["reference"]]))) * 5000 < 1.9 * cfg.generator.offset_rate_m_s
    assert abs(d[F["position"]][-1]) < 1e-5


def test_gain_change_while_moving_is_bumpless():
    ctl, blocks = _ctl()
    ctl.advance(0.1)
    ctl.start_motion()
    ctl.advance(0.2)
    ctl.set_signal(Signal("sine", 0.01, 2.0))
    ctl.start_signal()
    ctl.advance(2.0)
    blocks.clear()
    ctl.set_gains(2.0 * ctl.cfg.controller.kp, math.inf, 0.002)
    ctl.advance(0.5)
    u = np.concatenate(blocks, axis=1)[F["command"]]
    # a jump of Kp x2 (2.9 -> 5.8) on a ~mm error would step the command by volts; it is smooth
    assert np.max(np.abs(np.diff(u))) < 0.05


def test_bad_gains_refused_and_nothing_changes():
    ctl, _ = _ctl()
    before = ctl.cp.copy()
    for kp, ti, td in ((-1, math.inf, 0), (2000, math.inf, 0), (float("nan"), 1, 0),
                       (1, 0, 0), (1, math.inf, -0.1), (1, math.inf, math.inf)):
        with pytest.raises(InputError):
            ctl.set_gains(kp, ti, td)
    assert ctl.cp.array.tobytes() == before.array.tobytes()  # every field, bit for bit


def test_signal_validation_and_kind_change_while_running():
    ctl, _ = _ctl()
    ctl.advance(0.1)
    ctl.start_motion()
    ctl.advance(0.1)
    with pytest.raises(InputError, match="stroke"):
        ctl.set_signal(Signal("sine", 0.2, 1.0))
    ctl.set_signal(Signal("sine", 0.005, 2.0))
    ctl.start_signal()
    ctl.advance(0.5)
    with pytest.raises(InputError, match="stop the sine"):
        ctl.set_signal(Signal("step", 0.005))
    ctl.stop_signal()
    assert ctl.run_until(lambda c: not c.running, 5.0)
    ctl.set_signal(Signal("step", 0.005))


def test_fault_spec_parsing():
    assert parse_fault("estop@2.5") == ("estop", 2.5, None)
    assert parse_fault("pressure-drop@1=15e6") == ("pressure-drop", 1.0, 15e6)
    for bad in ("estop", "nope@1", "estop@-1", "estop@x", "overrun@1=nan"):
        with pytest.raises(InputError):
            parse_fault(bad)


def test_status_and_timing():
    ctl, _ = _ctl()
    ctl.advance(0.2)
    snap = ctl.snapshot()
    assert snap.state is ControllerState.CONFIGURE and snap.trip is None
    assert snap.timing["ticks"] == 1000
    assert snap.timing["mean_tick_us"] > 0
    st = ctl.status()  # the panel's dict: the old keys, the state as its name
    assert st["mode"] == "CONFIGURE" and st["requested_mode"] == "CONFIGURE"
    assert st["signal"] == {"kind": "hold", "amplitude_m": 0.0, "frequency_hz": 0.0,
                            "offset_m": 0.0}
    assert math.isinf(st["ti_s"]) and st["kp"] == snap.kp
    j = snap.to_json()  # strict JSON: Ti = inf as "inf", the unset error as null
    json.dumps(j, allow_nan=False)
    assert j["ti_s"] == "inf" and j["compensator_error"] is None and j["mode"] == "CONFIGURE"


def test_the_state_is_an_enum_that_reads_as_its_name():
    ctl, _ = _ctl()
    ctl.close_loop()
    assert ctl.state is ControllerState.CONTROL and ctl.mode == "CONTROL"
    assert ctl.requested_state is ControllerState.CONTROL
    assert json.dumps({"m": ctl.state}) == '{"m": "CONTROL"}'


def test_per_sample_path_matches_block_path():
    """The hardware-like path (read -> tick -> write per sample) equals the compiled one,
    column for column: every recorded value belongs to the same instant on both."""
    res = []
    for per_sample in (False, True):
        ctl, blocks = _ctl(per_sample=per_sample)
        ctl.advance(0.1)
        ctl.start_motion()
        ctl.advance(0.1)
        ctl.set_signal(Signal("sine", 0.005, 5.0))
        ctl.start_signal()
        ctl.advance(0.5)
        res.append(np.concatenate(blocks, axis=1))
    a, b = res
    assert np.max(np.abs(a[F["reference"]])) > 4e-3  # it moved
    for name in ("time", "reference", "feedback", "feedback_raw", "error", "command", "mode",
                 "valve_current", "manifold", "supply_pressure", "trip"):
        np.testing.assert_allclose(a[F[name]], b[F[name]], rtol=0, atol=1e-12, err_msg=name)


def test_switching_the_valve_on_off_centre_is_bumpless():
    """Piston resting 30 mm off centre, CONTROL and manifold first, valve switched on
    0.5 s later: the reference held the measured position while the loop was open, so
    closing it neither kicks the derivative nor steps the error (it was a 10 V kick
    and then an acceleration trip)."""
    ctl, blocks = _ctl()
    ctl.rig.z.x = 0.03
    ctl.advance(0.05)
    ctl.enter_control()
    ctl.set_manifold(True)
    ctl.advance(0.5)
    blocks.clear()
    ctl.set_valve(True)
    ctl.advance(0.1)
    d = np.concatenate(blocks, axis=1)
    assert ctl.tripped is None
    assert np.max(np.abs(d[F["command"]])) < 0.05
    assert d[F["reference"]][0] == pytest.approx(0.03, abs=1e-4)
