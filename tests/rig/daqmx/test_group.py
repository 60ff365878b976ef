"""Several exciters on one NI-DAQmx card (issue 22, docs/model-notes.md §44): the
two-exciter footbridge through ``daqmx-twin`` records what ``sim`` records, one set of
tasks on one clock, a trip of one exciter stops all in the same tick, bad maps refused."""

import dataclasses

import numpy as np
import pytest

from hydromodal.config import RigConfig
from hydromodal.errors import ConfigError, RigError
from hydromodal.plant.structure import default_structure_path, load_structure
from hydromodal.rig.daqmx import EXAMPLE_MAPS
from hydromodal.rig.daqmx.fake import (
    E_BAD_VALUE,
    E_NO_ROUTE,
    E_ROUTE_TERM,
    E_TRIG_HWTSP,
    FakeDaqError,
    FakeHardware,
    fake_driver,
)
from hydromodal.rig.daqmx.group import check_group_map, group_map_for, make_group
from hydromodal.rig.factory import make_rig_group
from hydromodal.runtime.group import ControllerGroup
from tests.rig.daqmx.test_group_map import XB

TWO_X = load_structure(default_structure_path().with_name("structure-footbridge-2x.toml"))
#: the plant's truth: NaN on hardware (nothing measures it)
TRUTH = ("position", "velocity", "acceleration", "load_pressure")


def _quiet(st):
    """Noise-free sensors: the per-sample twin draws its noise apart from the block
    loop's (docs/model-notes.md §41.3)."""
    return dataclasses.replace(st, sensors=tuple(dataclasses.replace(s, noise_density=0.0)
                                                 for s in st.sensors))


def _twin(cfg, st=TWO_X, faults=None):
    gmap = group_map_for(None, cfg, "daqmx-twin", st)
    return make_group("daqmx-twin", cfg, gmap, st, faults=faults)


def _sines(grp, seconds, a=(0.002, 0.003), ph=(0.0, 2.0), f=3.4):
    grp.close_loop()
    grp.set_sines(f, list(a), list(ph))
    grp.start_signals()
    return grp.record(seconds)


# ---- the same records as the twin ---------------------------------------------------------
def test_the_two_exciter_footbridge_through_daqmx_twin_equals_sim():
    """Sines on both exciters (one clock, start phases 0 and 2 rad) through the fake card
    and on the twin's compiled lockstep loop: the controllers' rows bit for bit, the time
    to 1e-12 s (k dt on the card, a sum of dt on the twin), the load cells and the
    accelerometers to 1e-12 of their range (volts <-> SI through the map's scaling)."""
    cfg = RigConfig()
    st = _quiet(TWO_X)
    b = _sines(ControllerGroup(cfg, make_rig_group("sim", cfg, st)), 1.0)
    a = _sines(ControllerGroup(cfg, make_rig_group("daqmx-twin", cfg, st)), 1.0)
    assert a.names == b.names and a.shape == b.shape == (len(a.names), 5000)
    assert {"X.force", "XB.force", "XB.valve_current", "acc_B2"} <= set(a.names)
    np.testing.assert_allclose(a["time"], b["time"], rtol=0, atol=1e-12)
    measured = ("force",)
    for r in a.names[1:]:
        field = r.split(".")[-1]
        if field in TRUTH:
            assert np.isnan(a[r]).all(), r
        elif field in measured or r.startswith("acc_"):
            assert np.ptp(b[r]) > 0, r
            np.testing.assert_allclose(a[r], b[r], rtol=0, atol=1e-12 * np.ptp(b[r]),
                                       err_msg=r)
        else:
            np.testing.assert_array_equal(a[r], b[r], err_msg=r)
    # the exciters really moved, each near its own amplitude (the compensator is off)
    assert np.ptp(a["X.feedback"][-1000:]) == pytest.approx(0.004, rel=0.05)
    assert np.ptp(a["XB.feedback"][-1000:]) == pytest.approx(0.006, rel=0.05)


def test_the_per_sample_path_on_the_card_matches_its_blocks():
    """``ControllerGroup(per_sample=True)`` around the ports' read/write and the group's
    step gives the samples of the group's own per-sample block loop."""
    cfg = RigConfig()
    st = _quiet(TWO_X)
    out = [_sines(ControllerGroup(cfg, _twin(cfg, st)[0], per_sample=ps), 0.3)
           for ps in (False, True)]
    for r in out[0].names:
        np.testing.assert_array_equal(out[0][r], out[1][r], err_msg=r)


# ---- one set of tasks, one clock, one start -----------------------------------------------
def test_one_task_per_kind_on_one_sample_clock_the_outputs_started_first():
    cfg = RigConfig()
    rig, hw = _twin(cfg)
    rig.open()
    tasks = [e[1] for e in hw.log if e[0] == "task"]
    assert tasks == ["hydromodal-do", "hydromodal-di", "hydromodal-ao", "hydromodal-ai"]
    chans = {t.name: t.channel_names for t in hw.tasks}
    assert chans["hydromodal-ao"] == ["X.command", "XB.command"]
    assert chans["hydromodal-do"] == ["X.manifold", "X.amp_enable", "XB.manifold",
                                      "XB.amp_enable"]
    assert chans["hydromodal-di"] == ["estop0"]  # one E-stop chain
    ai = chans["hydromodal-ai"]
    assert ai[:4] == ["X.lvdt", "X.supply_pressure", "X.valve_current", "X.load_cell"]
    assert ["XB.lvdt", "XB.valve_current", "XB.load_cell"] == [c for c in ai if "XB" in c]
    assert len(ai) == 4 + 3 + len(TWO_X.sensors)  # the shared supply once
    timing = {e[1]: e[2:] for e in hw.log if e[0] == "timing"}
    assert timing["hydromodal-ao"] == ("HW_TIMED_SINGLE_POINT", 5000.0, "/Dev1/ai/SampleClock")
    assert timing["hydromodal-ai"] == ("HW_TIMED_SINGLE_POINT", 5000.0, "")
    assert not [e for e in hw.log if e[0] == "start_trigger"]  # HWTSP AO: none (-200812)
    starts = [e[1] for e in hw.log if e[0] == "start"]
    assert starts[0] == "hydromodal-watchdog" and starts[-2:] == ["hydromodal-ao",
                                                                   "hydromodal-ai"]
    # one watchdog guarding every exciter's manifold and amplifier enable
    assert [e for e in hw.log if e[0] == "watchdog"] == [
        ("watchdog", "hydromodal-watchdog", "Dev1", 0.1)]
    assert ("watchdog_do_states", "hydromodal-watchdog",
            ("Dev1/port0/line0", "Dev1/port0/line2", "Dev1/port0/line3",
             "Dev1/port0/line4")) in hw.log
    rig.close()
    assert all(t.closed for t in hw.tasks) and not hw.watchdogs


def _ao_ai(cfg, mode="HW_TIMED_SINGLE_POINT"):
    hw = FakeHardware(cfg, group_map_for(None, cfg, "daqmx-twin", TWO_X).maps[0])
    ni = fake_driver(hw)
    c = ni.constants
    ao, ai = ni.Task("ao"), ni.Task("ai")
    ao.ao_channels.add_ao_voltage_chan("Dev1/ao0", min_val=-10.0, max_val=10.0)
    ai.ai_channels.add_ai_voltage_chan("Dev1/ai0", min_val=-10.0, max_val=10.0)
    ai.timing.cfg_samp_clk_timing(5000.0, sample_mode=getattr(c.AcquisitionType, mode))
    return ni, ao, ai, getattr(c.AcquisitionType, mode)


@pytest.mark.parametrize("source, trigger, mode, code, needle", [
    ("", "", "HW_TIMED_SINGLE_POINT", E_BAD_VALUE, "one sample clock, the AI task's"),
    ("", "", "CONTINUOUS", E_BAD_VALUE, "one sample clock, the AI task's"),
    ("/Dev1/ai/SampleClock", "/Dev1/ai/StartTrigger", "HW_TIMED_SINGLE_POINT",
     E_TRIG_HWTSP, "Triggers are not supported"),
    ("/Dev9/ai/SampleClock", "", "HW_TIMED_SINGLE_POINT", E_ROUTE_TERM,
     "could not be found"),
    ("", "/cDAQ1/ai/StartTrigger", "CONTINUOUS", E_NO_ROUTE, "No registered trigger lines"),
])
def test_the_fake_refuses_an_output_off_the_inputs_clock(source, trigger, mode, code,
                                                        needle):
    cfg = RigConfig()
    ni, ao, ai, m = _ao_ai(cfg, mode)
    ao.timing.cfg_samp_clk_timing(5000.0, source=source, sample_mode=m)
    if trigger:
        ao.triggers.start_trigger.cfg_dig_edge_start_trig(trigger)
    with pytest.raises(FakeDaqError, match=needle) as e:
        ao.start()
    assert e.value.error_code == code and not ao.running


def test_the_fake_refuses_an_output_started_after_its_clock_and_takes_it_before():
    cfg = RigConfig()
    ni, ao, ai, m = _ao_ai(cfg)
    ao.timing.cfg_samp_clk_timing(5000.0, source="/Dev1/ai/SampleClock", sample_mode=m)
    ai.start()
    with pytest.raises(FakeDaqError, match="started after the AI task") as e:
        ao.start()
    assert e.value.error_code == E_BAD_VALUE
    ai.stop()
    ao.start()  # armed before the clock: accepted
    ai.start()
    assert ao.running and ai.running


# ---- a trip of one stops all, in the same tick ---------------------------------------------
@pytest.mark.parametrize("who, fault, tripped", [
    ("XB", ("lvdt-nan", 0.5), {"X": "group", "XB": "lvdt-nan"}),
    ("XB", ("lvdt-rail", 0.5), {"X": "group", "XB": "lvdt-range"}),
    # one E-stop chain: pressed at XB, every exciter's line reads it
    ("XB", ("estop", 0.5), {"X": "estop", "XB": "estop"}),
    # the one clock's: late samples (the 5 in a row that trip) and a host stall that
    # outlasts the watchdog's 100 ms
    ("XB", ("late", 0.5, 5), {"X": "late-samples", "XB": "late-samples"}),
    ("X", ("host-stall", 0.5, 0.3), {"X": "watchdog", "XB": "watchdog"}),
])
def test_a_trip_on_one_exciter_stops_every_exciter_in_the_tick_it_happens_in(
        who, fault, tripped):
    cfg = RigConfig()
    rig, hw = _twin(cfg, faults={who: [fault]})
    grp = ControllerGroup(cfg, rig)
    blk = _sines(grp, 0.6)
    assert grp.tripped == tripped
    cols = {n: int(np.argmax(blk[f"{n}.trip"] != 0)) for n in grp.names}
    j = cols["X"]
    assert j > 100 and cols["XB"] == j  # the same tick
    for n in grp.names:
        cmd = blk[f"{n}.command"]
        assert np.abs(cmd[j - 50:j]).max() > 1e-3  # driven until then
        assert np.all(cmd[j:] == 0.0)  # 0 V from the tick of the trip
        assert np.all(blk[f"{n}.manifold"][j + 1:] == 0.0)  # commanded closed
    # the card's lines: every command 0 V, every manifold DO low
    for m in grp.rig.map.maps:
        assert hw.outputs[m.analog["command"].channel] == 0.0
        assert hw.outputs[m.digital["manifold"].line] == 0.0
    ev = [e for e in grp.events if e.event.kind == "group-trip"]
    origin = "XB" if tripped["X"] == "group" else "X"
    assert len(ev) == 1 and f"exciter {origin!r} tripped ({tripped[origin]})" in \
        ev[0].event.message
    if fault[0] == "host-stall":  # the watchdog forced every exciter's guarded lines
        (x,) = hw.expirations
        assert all(x["outputs"][f"Dev1/port0/line{i}"] == 0.0 for i in (0, 2, 3, 4))
        assert "XB: manifold DO Dev1/port0/line3 off" in [
            e.event.message for e in grp.events if e.event.kind == "watchdog"][0]


def test_an_arm_refused_on_one_exciter_opens_no_valve():
    cfg = RigConfig()
    rig, hw = _twin(cfg, faults={"XB": [("lvdt-rail", 0.0)]})
    grp = ControllerGroup(cfg, rig)
    with pytest.raises(RigError, match=r"exciter 'XB': servovalve ON refused: LVDT reads"):
        grp.close_loop()
    # no manifold opened, XB's amplifier never enabled (X's, armed first, is, at 0 V)
    assert all(hw.outputs[f"Dev1/port0/line{i}"] == 0.0 for i in (0, 3, 4))
    assert hw.outputs["Dev1/ao0"] == hw.outputs["Dev1/ao1"] == 0.0
    assert grp.tripped == {"X": None, "XB": None}
    rig.close()


# ---- bad maps --------------------------------------------------------------------------------
def test_the_real_driver_needs_a_group_map():
    with pytest.raises(ConfigError, match=r"--rig daqmx with the 2 exciters of "
                                          r"'footbridge-2x' needs one with \[daqmx.exciters\]"):
        make_rig_group("daqmx", RigConfig(), TWO_X)


@pytest.mark.parametrize("edit, needle", [
    (lambda t: t.replace('channel = "Dev1/ao1"', 'channel = "cDAQ1Mod2/ao0"'),
     r"exciter 'XB': command 'cDAQ1Mod2/ao0' is not on Dev1: every exciter's output"),
    (lambda t: t.replace('channel = "Dev1/ai9"', 'channel = "Dev1/ai0"'),
     r"exciter 'XB': lvdt 'Dev1/ai0' is already exciter 'X''s lvdt"),
    (lambda t: t.replace("[daqmx.exciters.XB.load_cell]\nchannel = \"Dev1/ai10\"\n"
                         "scale = 1.0e4\n", ""),
     r"\[daqmx.exciters.XB.load_cell\] missing: exciter 'XB''s force"),
])
def test_a_bad_group_map_is_refused_naming_the_file_and_the_exciter(tmp_path, edit, needle):
    p = tmp_path / "rig-2x.toml"
    p.write_text(edit(_map_text()))
    with pytest.raises(ConfigError, match=needle) as e:
        make_rig_group("daqmx-twin", RigConfig(), TWO_X, config_path=str(p))
    assert str(p) in str(e.value)


def test_a_group_map_of_the_outer_loop_is_refused():
    gmap = group_map_for(None, RigConfig(), "daqmx-twin", TWO_X)
    outer = dataclasses.replace(gmap, maps=(dataclasses.replace(gmap.maps[0],
                                                                topology="outer"),
                                            *gmap.maps[1:]))
    with pytest.raises(ConfigError, match=r"topology = 'outer': several exciters run on "
                                          "the direct loop"):
        check_group_map(outer, TWO_X)


def _map_text() -> str:
    """The X Series example, XB's tables and one accelerometer per sensor."""
    return EXAMPLE_MAPS["direct"].read_text() + XB + "".join(
        f'\n[[daqmx.accelerometers]]\nsensor = "{s}"\nchannel = "Dev1/ai{16 + i}"\n'
        'terminal = "diff"\nsensitivity_mv_per_g = 100.0\niepe_current_ma = 0\n'
        for i, s in enumerate(TWO_X.sensor_names))


def test_a_map_file_runs_the_group_on_its_channels(tmp_path):
    """A configuration file's map (XB on ai9/ai10, ao1, lines 3 and 4) is the one the
    fake's twin is wired to."""
    p = tmp_path / "rig-2x.toml"
    p.write_text(_map_text())
    cfg = RigConfig()
    grp = ControllerGroup(cfg, make_rig_group("daqmx-twin", cfg, TWO_X, config_path=str(p)))
    blk = _sines(grp, 0.2)
    assert grp.tripped == {"X": None, "XB": None}
    assert np.ptp(blk["XB.force"]) > 1.0 and np.isnan(blk["XB.valve_current"]).all()
    grp.rig.close()
