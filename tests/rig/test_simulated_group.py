"""The twin of several exciters on one structure (issue 22): one compiled lockstep loop,
the structure taking every exciter's force at its mount."""

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from hydromodal.config import RigConfig
from hydromodal.control.params import Signal
from hydromodal.errors import ConfigError, InputError, RigError
from hydromodal.plant.structure import default_structure_path, load_structure
from hydromodal.rig.base import RECORD_FIELDS
from hydromodal.rig.factory import make_rig_group, make_twin
from hydromodal.runtime.controller import Controller
from hydromodal.runtime.group import ControllerGroup

TWO_X = default_structure_path().with_name("structure-footbridge-2x.toml")
#: the footbridge in field conditions: ambient, drift, coupling, fixture, sensor faults
FIELD = Path(__file__).resolve().parents[2] / "benchmarks" / "structure-footbridge-field.toml"


def _quiet(st):
    """The structure without sensor noise (superposition is exact only without it)."""
    return dataclasses.replace(st, sensors=tuple(dataclasses.replace(s, noise_density=0.0)
                                                 for s in st.sensors))


@pytest.mark.parametrize("path", [None, FIELD], ids=["ideal", "field"])
def test_a_group_of_one_is_the_one_exciter_twin(path):
    """One exciter point: the lockstep loop gives the samples of the one-exciter twin
    (the same records, plant step and accelerometer noise; in field conditions the same
    ambient forces, drift, damping coupling, fixture and sensor faults)."""
    cfg = RigConfig()
    st = load_structure(path)
    assert st.has_field == (path is not None)
    ctl = Controller(cfg, make_twin(cfg, structure=st))
    grp = ControllerGroup(cfg, make_rig_group("sim", cfg, st))
    for c in (ctl, grp):
        c.close_loop()
    ctl.set_signal(Signal("sine", 0.004, 3.4))
    grp.set_signals({"X": Signal("sine", 0.004, 3.4)})
    ctl.start_signal()
    grp.start_signals()
    ctl.start_capture()
    grp.start_capture()
    ctl.advance(2.0)
    grp.advance(2.0)
    a, b = ctl.stop_capture(), grp.stop_capture()
    assert b.shape == a.shape and b.shape[1] == 10000
    # to rounding: the N-exciter modal rates sum in another order (bit-identical without
    # field terms; in field conditions within 1e-10 of each row's range)
    for f in (*[f"X.{f}" for f in RECORD_FIELDS[1:]], "X.force",
              *[f"acc_{s}" for s in st.sensor_names]):
        want = a[f.removeprefix("X.")]
        np.testing.assert_allclose(b[f], want, rtol=0,
                                   atol=1e-10 * max(np.max(np.abs(want)), 1e-300),
                                   err_msg=f)
    assert np.max(np.abs(a["acc_A2"])) > 1e-3  # it moved


def _run(cfg, st, amps, phases=(0.0, 0.0), f=3.4, t=3.0):
    grp = ControllerGroup(cfg, make_rig_group("sim", cfg, st, model="linear"))
    grp.close_loop()
    for c in grp.controllers:
        c.set_compensator(False)
    live = {n: Signal("sine", a, f, phase_rad=p)
            for n, a, p in zip(grp.names, amps, phases, strict=True) if a > 0}
    grp.set_signals(live)
    grp.start_capture()
    for n in live:
        grp[n].start_signal()
    grp.advance(t)
    return grp.stop_capture()


def test_superposition_on_the_linear_twin():
    """Linear plant, compensator off: the response to both exciters is the sum of the
    responses to each alone (the other holding its position), every accelerometer and
    load cell, to rounding."""
    cfg = RigConfig()
    st = _quiet(load_structure(TWO_X))
    rest = _run(cfg, st, (0.0, 0.0))
    one = _run(cfg, st, (0.003, 0.0))
    two = _run(cfg, st, (0.0, 0.002), phases=(0.0, 1.0))
    both = _run(cfg, st, (0.003, 0.002), phases=(0.0, 1.0))
    rows = ["X.force", "XB.force", "X.position", "XB.position",
            *[f"acc_{s}" for s in st.sensor_names]]
    for r in rows:
        d1, d2, d12 = one[r] - rest[r], two[r] - rest[r], both[r] - rest[r]
        scale = np.max(np.abs(d12))
        assert scale > 0 and np.max(np.abs(d1)) > 0 and np.max(np.abs(d2)) > 0
        np.testing.assert_allclose(d12, d1 + d2, atol=1e-9 * scale, err_msg=r)
    # and the exciters are coupled through the structure: XB's load cell moves when X
    # alone drives (it holds its position on a moving deck: ~0.5 % of X's force here)
    assert np.max(np.abs(one["XB.force"] - rest["XB.force"])) > 1e-3 * np.max(
        np.abs(one["X.force"] - rest["X.force"]))


def test_in_phase_and_anti_phase_drive_the_modes_the_shapes_say():
    """At torsion 1's frequency, X and XB in anti-phase drive it, in phase they cancel
    on it (the 2x footbridge: phi = +0.809 at X, -0.809 at XB)."""
    cfg = RigConfig()
    st = _quiet(load_structure(TWO_X))
    anti = _run(cfg, st, (0.002, 0.002), phases=(0.0, np.pi), t=4.0)
    same = _run(cfg, st, (0.002, 0.002), phases=(0.0, 0.0), t=4.0)
    # torsion 1: A2 and B2 opposite; the response at B2 with anti-phase forces is many
    # times that with in-phase forces
    tail = slice(-5000, None)
    assert np.std(anti["acc_B2"][tail]) > 5 * np.std(same["acc_B2"][tail])
    np.testing.assert_allclose(np.corrcoef(anti["acc_A2"][tail], anti["acc_B2"][tail])[0, 1],
                               -1.0, atol=0.1)


def test_the_sine_start_phase_of_each_exciter():
    cfg = RigConfig()
    st = load_structure(TWO_X)
    grp = ControllerGroup(cfg, make_rig_group("sim", cfg, st))
    grp.close_loop()
    grp.set_sines(2.0, [0.002, 0.003], [0.0, 0.7])
    grp.start_signals()
    grp.advance(3.0)  # past the fade-in
    grp.start_capture()
    grp.advance(1.0)
    b = grp.stop_capture()
    t = b["time"]
    t0 = float(grp["X"].cp.gen.t0)
    for n, a, ph in (("X", 0.002, 0.0), ("XB", 0.003, 0.7)):
        want = a * np.sin(2 * np.pi * 2.0 * (t - t0) + ph)
        np.testing.assert_allclose(b[f"{n}.reference"], want, atol=1e-9 * a)


def test_a_port_runs_nothing_alone_and_groups_need_one_clock():
    cfg = RigConfig()
    st = load_structure(TWO_X)
    grp = ControllerGroup(cfg, make_rig_group("sim", cfg, st))
    with pytest.raises(RigError, match="'XB' is one of a lockstep group"):
        grp["XB"].advance(0.01)
    fast = RigConfig()
    fast.controller.rate_hz = 4000.0
    with pytest.raises(InputError, match="one clock"):
        make_rig_group("sim", [cfg, fast], st)
    with pytest.raises(InputError, match="2 exciter points .* 3 configurations"):
        make_rig_group("sim", [cfg] * 3, st)
    with pytest.raises(ConfigError, match=r"--rig daqmx .* needs one with \[daqmx.exciters\]"):
        make_rig_group("daqmx", cfg, st)


def test_two_exciters_in_field_conditions():
    """The field conditions of the one-exciter twin hold for a group: the ambient forces
    (at a sensor point here), the drift, the damping coupling and the fixture (at the
    first mount) act on the one structure both exciters drive."""
    field = load_structure(FIELD).field
    st = load_structure(TWO_X)
    amb = dataclasses.replace(field.ambient[0], point="A2", rms_n=field.ambient[0].rms_n * 1e-3)
    st = dataclasses.replace(st, field=dataclasses.replace(field, ambient=(amb,)))
    assert st.has_field
    cfg = RigConfig()
    grp = ControllerGroup(cfg, make_rig_group("sim", cfg, st))
    grp.close_loop()
    grp.start_capture()
    grp.advance(2.0)
    rest = grp.stop_capture()
    # at rest the deck moves under the ambient forces alone (the noise-free load cells
    # hold still without them: 0.0 N exactly), and both load cells feel it
    assert np.std(rest["XB.force"]) > 1e-3 and np.std(rest["X.force"]) > 1e-3
    grp.set_sines(3.4, [0.002, 0.002], [0.0, np.pi])
    grp.start_signals()
    grp.start_capture()
    grp.advance(3.0)
    b = grp.stop_capture()
    assert np.all(np.isfinite(b.view(np.ndarray)))
    assert grp.tripped == {"X": None, "XB": None}
    assert np.std(b["acc_B2"][-5000:]) > 10 * np.std(rest["acc_B2"])


def test_the_per_sample_path_matches_the_block_path():
    """Each sample in Python around the ports' read/write and the group's step (the
    hardware-like path) gives the compiled loop's samples, a trip included."""
    cfg = RigConfig()
    st = _quiet(load_structure(TWO_X))  # the per-sample path draws its noise apart
    out = []
    for per_sample in (False, True):
        grp = ControllerGroup(cfg, make_rig_group(
            "sim", cfg, st, faults={"XB": [("lvdt-nan", 1.2)]}), per_sample=per_sample)
        grp.close_loop()
        grp.set_sines(3.4, [0.002, 0.003], [0.0, 2.0])
        grp.start_signals()
        grp.start_capture()
        grp.advance(1.0)
        out.append((grp.stop_capture(), grp.tripped))
    (a, ta), (b, tb) = out
    assert ta == tb == {"X": "group", "XB": "lvdt-nan"}
    skip = ("position", "velocity", "acceleration", "load_pressure")  # NaN per sample
    rows = [r for r in a.names if r.split(".")[-1] not in skip]
    assert "XB.force" in rows and "acc_B2" in rows
    for r in rows:
        np.testing.assert_allclose(b[r], a[r], rtol=1e-12, atol=1e-12, err_msg=r)
