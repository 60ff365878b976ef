"""Property-based test of the structure parser (issue 11): any text gives a structure that
keeps every rule, or one ConfigError naming the file — never another exception."""

import math

import tomli_w
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from hydromodal.errors import ConfigError
from hydromodal.plant.structure import load_structure

nums = st.one_of(st.floats(allow_nan=True, allow_infinity=True), st.integers(-10, 10**7),
                 st.text(max_size=3), st.booleans())
names = st.sampled_from(["X", "S1", "S2", "S3", "", "Q"])


@st.composite
def structures(draw):
    d = {}
    if draw(st.booleans()):
        d["exciter_point"] = draw(st.one_of(names, nums))
    if draw(st.booleans()):
        d["driving_point_sensor"] = draw(names)
    if draw(st.booleans()):
        d[draw(st.sampled_from(["units", "exciter_node", "name"]))] = draw(nums)
    d["sensor"] = [{k: draw(st.one_of(names, nums)) for k in draw(st.lists(st.sampled_from(
        ["name", "noise_density_m_s2_rthz", "range_m_s2", "node", "direction", "gain"]),
        max_size=4, unique=True))} for _ in range(draw(st.integers(0, 3)))]
    d["mode"] = [{k: (draw(st.dictionaries(names, nums, max_size=4)) if k == "shape" else
                      draw(nums)) for k in draw(st.lists(st.sampled_from(
                          ["name", "frequency_hz", "damping_ratio", "modal_mass_kg", "shape",
                           "colour"]), max_size=6, unique=True))}
                 for _ in range(draw(st.integers(0, 3)))]
    return d


@settings(max_examples=300, deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(structures())
def test_structure_parser_keeps_its_rules_or_names_the_file(tmp_path, data):
    p = tmp_path / "s.toml"
    try:
        p.write_text(tomli_w.dumps(data))
    except (TypeError, ValueError):
        return  # not representable as TOML
    try:
        s = load_structure(p)
    except ConfigError as exc:
        assert str(p) in str(exc) and "\n" not in str(exc)
        return
    assert s.sensors and s.modes
    names_ = s.sensor_names
    assert len(set(names_)) == len(names_) and s.exciter_point not in names_
    for m in s.modes:
        assert 0 < m.frequency_hz <= 100 and 0 < m.damping_ratio < 0.5
        assert 0 < m.modal_mass_kg < math.inf
        assert m.shape[s.exciter_point] != 0 and any(m.shape[n] != 0 for n in names_)
        assert set(m.shape) == {s.exciter_point, *names_}
