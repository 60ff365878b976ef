"""The channel map of several exciters on one card or chassis (issue 22): each exciter's
roles validated as one exciter's are, then one clock and one exciter per line."""

import copy
import tomllib

import pytest

from hydromodal.errors import ConfigError
from hydromodal.plant.structure import default_structure_path, load_structure
from hydromodal.rig.daqmx import EXAMPLE_MAPS
from hydromodal.rig.daqmx.channels import parse_channel_map
from hydromodal.rig.daqmx.group_map import clock_domain, load_group_map, parse_group_map

TWO_X = load_structure(default_structure_path().with_name("structure-footbridge-2x.toml"))

XB = """
[daqmx.exciters.XB.lvdt]
channel = "Dev1/ai9"
terminal = "diff"
min_v = -10.0
max_v = 10.0

[daqmx.exciters.XB.load_cell]
channel = "Dev1/ai10"
scale = 1.0e4

[daqmx.exciters.XB.command]
channel = "Dev1/ao1"

[daqmx.exciters.XB.manifold]
line = "Dev1/port0/line3"

[daqmx.exciters.XB.amp_enable]
line = "Dev1/port0/line4"
"""


def _table(extra=XB):
    text = EXAMPLE_MAPS["direct"].read_text() + extra
    return tomllib.loads(text)["daqmx"]


def test_two_exciters_on_one_x_series_card(cfg, tmp_path):
    p = tmp_path / "rig-2x.toml"
    p.write_text(EXAMPLE_MAPS["direct"].read_text() + XB)
    g = load_group_map(p, TWO_X, cfg)
    assert g.names == ("X", "XB")
    assert g["X"].analog["lvdt"].channel == "Dev1/ai0"
    assert g["XB"].analog["lvdt"].channel == "Dev1/ai9"
    assert g["XB"].analog["command"].channel == "Dev1/ao1"
    # one hydraulic power unit, one E-stop chain: XB shares the first's
    assert g.shared == ((), ("supply_pressure", "estop"))
    assert g["XB"].digital["estop"] == g["X"].digital["estop"]
    assert g["XB"].analog["supply_pressure"] == g["X"].analog["supply_pressure"]
    assert g.ai_domain == "Dev1"
    # and its own supply, when it gives one
    t = _table(XB + '\n[daqmx.exciters.XB.supply_pressure]\nchannel = "Dev1/ai11"\n'
                    'scale = 3.5e6\nmin_v = 0.0\n')
    g = parse_group_map(t, "rig.toml", TWO_X, cfg)
    assert g.shared[1] == ("estop",)


def test_a_one_exciter_rig_refuses_a_map_of_several(cfg):
    with pytest.raises(ConfigError, match=r"\[daqmx\] exciters: a map of several exciters"):
        parse_channel_map(_table(), "rig.toml", cfg)


def _edit(t, path, value):
    d = t
    for k in path[:-1]:
        d = d[k]
    if value is None:
        del d[path[-1]]
    else:
        d[path[-1]] = value


@pytest.mark.parametrize(("path", "value", "needle"), [
    (("exciters", "XB", "command"), None,
     r"exciter 'XB': \[daqmx.exciters.XB.<role>\]\): \[daqmx.command\] missing"),
    (("exciters", "XB", "lvdt", "max_v"), 2.0,
     r"exciter 'XB'.*\[daqmx.lvdt\] min_v/max_v = \[-10, 2\] V must cover"),
    (("exciters", "XB", "command", "channel"), "Dev1/ao0",
     r"exciter 'XB': command 'Dev1/ao0' is already exciter 'X''s command"),
    (("exciters", "XB", "manifold", "line"), "Dev1/port0/line2",
     r"exciter 'XB': manifold 'Dev1/port0/line2' is already exciter 'X''s amp_enable"),
    (("exciters", "XB", "lvdt", "channel"), "Dev2/ai0",
     r"exciter 'XB': lvdt 'Dev2/ai0' is not on Dev1: every exciter's inputs run on one"),
    (("exciters", "XB", "command", "channel"), "Dev2/ao0",
     r"exciter 'XB': command 'Dev2/ao0' is not on Dev1: .*one sample clock and start"),
    (("exciters", "XB", "watchdog_timeout_s"), 0.2,
     r"exciters.XB.watchdog_timeout_s: give it once, in \[daqmx\]"),
    (("exciters", "XB", "pump"), {"line": "Dev1/port0/line5"},
     r"exciter 'XB'.*unknown key or role 'pump'"),
    (("exciters", "YB"), {}, r"exciters.YB: not an exciter point of structure"),
    (("exciters", "X"), {}, r"exciters.X: the first exciter point"),
    (("exciters",), None, r"exciters.XB missing: structure 'footbridge-2x' has exciter "
                          r"points X, XB"),
])
def test_bad_maps_of_several_exciters_are_refused_with_the_exciter_named(cfg, path, value,
                                                                        needle):
    t = copy.deepcopy(_table())
    _edit(t, path, value)
    with pytest.raises(ConfigError, match=needle) as e:
        parse_group_map(t, "rig.toml", TWO_X, cfg)
    assert str(e.value).startswith("rig.toml")


def test_clock_domain_of_a_module_is_its_chassis():
    assert clock_domain("cDAQ1Mod4/ai0") == "cDAQ1"
    assert clock_domain("Dev1/ai3") == "Dev1"
    assert clock_domain("PXI1Slot2/ao0") == "PXI1Slot2"
