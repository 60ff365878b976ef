"""Issue 20: what NI documents, the fake now refuses too, and the backends cope with it.

One test (or two) per numbered item of the issue; each fails on the backends before the
fix (checked with the fixed fake behind the old backends, docs/hardware.md)."""

import dataclasses
import math
import time

import numpy as np
import pytest

from hydromodal.analysis.frf import fourier_coefficient
from hydromodal.errors import ConfigError, RigError
from hydromodal.rig.base import N_RECORD
from hydromodal.rig.daqmx import channel_map_for
from hydromodal.rig.daqmx.direct import DirectRig
from hydromodal.rig.daqmx.driver import device_table
from hydromodal.rig.daqmx.fake import FakeDaqError, FakeHardware, fake_driver
from hydromodal.rig.daqmx.outer import OuterLoopRig
from hydromodal.rig.daqmx.timing import LATE_CODES
from hydromodal.runtime.controller import Controller
from tests.rig.daqmx.conftest import twin_rig
from tests.rig.daqmx.test_direct import _sine


def _rig(cfg, topology="direct", chmap=None, **fake):
    """A rig on a fake built with ``fake`` options (``clock``, ``commit_s``, ...)."""
    chmap = chmap or channel_map_for(None, cfg, "daqmx-twin", topology)
    hw = FakeHardware(cfg, chmap, **fake)
    cls = DirectRig if topology == "direct" else OuterLoopRig
    return cls(cfg, chmap, fake_driver(hw), fault_sink=hw,
               fault_kinds=("host-stall", "late")), hw


# ---- 1. the X Series watchdog has no AO expiration states ---------------------------------
def test_x_series_watchdog_refuses_ao_states_and_the_amplifier_enable_guards(cfg):
    rig, hw = twin_rig(cfg, faults=[("host-stall", 0.6, 0.3)])
    wd = fake_driver(hw).WatchdogTask("Dev1", "w", timeout=0.1)
    with pytest.raises(FakeDaqError) as e:
        wd.cfg_watchdog_ao_expir_states([fake_driver(hw).AOExpirationState(
            "Dev1/ao0", 0.0, fake_driver(hw).constants.WatchdogAOExpirState.VOLTAGE)])
    assert e.value.error_code == -200197
    ctl = Controller(cfg, rig=rig)
    _sine(ctl, 0.5)
    assert rig.guard.ao_state == "" and rig.guard.do_roles == ("manifold", "amp_enable")
    (x,) = hw.expirations
    assert x["outputs"]["Dev1/port0/line2"] == 0.0  # the amplifier enable dropped
    assert not hw._output_on("amp_enable") and ctl.tripped == "watchdog"
    rig.close()


def test_a_direct_map_without_a_command_guard_is_refused_on_x_series(cfg):
    chmap = channel_map_for(None, cfg, "daqmx-twin", "direct")
    digital = {k: v for k, v in chmap.digital.items() if k != "amp_enable"}
    rig, hw = _rig(cfg, chmap=dataclasses.replace(chmap, digital=digital))
    with pytest.raises(ConfigError, match=r"its watchdog sets DIO/PFI lines only.*"
                                          r"\[daqmx.amp_enable\]"):
        rig.open()
    assert not [e for e in hw.log if e[0] in ("task", "watchdog")]


# ---- 2. the outer loop must not underflow before its first block -------------------------
def test_outer_streams_start_at_the_first_block_on_the_wall_clock(ocfg):
    """On the wall clock the AO drains its queue whether the host reads or not: the
    streams must not start before the first block.  (At the 9234's slowest rate, 51.2
    kS/s / 31, so that the fake itself keeps up with the wall clock on a loaded host.)"""
    rate = 51200.0 / 31
    cfg = dataclasses.replace(ocfg, controller=dataclasses.replace(ocfg.controller,
                                                                   rate_hz=rate))
    chmap = dataclasses.replace(channel_map_for(None, cfg, "daqmx-twin", "outer"),
                                sample_rate_hz=rate)
    rig, hw = _rig(cfg, "outer", chmap=chmap, clock="wall")
    ctl = Controller(cfg, rig=rig)  # opens the rig
    time.sleep(0.06)  # set-up before the first block: 3 x the queue, < the watchdog's
    hw.poll()
    # nothing generated yet: the queue is whole when the first block comes (how fast the
    # host then keeps up is this host's load, not asserted here)
    assert not hw.clock_running and hw.ao_generated == 0 and not hw.underflow
    assert len(hw.ao_fifo) == rig.lag_samples
    ctl.advance(rig.block * rig.dt)  # the first block starts the streams
    assert hw.clock_running and rig.hw.streams_started
    rig.close()


def test_an_underflow_is_reported_on_the_ao_task_not_on_the_ai_read(ocfg):
    rig, hw = _rig(ocfg, "outer")
    rig.open()
    rig.hw.start_streams()
    rig.hw.read_ai(rig.lag_samples + 5)  # the AI reads on; the queue ran dry
    assert hw.underflow
    with pytest.raises(FakeDaqError) as e:
        rig.hw.write_reference([0.0] * rig.block)
    assert e.value.error_code == -200290
    rig.close()


# ---- 3. the NI 9234 coerces its rate -------------------------------------------------------
def test_a_coerced_rate_is_refused_before_anything_runs(cfg):
    chmap = dataclasses.replace(channel_map_for(None, cfg, "daqmx-twin", "outer"),
                                sample_rate_hz=0.0)  # the controller's 5000 S/s
    rig, hw = _rig(cfg, "outer", chmap=chmap)
    with pytest.raises(RigError, match=r"AI task \(cDAQ1Mod1, cDAQ1Mod4\) commits 5120 S/s "
                                       r"for the 5000 S/s asked"):
        rig.open()
    assert not [e for e in hw.log if e[0] == "start"] and not hw.reserved


def test_the_fake_coerces_as_the_9234_does(ocfg):
    ni = fake_driver(FakeHardware(ocfg, channel_map_for(None, ocfg, "daqmx-twin", "outer")))
    t = ni.Task("t")
    t.ai_channels.add_ai_voltage_chan("cDAQ1Mod4/ai1", min_val=-5.0, max_val=5.0)
    for asked, got in [(5000.0, 5120.0), (51200.0, 51200.0), (2000.0, 51200 / 25),
                       (10000.0, 51200 / 5)]:
        t.timing.cfg_samp_clk_timing(asked, sample_mode=ni.constants.AcquisitionType.CONTINUOUS)
        assert t.timing.samp_clk_rate == pytest.approx(got)


# ---- 4. watchdog timing during the opening, and a cDAQ locked until reset ------------------
def test_the_watchdog_does_not_expire_while_slow_tasks_are_committed(ocfg):
    """A cDAQ (its watchdog must start before any task is reserved): four commits of
    0.12 s outlast a 0.3 s timeout unless the timer is reset between them."""
    chmap = dataclasses.replace(channel_map_for(None, ocfg, "daqmx-twin", "outer"),
                                watchdog_timeout_s=0.3)
    rig, hw = _rig(ocfg, "outer", chmap=chmap, clock="wall", commit_s=0.12)
    rig.open()
    assert not rig.hw.watchdog_expired() and hw.expirations == []
    time.sleep(0.45)  # the host stops: the timer runs on the wall clock
    assert rig.hw.watchdog_expired() and hw.expirations[0]["wall"]
    rig.close()


def test_a_cdaq_expiry_is_recovered_by_a_chassis_reset(ocfg):
    rig, hw = twin_rig(ocfg, "outer", faults=[("host-stall", 5.8, 0.5)])
    ctl = Controller(ocfg, rig=rig)
    _sine(ctl, 1.0)
    assert hw.expirations and "cDAQ1" in hw.locked_devices
    with pytest.raises(FakeDaqError) as e:
        rig.hw.clear_watchdog()
    assert e.value.error_code == -201478
    rig.arm()  # the recovery: tasks closed, the chassis reset, the tasks opened again
    assert hw.devices["cDAQ1"].resets == 1 and "cDAQ1" not in hw.locked_devices
    assert any("cDAQ1 reset" in e[1] for e in rig.pop_events())
    rig.safe()
    rig.close()
    assert not hw.reserved and not hw.watchdogs


# ---- 5. late codes -------------------------------------------------------------------------
def test_late_codes_of_read_and_write_count_as_late():
    assert {-201027, -200843, -209805, -209802, -209803} <= LATE_CODES
    assert {201027, 200843, 209802} <= LATE_CODES  # the same, as warnings


def test_a_late_sample_is_counted_not_raised(cfg):
    rig, hw = twin_rig(cfg, faults=[("late", 0.6, 1)])
    ctl = Controller(cfg, rig=rig)
    _sine(ctl, 0.5)
    assert ("late_to_warnings", "hydromodal-ai") in hw.log
    assert rig.late_total == 1 and not ctl.tripped
    rig.close()


def test_late_errors_left_as_errors_by_the_driver_are_counted_too(cfg):
    chmap = channel_map_for(None, cfg, "daqmx-twin", "direct")
    hw = FakeHardware(cfg, chmap, faults=[("host-stall", 0.6, 0.002)])  # 10 clocks
    ni = dataclasses.replace(fake_driver(hw), convert_late_errors_to_warnings=None)
    rig = DirectRig(cfg, chmap, ni, fault_sink=hw, fault_kinds=("host-stall", "late"))
    ctl = Controller(cfg, rig=rig)
    _sine(ctl, 0.5)  # the read after the stall raises -201027: held and counted
    assert rig.late_total == 1 and not ctl.tripped
    rig.close()


# ---- 6. per-sample cost: no channel attribute queried per sample ---------------------------
def test_the_per_sample_path_queries_no_channel_attribute(cfg):
    rig, hw = twin_rig(cfg)
    ctl = Controller(cfg, rig=rig)
    _sine(ctl, 0.1)
    q0, w0 = hw.counts["attr_queries"], hw.counts["wait"]
    ctl.advance(0.2)
    assert hw.counts["wait"] - w0 == 1000
    assert hw.counts["attr_queries"] == q0  # Task.read/write would query 7 per sample
    rig.close()


# ---- 7. device queries and capabilities ----------------------------------------------------
def test_the_device_table_asks_each_device_only_what_it_has(cfg):
    hw = FakeHardware(cfg, channel_map_for(None, cfg, "daqmx-twin", "direct"))
    with pytest.raises(FakeDaqError):
        _ = hw.devices["cDAQ1"].ai_voltage_rngs  # a chassis: not supported (-200197)
    t = device_table(fake_driver(hw))
    assert t["cDAQ1"]["ai_ranges"] == [] and t["cDAQ1Mod3"]["do"]
    assert t["Dev1"]["hwtsp_ai"] and t["Dev1"]["hwtsp_ao"]
    assert not t["cDAQ1Mod1"]["hwtsp_ai"] and not t["cDAQ1Mod2"]["hwtsp_ao"]


def test_a_direct_loop_on_c_series_is_refused_by_the_capability_check(cfg):
    import tomllib

    from hydromodal.rig.daqmx import EXAMPLE_MAPS
    from hydromodal.rig.daqmx.channels import parse_channel_map

    t = tomllib.loads(EXAMPLE_MAPS["direct"].read_text())["daqmx"]
    t["lvdt"]["channel"] = "cDAQ1Mod1/ai0"
    rig, hw = _rig(cfg, chmap=parse_channel_map(t, "rig.toml", cfg))
    with pytest.raises(ConfigError, match=r"rig.toml: \[daqmx\] topology = \"direct\" needs "
                                          r"hardware-timed single point on the AI of "
                                          r"cDAQ1Mod1 \(NI 9205 offers FINITE, CONTINUOUS\)"):
        rig.open()
    assert not [e for e in hw.log if e[0] == "task"]


# ---- 8. ways out ---------------------------------------------------------------------------
def test_the_outer_reference_is_held_when_the_watchdog_expires(ocfg):
    rig, hw = twin_rig(ocfg, "outer")
    rig.open()
    (wd,) = hw.watchdogs
    assert wd.no_change == {"cDAQ1Mod2/ao0"} and wd.states == {"cDAQ1Mod3/port0/line0": 0.0}
    rig.close()


def test_ctrl_c_inside_safe_still_drops_the_do_and_closes_the_watchdog(cfg, monkeypatch):
    rig, hw = twin_rig(cfg)
    ctl = Controller(cfg, rig=rig)
    _sine(ctl, 0.1)
    assert hw.outputs["Dev1/port0/line0"] == 1.0 and hw.outputs["Dev1/port0/line2"] == 1.0

    def interrupt(vals):
        raise KeyboardInterrupt

    monkeypatch.setattr(rig.hw.ao, "_write", interrupt)  # Ctrl-C on the AO write
    with pytest.raises(KeyboardInterrupt):
        rig.close()
    assert hw.outputs["Dev1/port0/line0"] == 0.0 and hw.outputs["Dev1/port0/line2"] == 0.0
    assert not hw.watchdogs and not hw.reserved
    assert [e[1] for e in hw.log if e[0] == "close"][-1] == "hydromodal-watchdog"


# ---- the EMA: the 9234's delay and the IEPE settling ---------------------------------------
def test_the_9234_delay_is_modelled_and_reported(ocfg):
    """The IEPE channel returns the acceleration 38.4 / fs + 3 us late: against the same
    run with the delay taken out of the fake, its phase at f lags by 360 f tau."""
    tau = 38.4 / 5120 + 3e-6
    f, fs, rows = 4.0, ocfg.controller.rate_hz, []
    for delayed in (True, False):
        rig, hw = twin_rig(ocfg, "outer")
        assert rig.extra_fields == ("force", "acc_load")
        assert rig.input_delay_s() == (0.0, pytest.approx(tau))  # 9205 load cell, 9234
        if not delayed:
            hw.input_delay_s, hw._history = {}, {}
        d = _sine(Controller(ocfg, rig=rig), 2.0, amp=0.004, f=f)
        rows.append(d[N_RECORD + 1][-5120:])  # the last second: past the fade-in
        rig.close()
    a, b = (fourier_coefficient(r, fs, f) for r in rows)
    assert math.degrees(np.angle(a / b)) == pytest.approx(-360 * f * tau, abs=0.01)
    assert abs(a) == pytest.approx(abs(b), rel=1e-4)


def test_arming_waits_out_the_iepe_settling(ocfg):
    rig, hw = twin_rig(ocfg, "outer")
    assert rig.iepe_settle_s() == pytest.approx(15 / (2 * math.pi * 0.5))
    ctl = Controller(ocfg, rig=rig)
    ctl.advance(0.05)
    ctl.start_capture()
    ctl.advance(0.05)
    before = ctl.stop_capture()[N_RECORD + 1]  # just after the excitation came on: railed
    assert np.max(np.abs(before)) > 400.0
    ctl.start_motion()  # arming: the settling is waited out
    assert (rig.k - rig._k_streams) * rig.dt >= rig.iepe_settle_s()
    ctl.start_capture()
    ctl.advance(0.2)
    after = ctl.stop_capture()[N_RECORD + 1]
    assert np.max(np.abs(after)) < 0.01  # at rest, settled: 3 uV of the 10 V bias left
    rig.close()


# ---- hardware check: the real tasks committed, rates, capabilities, the guard ---------
def _check(capsys, *args):
    import json

    from hydromodal.cli.main import main

    code = main(["hardware", "check", "--rig", "daqmx-twin", "--json", *args])
    return code, json.loads(capsys.readouterr().out)


def test_hardware_check_commits_the_tasks_and_names_the_guard(capsys, monkeypatch):
    import hydromodal.rig.daqmx.fake as fake

    box = {}
    init = fake.FakeHardware.__init__

    def spy(self, *a, **kw):
        init(self, *a, **kw)
        box["hw"] = self

    monkeypatch.setattr(fake.FakeHardware, "__init__", spy)
    code, r = _check(capsys)
    assert code == 0 and r["problems"] == []
    rows = {x["item"]: x for x in r["rows"]}
    assert "amp_enable DO Dev1/port0/line2 off" in rows["watchdog guard"]["detail"]
    assert "AO Dev1/ao0 not guarded" in rows["watchdog guard"]["detail"]
    assert rows["AI sample clock"]["status"] == rows["AO sample clock"]["status"] == "ok"
    assert "HWTSP AI, HWTSP AO" in rows["device Dev1"]["detail"]
    assert rows["device cDAQ1Mod1"]["detail"].startswith("NI 9205 (C Series); buffered")
    log = box["hw"].log
    commits = {e[1] for e in log if e[0] == "control" and e[2] == "TASK_COMMIT"}
    assert {"hydromodal-check-ai-timed", "hydromodal-check-ao", "hydromodal-di"} <= commits
    assert ("control", "hydromodal-do", "TASK_VERIFY") in log
    assert not [e for e in log if e[0] in ("start", "watchdog", "write")]  # nothing driven


def test_hardware_check_says_which_rate_to_set_for_the_9234(capsys, tmp_path):
    from hydromodal.rig.daqmx import EXAMPLE_MAPS

    code, r = _check(capsys, "--topology", "outer")  # the default 5000 S/s
    rows = {x["item"]: x for x in r["rows"]}
    assert code == 1 and rows["controller rate"]["status"] == "FAIL"
    text = EXAMPLE_MAPS["outer"].read_text()
    text = text.replace("rate_hz = 5120.0", "rate_hz = 5000.0").replace(
        "sample_rate_hz = 5120.0", "sample_rate_hz = 0")
    (tmp_path / "rig.toml").write_text(text)
    code, r = _check(capsys, "--config", str(tmp_path / "rig.toml"))
    rows = {x["item"]: x for x in r["rows"]}
    assert code == 1 and rows["AI sample clock"]["status"] == "FAIL"
    assert rows["AI sample clock"]["detail"] == "committed 5120 S/s for 5000 S/s asked"
    assert "set [controller] rate_hz and [daqmx] sample_rate_hz to 5120" in \
        rows["AI sample clock"]["action"]
    assert "AO cDAQ1Mod2/ao0 held (NO_CHANGE)" in rows["watchdog guard"]["detail"]
    assert "13.5 deg at 5 Hz" in rows["delay acc_load"]["detail"]


def test_the_survey_takes_the_delay_out_of_each_point():
    """The one place the EMA corrects the delay: Survey.add, H exp(j 2 pi f (tau_k -
    tau_force)); a rig without delays (the default) leaves H as measured."""
    from hydromodal.ema.survey import Survey
    from hydromodal.rig.simulated import SimulatedRig

    tau, f = 38.4 / 5120 + 3e-6, 5.0
    true = np.array([1.0 + 1.0j, -2.0])
    measured = true * np.exp(-2j * np.pi * f * np.array([tau, 0.002]))  # S1 9234, S2 other
    s = Survey(input_delay_s=(0.0, tau, 0.002))
    s.add(f, measured, np.ones(2), 1.0, 0.0, 0.0, "t")
    np.testing.assert_allclose(s.h[0], true, rtol=1e-12)
    plain = Survey()
    plain.add(f, measured, np.ones(2), 1.0, 0.0, 0.0, "t")
    np.testing.assert_array_equal(plain.h[0], measured)
    assert math.degrees(np.angle(measured[0] / true[0])) == pytest.approx(-13.5, abs=0.01)
    from hydromodal.config import load_config

    assert SimulatedRig(load_config(None)).input_delay_s() == ()
