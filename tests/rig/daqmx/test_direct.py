"""Direct loop on the fake driver: task order, arming refusals, the same physics as the
twin, late samples, the watchdog catching a host stall."""

import numpy as np
import pytest

from hydromodal.control.params import Signal
from hydromodal.errors import RigError
from hydromodal.runtime.controller import Controller
from tests.rig.daqmx.conftest import twin_rig


def _sine(ctl, seconds, amp=0.004, f=4.0):
    ctl.advance(0.1)
    ctl.start_motion()
    ctl.advance(0.3)
    ctl.set_signal(Signal("sine", amp, f))
    ctl.start_signal()
    ctl.start_capture()
    ctl.advance(seconds)
    return ctl.stop_capture()


def test_watchdog_starts_before_any_task_commits_and_the_clock_is_hw_single_point(cfg):
    """The watchdog task is created first and started before any I/O task is committed
    or started; on an X Series it guards the amplifier enable and the manifold DO (its
    watchdog has no AO expiration states); the AI starts last."""
    rig, hw = twin_rig(cfg)
    rig.open()
    kinds = [e[0] for e in hw.log]
    assert kinds.index("watchdog") == 0
    wd_start = hw.log.index(("start", "hydromodal-watchdog"))
    commits = [i for i, e in enumerate(hw.log) if e[0] == "control" and e[2] == "TASK_COMMIT"]
    starts = [i for i, e in enumerate(hw.log) if e[0] == "start"]
    assert len(commits) == 4 and wd_start < min(commits) and wd_start == min(starts)
    timing = [e for e in hw.log if e[0] == "timing"]
    assert {e[2] for e in timing} == {"HW_TIMED_SINGLE_POINT"}
    assert not [e for e in hw.log if e[0] == "watchdog_ao_states"]
    assert ("watchdog_do_states", "hydromodal-watchdog",
            ("Dev1/port0/line0", "Dev1/port0/line2")) in hw.log
    # the AI task starts last: its clock drives the outputs
    assert [e[1] for e in hw.log if e[0] == "start"][-1] == "hydromodal-ai"
    rig.close()


def test_same_samples_as_the_embedded_twin(cfg):
    rig, hw = twin_rig(cfg)
    a = _sine(Controller(cfg, rig=rig), 1.0)
    b = _sine(Controller.on_twin(cfg), 1.0)
    assert a.shape == (b.shape[0] + 1, b.shape[1]) and rig.extra_fields == ("force",)
    np.testing.assert_allclose(a["feedback"], b["feedback"], rtol=0, atol=1e-12)
    np.testing.assert_allclose(a["reference"], b["reference"], rtol=0, atol=1e-15)
    assert hw.counts["wait"] == hw.k + 1 and rig.late_total == 0
    rig.close()


@pytest.mark.parametrize("fault, needle", [
    ("lvdt-rail", "LVDT reads"),
    ("lvdt-nan", "LVDT reading is not a number"),
    ("pressure-drop", "supply pressure 10.00 MPa outside the window"),
    ("estop", "the hardware E-stop is pressed"),
])
def test_arm_refuses_to_close_the_loop(cfg, fault, needle):
    rig, hw = twin_rig(cfg, faults=[(fault, 0.0)])
    rig.open()
    rig.read()
    with pytest.raises(RigError) as e:
        rig.arm()
    assert needle in str(e.value) and not rig.armed
    assert hw.outputs["Dev1/port0/line0"] == 0.0  # the manifold stayed closed
    rig.close()


def test_controller_propagates_the_refusal_before_the_valve_opens(cfg, monkeypatch):
    rig, hw = twin_rig(cfg)
    ctl = Controller(cfg, rig=rig)
    ctl.advance(0.05)
    ctl.enter_control()
    ctl.set_manifold(True)
    ctl.advance(0.05)
    # the conditioner reads its rail only when arming looks (the tick has not seen it)
    monkeypatch.setattr(rig.hw, "read_ai", lambda n=None: [5.0, 7.0, 0.0, 0.0])
    with pytest.raises(RigError, match="LVDT reads 5.000 V"):
        ctl.set_valve(True)
    assert not ctl.valve_on and not rig.armed
    rig.close()


def test_late_samples_are_counted_and_n_in_a_row_trip(cfg):
    rig, hw = twin_rig(cfg, faults=[("late", 0.6, 3)])
    ctl = Controller(cfg, rig=rig)
    _sine(ctl, 0.5)
    assert rig.late_total == 3 and rig.max_late_run == 3 and not ctl.tripped
    assert rig.timing_summary()["late_samples"] == 3
    rig.close()

    rig, hw = twin_rig(cfg, faults=[("late", 0.6, 5)])  # late_trip_count = 5
    ctl = Controller(cfg, rig=rig)
    _sine(ctl, 0.5)
    assert rig.late_total == 5
    ev = [e for e in ctl.events if e.kind == "late-samples"]
    assert len(ev) == 1 and "5 late samples in a row" in ev[0].message
    # the rig's trip enters the tick's latch through the E-stop input and is named
    # after its real cause: one trip event, no "emergency stop"
    assert ev[0].trip and ctl.tripped == "late-samples"
    assert [e.kind for e in ctl.events if e.trip] == ["late-samples"]
    assert not any("emergency stop" in e.message for e in ctl.events)
    assert hw.outputs["Dev1/ao0"] == 0.0 and hw.outputs["Dev1/port0/line0"] == 0.0
    rig.close()


def test_watchdog_catches_a_host_stall_mid_dwell(cfg):
    rig, hw = twin_rig(cfg, faults=[("host-stall", 1.0, 0.5)])
    ctl = Controller(cfg, rig=rig)
    _sine(ctl, 1.0)
    (x,) = hw.expirations
    timeout = rig.map.watchdog_timeout_s
    assert x["time_s"] - x["last_reset_s"] <= timeout + hw.dt + 1e-9
    assert x["time_s"] < 1.0 + timeout + 0.01 + hw.dt  # well inside the stall
    # the amplifier enable and the manifold forced low (the X Series AO is not guarded)
    assert x["outputs"]["Dev1/port0/line2"] == 0.0 and x["outputs"]["Dev1/port0/line0"] == 0.0
    (trip,) = [e for e in ctl.events if e.trip]
    assert trip.kind == "watchdog" and "DAQmx watchdog expired" in trip.message
    assert ctl.tripped == "watchdog"
    assert not hw.twin.manifold_open
    ctl.shutdown()
    rig.close()
    assert hw.outputs["Dev1/ao0"] == 0.0 and not hw.reserved  # every task released


def test_rearming_after_an_expiry_clears_it(cfg):
    rig, hw = twin_rig(cfg, faults=[("host-stall", 0.2, 0.3)])
    rig.open()
    rig.arm()
    rig.write(0.0, True)
    for _ in range(int(0.6 / hw.dt)):
        rig.read()
        rig.write(0.0, True)
    rig.service()
    assert rig.watchdog_expired and hw.expirations
    rig.arm()
    assert not rig.watchdog_expired and ("clear_expiration", "hydromodal-watchdog") in hw.log
    rig.close()


def test_an_expiry_while_nothing_is_driven_is_cleared_without_a_trip(cfg):
    """E.g. the gap between opening the rig and the first block of a slow start-up."""
    rig, hw = twin_rig(cfg, faults=[("host-stall", 0.2, 0.3)])
    rig.open()
    for _ in range(int(0.6 / hw.dt)):
        rig.read()
        rig.write(0.0, False)
        if _ % 50 == 0:
            rig.service()
    assert hw.expirations and not rig.watchdog_expired
    (ev,) = rig.pop_events()
    assert ev[0] == "watchdog" and "while disarmed" in ev[1]
    rig.close()


def test_paced_fake_counts_real_host_lateness(cfg):
    """Paced to the wall clock, a real sleep of the host makes late samples (counted)."""
    import time

    rig, hw = twin_rig(cfg, pace=True)
    rig.open()
    for i in range(200):
        rig.read()
        rig.write(0.0, False)
        if i == 100:
            time.sleep(0.01)  # 50 sample periods at 5 kHz
    assert rig.late_total >= 1 and hw.k >= 200 + 40
    rig.close()
