"""Structure files: every rule refused with the file, the mode/sensor and the field named."""

import math

import pytest

from hydromodal.errors import ConfigError
from hydromodal.plant.structure import load_structure

GOOD = """name = "t"
exciter_point = "X"
{top}
[[mode]]
name = "m1"
frequency_hz = {f}
damping_ratio = {z}
modal_mass_kg = {m}
shape = {shape}
{mode}
[[sensor]]
name = "S1"
{sensor}
[[sensor]]
name = "S2"
"""


def _text(f="2.0", z="0.01", m="1e4", shape="{ X = 1.0, S1 = 1.0, S2 = -0.5 }", top="",
          mode="", sensor=""):
    return GOOD.format(f=f, z=z, m=m, shape=shape, top=top, mode=mode, sensor=sensor)


def _load(tmp_path, text, encoding="utf-8"):
    p = tmp_path / "s.toml"
    p.write_bytes(text.encode(encoding))
    return load_structure(p)


def test_good_file_reads(tmp_path):
    st = _load(tmp_path, _text(top='driving_point_sensor = "S1"'))
    assert st.driving_point_sensor == "S1" and st.modes[0].frequency_hz == 2.0


def test_byte_order_mark_is_read(tmp_path):
    assert _load(tmp_path, _text(), "utf-8-sig").name == "t"


@pytest.mark.parametrize(("kw", "needle"), [
    ({"m": "0.0"}, r"mode 1 \(m1\): modal_mass_kg = 0 must be > 0"),
    ({"m": "inf"}, r"mode 1 \(m1\): modal_mass_kg = inf must be finite"),
    ({"z": "1.0"}, r"damping_ratio = 1 outside \(0, 0.5\)"),
    ({"f": "nan"}, "frequency_hz = nan must be finite"),
    ({"f": "'two'"}, "frequency_hz = 'two' must be a number"),
    ({"shape": "{ X = 1.0, S1 = 0.0, S2 = 0.0 }"}, "shape is 0 at every sensor"),
    ({"shape": "{ X = 0.0, S1 = 1.0, S2 = 1.0 }"}, "shape is 0 at the exciter point"),
    ({"shape": "{ X = 1.0, S1 = 1.0 }"}, "shape lacks S2"),
    ({"shape": "{ X = 1.0, S1 = 1.0, S2 = 1.0, S9 = 1.0 }"}, "shape names 'S9'"),
    ({"shape": "1.0"}, "shape .* is required"),
    ({"mode": "colour = 'red'"}, r"mode 1 \(m1\): unknown key 'colour'"),
    ({"sensor": "gain = 2"}, r"sensor 1 \(S1\): unknown key 'gain'"),
    ({"sensor": "range_m_s2 = -1"}, "range_m_s2 = -1 must be > 0"),
    ({"top": "units = 'mm'"}, "unknown key 'units'"),
    ({"top": 'driving_point_sensor = "X"'}, "driving_point_sensor 'X' is not one of the"),
    ({"mode": "[[mode]]\nname = 'm1'\nfrequency_hz = 3.0\ndamping_ratio = 0.01\n"
              "modal_mass_kg = 1e4\nshape = { X = 1.0, S1 = 1.0, S2 = 1.0 }"},
     "mode name 'm1' is used twice"),
])
def test_bad_structure_refused_with_the_field_named(tmp_path, kw, needle):
    with pytest.raises(ConfigError, match=needle) as exc:
        _load(tmp_path, _text(**kw))
    assert str(tmp_path / "s.toml") in str(exc.value)


def test_utf16_and_binary_files_refused(tmp_path):
    with pytest.raises(ConfigError, match="UTF-16"):
        _load(tmp_path, _text(), "utf-16")
    p = tmp_path / "b.toml"
    p.write_bytes(b"name = \"\xff\xfe\x00\"\n")
    with pytest.raises(ConfigError, match="not UTF-8"):
        load_structure(p)


def test_duplicate_sensor_names_refused(tmp_path):
    text = _text(shape="{ X = 1.0, S1 = 1.0 }").replace('name = "S2"', 'name = "S1"')
    with pytest.raises(ConfigError, match="sensor name 'S1' is used twice"):
        _load(tmp_path, text)


def test_footbridge_reads():
    st = load_structure()
    assert len(st.modes) == 4 and math.isclose(st.modes[0].frequency_hz, 1.85)
