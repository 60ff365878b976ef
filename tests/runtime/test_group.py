"""A group of controllers over several exciters in lockstep (issue 22): shared safety —
a trip of one exciter stops all in the tick it happens in — and refusals per exciter
before anything moves."""

import numpy as np
import pytest

from hydromodal.config import RigConfig
from hydromodal.control.params import Signal
from hydromodal.control.safety import TRIP_GROUP
from hydromodal.errors import InputError, RigError
from hydromodal.plant.structure import default_structure_path, load_structure
from hydromodal.rig.factory import make_rig_group
from hydromodal.runtime.group import ControllerGroup

TWO_X = default_structure_path().with_name("structure-footbridge-2x.toml")
T_FAULT = 2.0


def _group(faults=None, cfg=None):
    cfg = cfg or RigConfig()
    st = load_structure(TWO_X)
    return ControllerGroup(cfg, make_rig_group("sim", cfg, st, faults=faults))


def _running(faults, after=1.0):
    grp = _group(faults)
    grp.close_loop()
    grp.set_sines(3.4, [0.004, 0.003], [0.0, np.pi])
    grp.start_signals()
    grp.start_capture()
    grp.advance(T_FAULT + after - grp.time_s)
    return grp, grp.stop_capture()


@pytest.mark.parametrize(("fault", "kind", "delay_s"), [
    (("estop", T_FAULT), "estop", 0.0),
    (("lvdt-loss", T_FAULT), "lvdt-range", 0.0),
    (("lvdt-nan", T_FAULT), "lvdt-nan", 0.0),
    (("pressure-drop", T_FAULT), "supply-pressure", 0.02),
    (("overrun", T_FAULT), "overrun", 0.0),
])
def test_a_trip_on_one_exciter_stops_every_exciter_in_the_same_tick(fault, kind, delay_s):
    cfg = RigConfig()
    grp, b = _running({"XB": [fault]})
    trip_xb, trip_x = b["XB.trip"], b["X.trip"]
    assert np.any(trip_xb > 0), "no trip"
    k = int(np.argmax(trip_xb > 0))
    t_trip = b["time"][k]
    assert T_FAULT - 1e-9 <= t_trip <= T_FAULT + delay_s + 1e-9
    # the other exciter latches the group trip in the very same tick, not one later
    assert int(np.argmax(trip_x > 0)) == k
    assert trip_x[k] == TRIP_GROUP and trip_xb[k] not in (0, TRIP_GROUP)
    for n in grp.names:
        assert b[f"{n}.command", k - 1] != 0.0  # both were driving ...
        assert np.all(b[f"{n}.command", k:] == 0.0)  # ... and both stop in that tick
        assert np.all(b[f"{n}.mode", k:] == 0.0)
        # the manifold relays were commanded closed in that tick: closed after the delay
        closed = np.nonzero(b[f"{n}.manifold", k:] < 0.5)[0]
        assert b["time"][k + closed[0]] - t_trip == pytest.approx(
            cfg.simulated_rig.manifold_delay_s, abs=3e-4)
        assert np.all(b[f"{n}.manifold", k + closed[0]:] < 0.5)
        assert not grp[n].manifold_on and not grp.rig.ports[grp.index(n)].rs.manifold_cmd
        # no stroke exceeded
        assert np.max(np.abs(b[f"{n}.position"])) < cfg.soft_max_m
    assert grp.tripped == {"X": "group", "XB": kind}
    assert grp.trip_origin == ("XB", kind)
    # the events name the exciter
    notes = [e for e in grp.events if e.event.kind == "group-trip"]
    assert len(notes) == 1 and "exciter 'XB' tripped" in notes[0].event.message
    assert notes[0].event.time_s == pytest.approx(t_trip, abs=1e-9)
    own = [e for e in grp.events if e.event.trip and e.exciter == "XB"]
    assert [e.event.kind for e in own] == [kind]
    other = [e for e in grp.events if e.event.trip and e.exciter == "X"]
    assert [e.event.kind for e in other] == ["group"]
    assert "exciter 2 tripped" in other[0].event.message


def test_the_group_trip_holds_until_the_group_is_reset():
    grp, _ = _running({"XB": [("estop", T_FAULT)]}, after=0.2)
    with pytest.raises(InputError, match="'X': trip 'group' is latched"):
        grp.start_motion()
    # resetting one exciter alone does not let it run while the other is latched
    grp["X"].reset()
    grp.advance(0.02)
    assert grp.tripped["X"] == "group"
    grp.reset()
    grp.advance(0.05)
    # XB's E-stop line is still pressed: its trip stays, and with it X's
    assert grp.tripped == {"X": "group", "XB": "estop"}
    grp.rig.rp_rows[1].fault.estop_t = np.inf  # released
    grp.reset()
    grp.advance(0.05)
    assert grp.tripped == {"X": None, "XB": None}
    grp.close_loop()
    assert all(c.state == "CONTROL" for c in grp.controllers)


def test_a_refused_signal_on_one_exciter_writes_none():
    grp = _group()
    grp.close_loop()
    before = [float(c.cp.gen.amp) for c in grp.controllers]
    # 20 mm at 8 Hz breaks XB's acceleration envelope (limits.max_acceleration_m_s2)
    with pytest.raises(InputError, match=r"exciter 'XB': acceleration") as e:
        grp.set_sines(8.0, [0.001, 0.02])
    assert "exciter 'X'" not in str(e.value)
    assert [float(c.cp.gen.amp) for c in grp.controllers] == before
    with pytest.raises(InputError, match="exciter 'X': .*usable stroke"):
        grp.set_signals({"X": Signal("sine", 1.0, 1.0), "XB": Signal("sine", 0.001, 1.0)})
    assert [float(c.cp.gen.amp) for c in grp.controllers] == before
    # a start is refused unless every exciter can move; nothing starts
    grp.set_sines(2.0, [0.002, 0.002])
    grp["XB"].set_valve(False)
    with pytest.raises(InputError, match="exciter 'XB': the servovalve is OFF"):
        grp.start_signals()
    grp.advance(0.5)
    assert not grp.running and all(c.cs.gen.env == 0.0 for c in grp.controllers)


def test_an_arm_refused_on_one_exciter_opens_no_valve(monkeypatch):
    grp = _group()
    grp.advance(0.1)

    def refuse():
        raise RigError("servovalve ON refused: supply pressure 2.00 MPa outside the window")

    monkeypatch.setattr(grp.rig.ports[1], "arm", refuse)
    with pytest.raises(RigError, match="exciter 'XB': servovalve ON refused"):
        grp.start_motion()
    assert not any(c.valve_on for c in grp.controllers)
    assert all(c.state == "CONFIGURE" for c in grp.controllers)


def test_a_multisine_wave_per_exciter_on_one_clock():
    """Two different periodic waves, one per exciter, start in the same tick and play
    their own tables (the multi-input survey's excitation)."""
    fs = RigConfig().controller.rate_hz
    n = int(fs * 1.0)  # a 1 s period
    t = np.arange(n) / fs
    w1 = np.sin(2 * np.pi * 2 * t) + 0.5 * np.sin(2 * np.pi * 5 * t)
    w2 = np.sin(2 * np.pi * 3 * t + 1.0) + 0.5 * np.sin(2 * np.pi * 4 * t)
    w1, w2 = w1 / np.max(np.abs(w1)), w2 / np.max(np.abs(w2))
    grp = _group()
    grp.close_loop()
    grp.set_signals({"X": Signal("wave", 0.002, 1.0, waveform=w1),
                     "XB": Signal("wave", 0.001, 1.0, waveform=w2)})
    grp.start_signals()
    grp.advance(3.0)  # fade-in (fade_cycles seconds) done
    b = grp.record(2.0)
    assert b.shape[1] == 2 * n
    # one period later the references repeat, and each is its own table
    for name, a, w in (("X", 0.002, w1), ("XB", 0.001, w2)):
        r = b[f"{name}.reference"]
        np.testing.assert_allclose(r[n:], r[:n], atol=1e-12)
        k0 = int(round(float(grp[name].cs.gen.phase) / (2 * np.pi) * n))  # table index now
        idx = (np.arange(2 * n) - 2 * n + k0) % n
        np.testing.assert_allclose(r, a * w[idx], atol=a * 1e-6)
    assert b.names.count("acc_A1") == 1 and "XB.force" in b.names
    assert grp.force_fields == ("X.force", "XB.force")
    assert grp.command_fields == ("X.command", "XB.command")
    assert grp.sensor_fields == tuple(f"acc_{s}" for s in ("A1", "A2", "A3", "B1", "B2",
                                                           "B3"))
    assert set(grp.force_fields + grp.sensor_fields) <= set(b.names)


def test_the_preflight_of_every_exciter_names_the_one_that_fails():
    grp = _group()
    sig = {"X": Signal("sine", 0.002, 3.0), "XB": Signal("sine", 0.002, 3.0)}
    assert grp.preflight(sig) == []
    c = grp["XB"].cfg.controller
    grp["XB"].set_gains(20.0, c.ti_s, c.td_s)  # inside the gain range, beyond K_u
    bad = grp.preflight({**sig, "X": Signal("sine", 0.02, 9.0)})
    assert len(bad) == 3  # the gains of XB; the acceleration and critical speed of X
    assert bad[0].startswith("exciter 'XB': Kp 20") and "ultimate gain" in bad[0]
    assert bad[1].startswith("exciter 'X': acceleration")
    assert bad[2].startswith("exciter 'X': critical speed")


def test_a_host_fault_on_one_exciter_stops_both():
    """A hung supervisor of XB alone (its heartbeat stops): XB trips after its timeout
    and X with it, in that tick."""
    cfg = RigConfig()
    st = load_structure(TWO_X)
    grp = ControllerGroup(cfg, make_rig_group("sim", cfg, st),
                          host_faults={"XB": [("heartbeat", T_FAULT)]})
    grp.close_loop()
    grp.set_sines(3.4, [0.002, 0.002])
    grp.start_signals()
    b = grp.record(T_FAULT + 1.0 - grp.time_s)
    assert grp.tripped == {"X": "group", "XB": "heartbeat"}
    k = int(np.argmax(b["XB.trip"] > 0))
    assert b["time"][k] - T_FAULT == pytest.approx(cfg.safety.heartbeat_timeout_s, abs=0.011)
    assert int(np.argmax(b["X.trip"] > 0)) == k
    assert np.all(b["X.command", k:] == 0.0) and b["X.command", k - 1] != 0.0
