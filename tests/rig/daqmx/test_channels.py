"""Channel map: the examples parse; every mistake is refused with the field named, and
device mismatches before any task exists."""

import tomllib

import pytest

from hydromodal.cli.main import main
from hydromodal.errors import ConfigError
from hydromodal.rig.daqmx import EXAMPLE_MAPS, make_rig
from hydromodal.rig.daqmx.channels import load_channel_map, parse_channel_map
from hydromodal.rig.daqmx.driver import device_table
from hydromodal.rig.daqmx.fake import FakeHardware, fake_driver


def _table(topology="direct"):
    return tomllib.loads(EXAMPLE_MAPS[topology].read_text())["daqmx"]


@pytest.mark.parametrize("topology", ["direct", "outer"])
def test_examples_parse_and_match_the_fake_devices(cfg, topology):
    m = load_channel_map(EXAMPLE_MAPS[topology], cfg)
    assert m.topology == topology
    hw = FakeHardware(cfg, m)
    m.check_devices(device_table(fake_driver(hw)))


def test_scaling_round_trips_with_polarity(cfg):
    t = _table()
    t["supply_pressure"]["scale"] = -3.5e6
    t["supply_pressure"]["offset_v"] = 1.0
    ch = parse_channel_map(t, "f.toml", cfg).analog["supply_pressure"]
    assert ch.to_si(ch.to_volts(20.7e6)) == pytest.approx(20.7e6)
    assert ch.to_volts(20.7e6) < 1.0  # reversed polarity


@pytest.mark.parametrize("edit, needle", [
    (lambda t: t.pop("estop"), "[daqmx.estop] missing: the hardware E-stop line"),
    (lambda t: t.pop("lvdt"), "[daqmx.lvdt] missing"),
    (lambda t: t["manifold"].update(line="Dev1/port0/line8"), "two roles on one line"),
    (lambda t: t["load_cell"].update(channel="Dev1/ai0"), "already [daqmx.lvdt]"),
    (lambda t: t["lvdt"].update(terminal="floating"), "[daqmx.lvdt] terminal = 'floating'"),
    (lambda t: t["lvdt"].update(min_v=10.0), "[daqmx.lvdt] min_v = 10 must be below max_v"),
    (lambda t: t["lvdt"].update(min_v=-2.0, max_v=2.0), "must cover the conditioner"),
    (lambda t: t["lvdt"].update(gain=2), "[daqmx.lvdt] unknown key 'gain'"),
    (lambda t: t.update(thermocouple={}), "unknown key or role 'thermocouple'"),
    (lambda t: t["supply_pressure"].update(scale=0), "[daqmx.supply_pressure] scale = 0"),
    (lambda t: t["manifold"].update(active_level="on"), "[daqmx.manifold] active_level"),
    (lambda t: t.update(topology="ring"), "[daqmx] topology = 'ring'"),
    (lambda t: t.update(watchdog_timeout_s=0.0), "[daqmx] watchdog_timeout_s = 0"),
    (lambda t: t.update(late_trip_count=0), "[daqmx] late_trip_count = 0"),
    (lambda t: t.update(reference={"channel": "Dev1/ao1"}), "[daqmx.reference] is not used"),
])
def test_map_errors_name_the_field(cfg, edit, needle):
    t = _table()
    edit(t)
    with pytest.raises(ConfigError) as e:
        parse_channel_map(t, "rig.toml", cfg)
    assert needle in str(e.value)
    assert str(e.value).startswith("rig.toml: ")


@pytest.mark.parametrize("edit, needle", [
    (lambda t: t["lvdt"].update(channel="Dev1/ai99"), "[daqmx.lvdt] channel = 'Dev1/ai99': "
                                                      "not an AI channel of PCIe-6363"),
    (lambda t: t["command"].update(channel="Dev7/ao0"), "no device 'Dev7'"),
    (lambda t: t["command"].update(min_v=-12.0, max_v=12.0), "not inside a range of PCIe-6363"),
    (lambda t: t["estop"].update(line="Dev1/port3/line0"), "not a DI line of PCIe-6363"),
    (lambda t: t.update(watchdog_device="Dev9"), "watchdog_device = 'Dev9': no such device"),
])
def test_device_mismatch_refused_before_any_task(cfg, edit, needle):
    t = _table()
    edit(t)
    m = parse_channel_map(t, "rig.toml", cfg)
    rig, hw = make_rig("daqmx-twin", cfg, m)
    with pytest.raises(ConfigError) as e:
        rig.open()
    assert needle in str(e.value)
    assert not any(entry[0] in ("task", "watchdog") for entry in hw.log)  # nothing created


def test_bad_map_on_the_command_line_is_one_line_exit_2(tmp_path, capsys):
    text = EXAMPLE_MAPS["direct"].read_text().replace('line = "Dev1/port0/line8"',
                                                      'line = "Dev1/port0/line0"')
    p = tmp_path / "rig.toml"
    p.write_text(text)
    assert main(["hardware", "check", "--rig", "daqmx-twin", "--config", str(p)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Traceback" not in err
    assert "[daqmx.estop] 'Dev1/port0/line0' is already [daqmx.manifold]" in err


def test_rig_toml_with_a_map_still_loads_as_a_config():
    from hydromodal.config import load_config

    cfg = load_config(str(EXAMPLE_MAPS["outer"]))
    assert cfg.controller.rate_hz == 5120.0  # the NI 9234 runs at 51.2 kS/s / n


def test_real_driver_without_a_map_is_refused(capsys):
    assert main(["hardware", "check"]) == 2
    assert "no [daqmx] channel map" in capsys.readouterr().err


def test_hardware_check_on_the_fake_reads_every_input(capsys):
    import json

    assert main(["hardware", "check", "--rig", "daqmx-twin", "--json"]) == 0
    r = json.loads(capsys.readouterr().out)
    roles = {i["role"]: i for i in r["inputs"]}
    assert set(roles) == {"lvdt", "supply_pressure", "valve_current", "load_cell", "estop"}
    assert roles["supply_pressure"]["value"] == pytest.approx(20.7e6)
    assert roles["estop"]["pressed"] is False
    assert "Dev1" in r["devices"] and r["problems"] == []
