"""Outer loop on the fake driver: buffered reference without regeneration, an external
servo controller behind it, the watchdog and a stopped stream."""

import numpy as np
import pytest

from hydromodal.analysis.harmonics import harmonics
from hydromodal.rig.base import N_RECORD
from hydromodal.runtime.controller import Controller
from tests.rig.daqmx.conftest import twin_rig
from tests.rig.daqmx.test_direct import _sine


@pytest.fixture
def cfg(ocfg):
    """The outer loop runs at the cDAQ example's 5120 S/s (NI 9234: 51.2 kS/s / n)."""
    return ocfg


def test_streams_are_buffered_without_regeneration_and_triggered_by_the_ai(cfg):
    rig, hw = twin_rig(cfg, "outer")
    rig.open()
    timing = {e[1]: e[2] for e in hw.log if e[0] == "timing"}
    assert timing == {"hydromodal-ao": "CONTINUOUS", "hydromodal-ai": "CONTINUOUS"}
    assert ("start_trigger", "hydromodal-ao", "/cDAQ1/ai/StartTrigger") in hw.log
    kinds = [e[0] for e in hw.log]
    assert kinds.index("watchdog") < kinds.index("task", kinds.index("close"))
    assert len(hw.ao_fifo) == rig.lag_samples
    rig.close()


def test_outer_loop_reaches_the_amplitude_with_the_compensator(cfg):
    rig, hw = twin_rig(cfg, "outer")
    ctl = Controller(cfg, rig=rig)
    ctl.set_compensator(True)
    data = _sine(ctl, 6.0, amp=0.004, f=4.0)
    assert not ctl.tripped and not hw.underflow
    h = harmonics(data["feedback_raw"][-5000:], cfg.controller.rate_hz, 4.0)
    assert abs(h.fundamental - 0.004) / 0.004 < 5e-4
    assert data.shape[0] == N_RECORD + len(rig.extra_fields) == N_RECORD + 2
    acc = data[-1][-5000:]  # accelerometer on the load: -(2 pi f)^2 x
    assert abs(np.ptp(acc) / 2 / ((2 * np.pi * 4.0) ** 2 * 0.004) - 1) < 0.02
    rig.close()


def test_a_host_stall_underflows_the_stream_and_the_watchdog_drops_the_interlock(cfg):
    """The AO stream underflows (reported on the AO task) and the watchdog drops the
    interlock; the reference is held where it was (NO_CHANGE), not sent to 0 V."""
    # (arming waits out the IEPE settling first: 4.8 s of hardware time)
    rig, hw = twin_rig(cfg, "outer", faults=[("host-stall", 5.8, 0.5)])
    ctl = Controller(cfg, rig=rig)
    _sine(ctl, 1.0)
    (x,) = hw.expirations
    assert x["time_s"] - x["last_reset_s"] <= rig.map.watchdog_timeout_s + hw.dt + 1e-9
    assert x["outputs"]["cDAQ1Mod3/port0/line0"] == 0
    assert ("watchdog_ao_states", "hydromodal-watchdog", ("cDAQ1Mod2/ao0",)) in hw.log
    (wd,) = hw.watchdogs
    assert wd.no_change == {"cDAQ1Mod2/ao0"} and "cDAQ1Mod2/ao0" not in wd.states
    kinds = [e.kind for e in ctl.events]
    assert "watchdog" in kinds and kinds.count("daq-error") == 1  # reported once
    assert ctl.tripped in ("watchdog", "daq-error") and not hw.twin.manifold_open
    (trip,) = [e for e in ctl.events if e.trip]
    assert trip.kind == ctl.tripped and "emergency stop" not in trip.message
    rig.close()
    assert hw.outputs["cDAQ1Mod2/ao0"] == 0.0 and not hw.reserved
