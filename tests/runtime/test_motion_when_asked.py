"""Issue 11, "motion only when asked": nothing moves unless the operator asks while the
loop can move, and opening the loop while moving fades out first."""

import numpy as np
import pytest

from hydromodal.config import RigConfig
from hydromodal.control.params import Signal
from hydromodal.errors import InputError
from hydromodal.rig.base import RECORD_FIELDS
from hydromodal.runtime.controller import Controller

F = {name: k for k, name in enumerate(RECORD_FIELDS)}


def _ctl():
    blocks = []
    ctl = Controller.on_twin(RigConfig(), on_block=blocks.append)
    ctl.advance(0.05)
    return ctl, blocks


def _data(blocks):
    return np.concatenate(blocks, axis=1)


def _moving_sine(ctl):
    ctl.start_motion()
    ctl.advance(0.1)
    ctl.set_signal(Signal("sine", 0.01, 2.0))
    ctl.start_signal()
    ctl.advance(2.5)
    assert ctl.running and not ctl.tripped


def test_start_with_the_valve_off_is_refused_and_the_valve_never_starts_motion():
    ctl, blocks = _ctl()
    ctl.enter_control()
    ctl.set_manifold(True)
    ctl.set_signal(Signal("sine", 0.01, 2.0))
    with pytest.raises(InputError, match="servovalve is OFF"):
        ctl.start_signal()
    assert not ctl.cp.gen.run
    ctl.advance(0.5)
    blocks.clear()
    ctl.set_valve(True)  # the old behaviour: the sine started by itself ~1 s later
    ctl.advance(3.0)
    d = _data(blocks)
    assert not ctl.running and ctl.tripped is None
    assert np.ptp(d[F["reference"]]) < 1e-6 and np.max(np.abs(d[F["position"]])) < 1e-4


def test_start_refused_in_configure_and_with_the_manifold_off():
    ctl, _ = _ctl()
    with pytest.raises(InputError, match="select CONTROL"):
        ctl.start_signal()
    ctl.enter_control()
    with pytest.raises(InputError, match="manifold is OFF"):
        ctl.start_signal()


def test_valve_on_with_the_manifold_closed_says_open_the_manifold_first():
    ctl, _ = _ctl()
    ctl.rig.z.x = 0.02  # off centre: this used to end in an lvdt-stuck trip
    ctl.enter_control()
    with pytest.raises(InputError, match="open the manifold first"):
        ctl.set_valve(True)
    ctl.advance(1.0)
    assert ctl.tripped is None and not ctl.valve_on


def test_manifold_on_never_starts_motion():
    ctl, blocks = _ctl()
    ctl.enter_control()
    ctl.cp.gen.run = True  # a stale run request left in the settings
    ctl.set_manifold(True)
    ctl.set_valve(True)
    ctl.advance(2.0)
    assert not ctl.running
    assert np.max(np.abs(_data(blocks)[F["position"]])) < 1e-4


@pytest.mark.parametrize("how", ["valve", "configure", "manifold"])
def test_opening_the_loop_while_moving_fades_out_first(how):
    cfg = RigConfig()
    ctl, blocks = _ctl()
    _moving_sine(ctl)
    blocks.clear()
    {"valve": lambda: ctl.set_valve(False), "configure": ctl.enter_configure,
     "manifold": lambda: ctl.set_manifold(False)}[how]()
    assert ctl.opening is not None and ctl.valve_on  # not opened at once
    ctl.advance(4.0)
    assert ctl.tripped is None, ctl.events[-1]
    assert ctl.opening is None and not ctl.valve_on and not ctl.running
    if how == "configure":
        assert ctl.state == "CONFIGURE"
    if how != "valve":
        assert not ctl.manifold_on
    d = _data(blocks)
    acc = d[F["acceleration"]]
    assert np.max(np.abs(acc)) < cfg.limits.max_acceleration_m_s2
    closed = d[F["mode"]] > 0.5
    # the command was never stepped while the piston moved
    assert np.max(np.abs(np.diff(d[F["command"]]))) < 0.1
    # the piston ends at rest near the centre
    assert abs(d[F["position"]][-1]) < 5e-4 and closed[0]


def test_valve_on_again_during_the_fade_withdraws_the_request():
    ctl, _ = _ctl()
    _moving_sine(ctl)
    ctl.set_valve(False)
    ctl.set_valve(True)
    ctl.advance(3.0)
    assert ctl.opening is None and ctl.valve_on and not ctl.running


def test_withdrawn_manifold_off_leaves_no_stale_request():
    ctl, _ = _ctl()
    _moving_sine(ctl)
    ctl.set_manifold(False)  # waits for the fade, then valve and manifold OFF
    ctl.set_valve(True)  # withdrawn
    ctl.advance(3.0)
    assert ctl.valve_on and ctl.manifold_on
    ctl.set_signal(Signal("sine", 0.01, 2.0))
    ctl.start_signal()
    ctl.advance(2.0)
    ctl.set_valve(False)  # only the valve this time
    ctl.advance(3.0)
    assert not ctl.valve_on and ctl.manifold_on and ctl.tripped is None


def test_estop_during_the_fade_out_acts_at_once():
    ctl, _ = _ctl()
    _moving_sine(ctl)
    ctl.enter_configure()
    ctl.estop()
    ctl.advance(0.01)
    assert ctl.tripped == "estop" and ctl.opening is None
    assert ctl.cs.u == 0.0
