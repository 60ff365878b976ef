"""Structures with several exciter points (issue 22): ``[[exciter]]`` tables, the FRF
matrix, geometry and the refusals (file and field named)."""

import math

import numpy as np
import pytest

from hydromodal.errors import ConfigError
from hydromodal.plant.structure import (
    EXCITER_NODE,
    ExciterPoint,
    default_structure_path,
    load_structure,
    point_nodes,
)

TWO_X = default_structure_path().with_name("structure-footbridge-2x.toml")

BASE = """name = "plate"
{top}
{exciters}
[[mode]]
name = "m1"
frequency_hz = 2.0
damping_ratio = 0.01
modal_mass_kg = 1000.0
shape = {{ {shape1} }}

[[mode]]
name = "m2"
frequency_hz = 5.0
damping_ratio = 0.02
modal_mass_kg = 800.0
shape = {{ {shape2} }}

[[sensor]]
name = "S1"
{s1}

[[sensor]]
name = "S2"
{s2}
"""


def _write(tmp_path, top='exciter_point = "X"', exciters='[[exciter]]\nname = "Y"\n',
           shape1="X = 1.0, Y = 0.5, S1 = 0.5, S2 = -0.5",
           shape2="X = 0.3, Y = -1.0, S1 = 1.0, S2 = 0.2", s1="", s2=""):
    p = tmp_path / "s.toml"
    p.write_text(BASE.format(top=top, exciters=exciters, shape1=shape1, shape2=shape2,
                             s1=s1, s2=s2))
    return p


def test_the_bundled_two_exciter_footbridge():
    st = load_structure(TWO_X)
    one = load_structure()
    assert st.exciter_points == ("X", "XB")
    assert st.exciter_point == "X"
    # the same bridge: the first column is the one-exciter footbridge's FRF
    f = np.linspace(1.0, 10.0, 37)
    np.testing.assert_allclose(st.accelerance(f), one.accelerance(f), rtol=1e-12)
    np.testing.assert_allclose(st.accelerance(f, exciter=0), one.accelerance(f), rtol=1e-12)
    # XB on edge B at 0.7 L: sin(0.7 pi), sin(1.4 pi), torsion with edge B's sign
    phx = st.mount_shapes()
    s07, s14 = math.sin(0.7 * math.pi), math.sin(1.4 * math.pi)
    np.testing.assert_allclose(phx[:, 1], [s07, -s07, s14, -s14], atol=1e-4)
    # in phase with equal forces: torsion 1 and bending 2 get no modal force at all
    np.testing.assert_allclose((phx @ [1.0, 1.0])[[1, 2]], 0.0, atol=1e-12)
    np.testing.assert_allclose((phx @ [1.0, -1.0])[[0, 3]], 0.0, atol=1e-12)
    g = st.geometry_json()
    ex = [q for q in g["points"] if q["kind"] == "exciter"]
    assert [q["name"] for q in ex] == ["X", "XB"]
    assert [q["node"] for q in ex] == [EXCITER_NODE, EXCITER_NODE + 1]
    assert ex[1]["xyz"] == [28.0, 3.0, 0.0]
    assert g["exciter_points"] == ["X", "XB"]
    nodes = point_nodes(st)
    assert len(set(nodes.values())) == len(nodes)


def test_accelerance_matrix_columns_and_reciprocity(tmp_path):
    st = load_structure(_write(tmp_path))
    f = np.array([1.0, 2.0, 3.3, 5.0, 7.5])
    hm = st.accelerance_matrix(f)
    assert hm.shape == (2, 2, 5)  # (S, N, F)
    for k, name in enumerate(st.exciter_points):
        np.testing.assert_allclose(hm[:, k], st.accelerance(f, exciter=name), rtol=1e-12)
        np.testing.assert_allclose(hm[:, k], st.accelerance(f, exciter=k), rtol=1e-12)
    # by hand at 3.3 Hz, sensor S2 over exciter Y: sum_r -w^2 phi_S2 phi_Y / (m D_r)
    w = 2 * math.pi * 3.3
    h = 0.0
    for fr, z, m, ps, py in ((2.0, 0.01, 1000.0, -0.5, 0.5), (5.0, 0.02, 800.0, 0.2, -1.0)):
        wr = 2 * math.pi * fr
        h += -w * w * ps * py / (m * (wr * wr - w * w + 2j * z * wr * w))
    assert hm[1, 1, 2] == pytest.approx(h, rel=1e-12)
    with pytest.raises(KeyError, match="'Z' is not an exciter point"):
        st.accelerance(f, exciter="Z")
    # the modal array of either mount
    np.testing.assert_allclose(st.modal_array("Y")["phi"], [0.5, -1.0])
    np.testing.assert_allclose(st.modal_array()["phi"], [1.0, 0.3])


def test_exciter_tables_alone_make_the_first_the_exciter_point(tmp_path):
    st = load_structure(_write(
        tmp_path, top="", exciters='[[exciter]]\nname = "X"\nnode = 500\ndirection = -3\n'
        '[[exciter]]\nname = "Y"\n'))
    assert st.exciter_points == ("X", "Y")
    assert (st.exciter_node, st.exciter_direction) == (500, -3)
    assert st.extra_exciters == (ExciterPoint("Y"),)
    assert point_nodes(st)["Y"] == EXCITER_NODE + 1


def test_a_file_with_one_exciter_keeps_its_meaning():
    st = load_structure()
    assert st.exciter_points == ("X",)
    assert st.extra_exciters == ()
    assert st.mount_shapes().shape == (4, 1)


def test_a_mode_may_have_a_node_at_one_exciter_but_not_at_all(tmp_path):
    st = load_structure(_write(tmp_path, shape1="X = 0.0, Y = 0.5, S1 = 0.5, S2 = -0.5"))
    assert st.mount_shapes()[0].tolist() == [0.0, 0.5]
    with pytest.raises(ConfigError, match=r"mode 1 \(m1\): shape is 0 at every exciter "
                       r"point \(X, Y\): no exciter"):
        load_structure(_write(tmp_path, shape1="X = 0.0, Y = 0.0, S1 = 0.5, S2 = -0.5"))


@pytest.mark.parametrize("kw, msg", [
    (dict(shape2="X = 0.3, S1 = 1.0, S2 = 0.2"), r"mode 2 \(m2\): shape lacks Y"),
    (dict(exciters='[[exciter]]\nname = "X"\n'), "exciter point name 'X' is used twice"),
    (dict(exciters='[[exciter]]\nname = "S1"\n', shape1="X = 1.0, S1 = 0.5, S2 = -0.5",
          shape2="X = 0.3, S1 = 1.0, S2 = 0.2"), "sensor name 'S1' is the exciter point"),
    (dict(exciters='[[exciter]]\nname = "Y"\nforce = 3\n'),
     r"exciter 1 \(Y\): unknown key 'force'"),
    (dict(exciters='[[exciter]]\nnode = 4\n'), "exciter 1: name .* is required"),
    (dict(exciters='[[exciter]]\nname = "Y"\ndirection = 4\n'),
     r"exciter 1 \(Y\): direction = 4 must be"),
    (dict(exciters='[[exciter]]\nname = "Y"\nnode = 1\n'),
     "node 1 is both 'Y' and 'S1'"),
    (dict(exciters='[[exciter]]\nname = "Y"\nnode = 9\n', s2="node = 9"),
     "node numbers must be unique"),
    (dict(top="", exciters='exciter_node = 3\n[[exciter]]\nname = "Y"\n',
          shape1="Y = 1.0, S1 = 0.5, S2 = -0.5", shape2="Y = 1.0, S1 = 1.0, S2 = 0.2"),
     "exciter_node without exciter_point"),
    (dict(top="", exciters=""), r"exciter_point .* is required \(or \[\[exciter\]\]"),
    (dict(top='exciter_point = "X"\nexciter_coordinates = [0, 0, 0]',
          s1="coordinates = [1, 0, 0]", s2="coordinates = [2, 0, 0]"),
     "geometry is all or nothing: exciter 'Y' coordinates missing"),
])
def test_bad_exciter_points_are_refused_with_the_field_named(tmp_path, kw, msg):
    p = _write(tmp_path, **kw)
    with pytest.raises(ConfigError, match=msg) as e:
        load_structure(p)
    assert str(e.value).startswith(str(p))


def test_geometry_with_every_exciter_point(tmp_path):
    st = load_structure(_write(
        tmp_path, top='exciter_point = "X"\nexciter_coordinates = [0, 0, 0]\n'
        'lines = [["X", "S1", "Y", "S2"]]',
        exciters='[[exciter]]\nname = "Y"\ncoordinates = [3, 0, 0]\n',
        s1="coordinates = [1, 0, 0]", s2="coordinates = [2, 0, 0]"))
    g = st.geometry_json()
    assert {q["name"]: q["xyz"] for q in g["points"]}["Y"] == [3.0, 0.0, 0.0]
    assert g["lines"] == [["X", "S1", "Y", "S2"]]
