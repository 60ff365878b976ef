"""The structure file's optional geometry (issue 23): coordinates, directions, fixed
points and lines, validated with the field named; exported as UFF 15 and 82."""

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from hydromodal.errors import ConfigError
from hydromodal.plant.structure import (
    EXCITER_NODE,
    FIXED_NODE0,
    default_structure_path,
    load_structure,
    point_nodes,
)

BASE = """name = "plate"
exciter_point = "X"
{top}
[[mode]]
name = "m1"
frequency_hz = 2.0
damping_ratio = 0.01
modal_mass_kg = 1000.0
shape = {{ X = 1.0, S1 = 0.5, S2 = -0.5 }}

[[sensor]]
name = "S1"
{s1}

[[sensor]]
name = "S2"
node = 7
direction = -2
{s2}
"""

GOOD = dict(top='exciter_coordinates = [0.0, 0.0, 0.0]\n'
                'fixed_points = { F = [5.0, 0.0, 0.0] }\n'
                'lines = [["X", "S1", "S2"], ["S2", "F"]]',
            s1="coordinates = [1.0, 0.0, 0.0]", s2="coordinates = [2.0, 0.5, -1.0]")


def _write(tmp_path: Path, **kw) -> Path:
    p = tmp_path / "plate.toml"
    p.write_text(BASE.format(**{**GOOD, **kw}))
    return p


def test_geometry_reads_with_nodes_and_directions(tmp_path):
    st = load_structure(_write(tmp_path))
    assert st.has_geometry
    assert st.exciter_coordinates == (0.0, 0.0, 0.0)
    assert st.sensors[1].coordinates == (2.0, 0.5, -1.0) and st.sensors[1].direction == -2
    assert st.fixed_points == (("F", (5.0, 0.0, 0.0)),)
    assert st.lines == (("X", "S1", "S2"), ("S2", "F"))
    assert point_nodes(st) == {"X": EXCITER_NODE, "S1": 1, "S2": 7, "F": FIXED_NODE0 + 1}
    g = st.geometry_json()
    assert [p["kind"] for p in g["points"]] == ["exciter", "sensor", "sensor", "fixed"]
    assert g["points"][2]["xyz"] == [2.0, 0.5, -1.0] and g["points"][2]["direction"] == -2


def test_no_geometry_is_still_a_structure(tmp_path):
    st = load_structure(_write(tmp_path, top="", s1="", s2=""))
    assert not st.has_geometry and st.lines == () and st.fixed_points == ()
    assert st.geometry_json()["points"][0]["xyz"] is None


@pytest.mark.parametrize("kw, needle", [
    (dict(s2=""), "geometry is all or nothing: sensor 'S2' coordinates missing"),
    (dict(top='lines = [["X", "S1"]]'), "exciter_coordinates missing"),
    (dict(s1="coordinates = [1.0, 0.0]"), r"sensor 1 \(S1\): coordinates = \[1.0, 0.0\] "
                                          "must be three numbers"),
    (dict(s1='coordinates = [1.0, "a", 0.0]'), "must be three numbers"),
    (dict(s1="coordinates = [1.0, nan, 0.0]"), "each coordinate finite"),
    (dict(s1="coordinates = [1.0e6, 0.0, 0.0]"), r"within ±100000 m"),
    (dict(top='exciter_coordinates = [0.0, 0.0, 0.0]\nlines = [["X", "Q"]]'),
     r"lines 1: 'Q' is not a point with coordinates"),
    (dict(top='exciter_coordinates = [0.0, 0.0, 0.0]\nlines = [["X"]]'),
     "lines 1: .* at least two point names"),
    (dict(top='exciter_coordinates = [0.0, 0.0, 0.0]\nlines = "X-S1"'),
     "lines must be a list"),
    (dict(top='exciter_coordinates = [0.0, 0.0, 0.0]\nfixed_points = { S1 = [0, 0, 0] }'),
     "point name 'S1' is used twice"),
    (dict(top='exciter_coordinates = [0.0, 0.0, 0.0]\nfixed_points = { F = [0, 0] }'),
     "fixed_points: F = .* three numbers"),
    (dict(top="exciter_coordinates = [0.0, 0.0, 0.0]", s2="node = 2001\ndirection = 3\n"
          "coordinates = [2.0, 0.5, -1.0]".replace("node = 7\n", "")), None),
])
def test_bad_geometry_refused_with_the_field_named(tmp_path, kw, needle):
    if needle is None:  # node 2001 collides only when there is a fixed point
        text = BASE.format(**{**GOOD, **kw}).replace("node = 7\ndirection = -2\n", "")
        p = tmp_path / "plate.toml"
        p.write_text(text)
        assert load_structure(p).sensors[1].node == 2001
        p.write_text(text.replace("exciter_coordinates = [0.0, 0.0, 0.0]",
                                  "exciter_coordinates = [0.0, 0.0, 0.0]\n"
                                  "fixed_points = { F = [5.0, 0.0, 0.0] }"))
        with pytest.raises(ConfigError, match="node numbers 2001-2001 are the fixed"):
            load_structure(p)
        return
    with pytest.raises(ConfigError, match=needle) as exc:
        load_structure(_write(tmp_path, **kw))
    assert "plate.toml" in str(exc.value) and "\n" not in str(exc.value)


def test_bad_geometry_exit_2_one_line(tmp_path):
    p = _write(tmp_path, s2="")
    r = subprocess.run([sys.executable, "-m", "hydromodal.cli", "ema", "run", "--structure",
                        str(p), "--out", str(tmp_path / "o")], capture_output=True, text=True)
    assert r.returncode == 2
    assert r.stderr.strip().count("\n") == 0 and "coordinates missing" in r.stderr
    assert "Traceback" not in r.stderr


def test_bundled_footbridge_has_its_wireframe():
    st = load_structure(default_structure_path())
    assert st.has_geometry and len(st.lines) == 7
    xyz = {s.name: s.coordinates for s in st.sensors}
    assert xyz["A2"] == (20.0, 0.0, 0.0) and xyz["B3"] == (30.0, 3.0, 0.0)
    assert st.exciter_coordinates == (12.0, 0.0, 0.0)  # 0.3 L of the 40 m deck
    # every sensor is on a line; the mount (no driving-point sensor) is a marker
    on_lines = {n for ln in st.lines for n in ln}
    assert set(st.sensor_names) <= on_lines and st.exciter_point not in on_lines


def test_uff_15_and_82_read_back_by_pyuff_with_the_node_numbers(tmp_path):
    import pyuff

    from hydromodal.ema.uff import write_uff

    st = load_structure(_write(tmp_path))
    f = np.linspace(1.0, 4.0, 50)
    p = write_uff(tmp_path / "ema.uff", st, f, st.accelerance(f), [])
    sets = pyuff.UFF(str(p)).read_sets()
    assert [s["type"] for s in sets] == [15, 82, 82, 58, 58]
    n15 = sets[0]
    assert list(n15["node_nums"]) == [1, 7, EXCITER_NODE, FIXED_NODE0 + 1]
    np.testing.assert_allclose(np.c_[n15["x"], n15["y"], n15["z"]],
                               [[1, 0, 0], [2, 0.5, -1], [0, 0, 0], [5, 0, 0]])
    assert list(sets[1]["nodes"]) == [EXCITER_NODE, 1, 7]
    assert list(sets[2]["nodes"]) == [7, FIXED_NODE0 + 1]
    assert sets[1]["trace_num"] == 1 and sets[2]["trace_num"] == 2
    # the FRF records name the same nodes and the sensor's direction
    assert sets[4]["rsp_node"] == 7 and sets[4]["rsp_dir"] == -2
    assert sets[4]["ref_node"] == EXCITER_NODE


def test_footbridge_uff_shapes_carry_the_geometry_nodes(tmp_path):
    """pyuff reads the modes' shapes (UFF 55) at node numbers that UFF 15 places."""
    import pyuff

    from hydromodal.analysis.modal import identify
    from hydromodal.ema.uff import write_uff

    st = load_structure(default_structure_path())
    f = np.linspace(1.0, 10.0, 451)
    h = st.accelerance(f)
    fit = identify(f, h, noise=1e-6 * np.max(np.abs(h)) * np.ones(h.shape), f_lo=1.0,
                   f_hi=10.0, sensor_names=st.sensor_names)
    p = write_uff(tmp_path / "ema.uff", st, f, h, fit.modes)
    sets = pyuff.UFF(str(p)).read_sets()
    nodes15 = dict(zip(np.asarray(sets[0]["node_nums"], int),
                       zip(sets[0]["x"], sets[0]["y"], strict=True), strict=True))
    m2 = [s for s in sets if s["type"] == 55][1]  # torsion 1: edge B opposite to edge A
    by_node = dict(zip(np.asarray(m2["node_nums"], int), m2["r3"], strict=True))
    a2 = by_node[2]
    b2 = by_node[5]
    assert nodes15[2] == (20.0, 0.0) and nodes15[5] == (20.0, 3.0)
    assert a2 * b2 < 0 and abs(a2 + b2) < 1e-3 * abs(a2)
    assert len([s for s in sets if s["type"] == 82]) == 7
