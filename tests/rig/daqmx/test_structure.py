"""The DAQmx rigs on a structure: the fake's twin is the exciter standing on it, the load
cell and the accelerometers (IEPE on the outer loop's NI 9234s) read its force and
sensors, and the rigs record the rows the simulated structure rig records."""

import dataclasses
import tomllib

import numpy as np
import pytest

from hydromodal.errors import ConfigError
from hydromodal.plant.structure import load_structure
from hydromodal.rig.base import N_RECORD
from hydromodal.rig.daqmx import EXAMPLE_MAPS, channel_map_for, make_rig
from hydromodal.rig.daqmx.channels import parse_channel_map
from hydromodal.rig.simulated import SimulatedRig
from hydromodal.runtime.controller import Controller
from tests.rig.daqmx.test_direct import _sine


def _quiet(st):
    """The structure with noise-free sensors (sample-for-sample comparisons)."""
    return dataclasses.replace(st, sensors=tuple(dataclasses.replace(s, noise_density=0.0)
                                                 for s in st.sensors))


@pytest.fixture
def st():
    return load_structure()


def test_direct_loop_on_a_structure_records_what_the_simulated_rig_records(cfg, st):
    st = _quiet(st)
    chmap = channel_map_for(None, cfg, "daqmx-twin", "direct", structure=st)
    rig, hw = make_rig("daqmx-twin", cfg, chmap, structure=st)
    sim = SimulatedRig(cfg, structure=st)
    assert rig.extra_fields == sim.extra_fields == ("force", *[f"acc_{n}" for n in
                                                               st.sensor_names])
    assert rig.extra_units == sim.extra_units
    a = _sine(Controller(cfg, rig=rig), 1.0, amp=0.004, f=3.4)
    b = _sine(Controller(cfg, rig=sim), 1.0, amp=0.004, f=3.4)
    assert a.shape == b.shape == (N_RECORD + 1 + len(st.sensors), 5000)
    np.testing.assert_allclose(a["feedback"], b["feedback"], rtol=0, atol=1e-12)
    # force and accelerations through the map's scaling (V <-> SI): the same samples
    assert np.ptp(b[N_RECORD]) > 10.0
    np.testing.assert_allclose(a[N_RECORD], b[N_RECORD], rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(a[N_RECORD + 1:], b[N_RECORD + 1:], rtol=1e-9, atol=1e-12)
    rig.close()


def test_outer_loop_accelerometers_are_iepe_channels_with_the_map_settings(ocfg, st):
    cfg = ocfg
    chmap = channel_map_for(None, cfg, "daqmx-twin", "outer", structure=st)
    rig, hw = make_rig("daqmx-twin", cfg, chmap, structure=st)
    rig.open()
    assert len(hw.iepe) == len(st.sensors) == 6  # on two NI 9234 modules
    assert hw.iepe["cDAQ1Mod4/ai0"] == {
        "excitation_source": "INTERNAL", "current_a": 0.002, "sensitivity": 100.0,
        "sensitivity_units": "MILLIVOLTS_PER_G", "units": "METERS_PER_SECOND_SQUARED",
        "terminal": "PSEUDO_DIFF", "min_val": pytest.approx(-50 * 9.80665),
        "max_val": pytest.approx(50 * 9.80665)}
    assert "cDAQ1Mod6/ai1" in hw.iepe
    assert ("add_chan", "hydromodal-ai", "ai-accel", "cDAQ1Mod4/ai0") in hw.log
    rig.close()


@pytest.mark.slow  # ~4 s
def test_outer_loop_on_a_structure_measures_its_accelerance(ocfg, st):
    """Force and accelerations through the IEPE channels: the structure's FRF, once the
    NI 9234's input delay the rig reports is taken out of the phase."""
    from hydromodal.analysis.frf import fourier_coefficient

    cfg = ocfg
    fs = cfg.controller.rate_hz
    chmap = channel_map_for(None, cfg, "daqmx-twin", "outer", structure=st)
    rig, hw = make_rig("daqmx-twin", cfg, chmap, structure=st)
    ctl = Controller(cfg, rig=rig)
    f = 2.6
    d = _sine(ctl, 30.0, amp=0.004, f=f)[:, -5 * 5120:]
    assert not ctl.tripped
    force = fourier_coefficient(d[N_RECORD], fs, f)
    h = np.array([fourier_coefficient(d[N_RECORD + 1 + k], fs, f) / force
                  for k in range(len(st.sensors))])
    delay = np.asarray(rig.input_delay_s())
    assert delay[0] == 0.0 and np.allclose(delay[1:], 38.4 / 5120 + 3e-6)
    h = h * np.exp(2j * np.pi * f * (delay[1:] - delay[0]))
    truth = st.accelerance([f])[:, 0]  # (the slowest mode's transient is not quite gone)
    np.testing.assert_allclose(h, truth, rtol=0, atol=0.03 * np.max(np.abs(truth)))
    rig.close()


def test_polarity_of_an_accelerometer_is_undone_by_the_map(cfg, st):
    st = _quiet(st)
    chmap = channel_map_for(None, cfg, "daqmx-twin", "direct", structure=st)
    flipped = dataclasses.replace(chmap, accelerometers=(
        dataclasses.replace(chmap.accelerometers[0], polarity=-1.0),
        *chmap.accelerometers[1:]))
    rig, hw = make_rig("daqmx-twin", cfg, flipped, structure=st)
    rig.open()
    for _ in range(400):
        rig.read()
        rig.write(0.3, True)
    m = rig.read()
    # the sensor's wire carries -a; the map's polarity gives back the structure's a
    assert hw.input_volts("Dev1/ai4") == pytest.approx(
        -hw.acc[0] * chmap.accelerometers[0].volts_per_m_s2)
    assert m.extra[1] == pytest.approx(hw.acc[0], rel=1e-12, abs=1e-15)
    rig.close()


def _outer_table():
    return tomllib.loads(EXAMPLE_MAPS["outer"].read_text())["daqmx"]


def _accel(**kw):
    return {"sensor": "A1", "channel": "cDAQ1Mod4/ai1", "sensitivity_mv_per_g": 100.0,
            "iepe_current_ma": 2.0, **kw}


@pytest.mark.parametrize("entries, needle", [
    ([_accel(sensitivity_mv_per_g="100")],
     "#2 (sensor 'A1') sensitivity_mv_per_g = '100' must be a number"),
    ([{"sensor": "A1", "channel": "cDAQ1Mod4/ai1"}],
     "#2 (sensor 'A1') sensitivity_mv_per_g: missing"),
    ([_accel(channel="cDAQ1Mod4/ai0")], "#2 (sensor 'A1') 'cDAQ1Mod4/ai0' is already "
                                        "[[daqmx.accelerometers]] #1"),
    ([_accel(channel="cDAQ1Mod1/ai0")], "is already [daqmx.lvdt]"),
    ([_accel(sensor="load")], "#2 (sensor 'load') sensor = 'load' is already entry #1"),
    ([_accel(iepe_current_ma=40)], "iepe_current_ma = 40 breaks the limit"),
    ([_accel(polarity=2)], "polarity = 2: use 1 or -1"),
    ([_accel(gain=3)], "#2 unknown key 'gain'"),
    ([_accel(range_g=0)], "range_g = 0 must be above 0"),
    ([{"channel": "cDAQ1Mod4/ai1", "sensitivity_mv_per_g": 100}], "#2 sensor: missing"),
])
def test_accelerometer_errors_name_the_entry(cfg, entries, needle):
    t = _outer_table()
    t["accelerometers"] = t["accelerometers"] + entries
    with pytest.raises(ConfigError) as e:
        parse_channel_map(t, "rig.toml", cfg)
    assert str(e.value).startswith("rig.toml: [[daqmx.accelerometers]]")
    assert needle in str(e.value)


def test_accelerometers_must_be_a_list(cfg):
    t = _outer_table()
    t["accelerometers"] = {"sensor": "A1"}
    with pytest.raises(ConfigError, match=r"must be a list of tables"):
        parse_channel_map(t, "rig.toml", cfg)


@pytest.mark.parametrize("edit, needle", [
    (lambda t: t["accelerometers"][0].update(sensor="C9"),
     "[[daqmx.accelerometers]] #1 (sensor 'C9') sensor = 'C9': not a sensor of structure "
     "'footbridge'"),
    (lambda t: t["accelerometers"].pop(), "has no entry for sensor(s) B3"),
    (lambda t: t.pop("load_cell"), "[daqmx.load_cell] missing: the EMA needs the force"),
])
def test_a_map_for_a_structure_measures_every_sensor(ocfg, st, edit, needle):
    cfg = ocfg
    t = _outer_table()
    t["accelerometers"] = [_accel(sensor=n, channel=f"cDAQ1Mod{4 + 2 * (i // 4)}/ai{i % 4}")
                           for i, n in enumerate(st.sensor_names)]
    parse_channel_map(t, "rig.toml", cfg).check_structure(st)  # complete: accepted
    edit(t)
    m = parse_channel_map(t, "rig.toml", cfg)
    with pytest.raises(ConfigError) as e:
        make_rig("daqmx-twin", cfg, m, structure=st)
    assert needle in str(e.value)


@pytest.mark.parametrize("entry, needle", [
    (_accel(channel="Dev1/ai4"), "iepe_current_ma = 2: PCIe-6363 has no IEPE excitation"),
    (_accel(range_g=80.0), "range_g = 80: the sensor's output [-8, 8] V is not inside a "
                           "range of NI 9234"),
    (_accel(channel="cDAQ1Mod4/ai9"), "channel = 'cDAQ1Mod4/ai9': not an AI channel"),
])
def test_accelerometer_device_mismatch_refused_before_any_task(ocfg, entry, needle):
    cfg = ocfg
    t = _outer_table()
    t["accelerometers"] = [entry]
    m = parse_channel_map(t, "rig.toml", cfg)
    rig, hw = make_rig("daqmx-twin", cfg, m)
    with pytest.raises(ConfigError) as e:
        rig.open()
    assert needle in str(e.value) and "[[daqmx.accelerometers]] #1 (sensor 'A1')" in str(e.value)
    assert not any(entry[0] in ("task", "watchdog") for entry in hw.log)


def test_the_fake_refuses_iepe_where_the_module_has_none(cfg):
    from hydromodal.rig.daqmx.fake import E_NO_MEAS, FakeDaqError, FakeHardware, fake_driver

    m = channel_map_for(None, cfg, "daqmx-twin", "outer")
    ni = fake_driver(FakeHardware(cfg, m))
    t = ni.Task("t")
    c = ni.constants
    with pytest.raises(FakeDaqError) as e:
        t.ai_channels.add_ai_accel_chan("cDAQ1Mod1/ai5", current_excit_val=0.002)
    assert e.value.error_code == E_NO_MEAS
    with pytest.raises(FakeDaqError, match="Excitation current 0.004 A not supported"):
        t.ai_channels.add_ai_accel_chan("cDAQ1Mod4/ai3", terminal_config=c.TerminalConfiguration
                                        .PSEUDO_DIFF, current_excit_val=0.004)
