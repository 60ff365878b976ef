"""Every trip injected into the simulated rig: command to zero within one tick, manifold
off, event recorded, stroke never exceeded (valve-stuck: the overtravel is reported)."""

import numpy as np
import pytest

from hydromodal.config import RigConfig
from hydromodal.control.params import Signal
from hydromodal.rig.base import RECORD_FIELDS
from hydromodal.runtime.controller import Controller

F = {name: k for k, name in enumerate(RECORD_FIELDS)}
T_FAULT = 3.0


def run_with(fault, cfg=None, amplitude=0.03166, frequency=2.0, after=1.5):
    cfg = cfg or RigConfig()
    blocks = []
    ctl = Controller.on_twin(cfg, faults=[fault], on_block=blocks.append)
    ctl.advance(0.1)
    ctl.start_motion()
    ctl.advance(0.2)
    ctl.set_signal(Signal("sine", amplitude, frequency))
    ctl.set_compensator(True)
    ctl.start_signal()
    ctl.advance(T_FAULT + after - ctl.time_s)
    return ctl, np.concatenate(blocks, axis=1)


def assert_safe_stop(ctl, d, kind, cfg=None, max_delay_s=0.02):
    cfg = cfg or RigConfig()
    trip = d[F["trip"]]
    assert np.any(trip > 0), "no trip"
    k = int(np.argmax(trip > 0))
    t_trip = d[F["time"]][k]
    assert T_FAULT - 1e-9 <= t_trip <= T_FAULT + max_delay_s
    # command 0 V in the very tick of the trip and after it
    assert np.all(d[F["command"]][k:] == 0.0)
    assert d[F["command"]][k - 1] != 0.0
    # mode back to CONFIGURE in the same tick
    assert np.all(d[F["mode"]][k:] == 0.0)
    # manifold closes after its realistic delay and stays closed
    closed = np.nonzero(d[F["manifold"]][k:] < 0.5)[0]
    t_closed = d[F["time"]][k + closed[0]]
    assert t_closed - t_trip == pytest.approx(cfg.simulated_rig.manifold_delay_s, abs=3e-4)
    assert np.all(d[F["manifold"]][k + closed[0]:] < 0.5)
    # event recorded with its values
    trips = [e for e in ctl.events if e.trip]
    assert len(trips) == 1 and trips[0].kind == kind
    assert trips[0].time_s == pytest.approx(t_trip, abs=1e-9)
    assert ctl.state == "CONFIGURE" and ctl.tripped == kind
    return k


@pytest.mark.parametrize(
    ("fault", "kind"),
    [
        (("estop", T_FAULT), "estop"),
        (("lvdt-loss", T_FAULT), "lvdt-range"),
        (("lvdt-stuck", T_FAULT), "lvdt-stuck"),
        (("lvdt-nan", T_FAULT), "lvdt-nan"),
        (("pressure-drop", T_FAULT), "supply-pressure"),
        (("pressure-drop", T_FAULT, 33e6), "supply-pressure"),
        (("overrun", T_FAULT), "overrun"),
        (("gain-jump", T_FAULT), "acceleration"),
    ],
)
def test_trip_outcome(fault, kind):
    ctl, d = run_with(fault)
    assert_safe_stop(ctl, d, kind)
    cfg = RigConfig()
    assert np.max(np.abs(d[F["position"]])) < cfg.stroke_max_m
    assert np.max(np.abs(d[F["position"]])) < cfg.soft_max_m


def test_heartbeat_loss_trips_after_its_timeout():
    ctl, d = run_with(("heartbeat", T_FAULT))
    k = assert_safe_stop(ctl, d, "heartbeat", max_delay_s=0.52)
    assert d[F["time"]][k] - T_FAULT == pytest.approx(0.5, abs=0.011)


def test_stroke_soft_limit_trip_never_reaches_end_stop():
    """A reference offset bypassing validation drives the piston towards the end."""
    cfg = RigConfig()
    blocks = []
    ctl = Controller.on_twin(cfg, on_block=blocks.append)
    ctl.advance(0.1)
    ctl.start_motion()
    ctl.advance(0.2)

    ctl.cp.gen.ref_max = 0.2  # remove the reference clamp (a bug in a driver, say)
    ctl.cp.gen.offset = 0.15
    ctl.advance(20.0)
    d = np.concatenate(blocks, axis=1)
    assert ctl.tripped == "stroke"
    assert np.max(d[F["position"]]) < cfg.stroke_max_m
    assert np.all(d[F["command"]][np.argmax(d[F["trip"]] > 0):] == 0.0)


def test_following_error_trip():
    """A valve whose flow is much lower than modelled (worn valve): the error grows."""
    cfg = RigConfig()
    blocks = []
    ctl = Controller.on_twin(cfg, on_block=blocks.append)
    ctl.advance(0.1)
    ctl.start_motion()
    ctl.advance(0.2)

    ctl.rig.pp.ksv *= 0.002  # at most 3 mm/s: cannot follow a 10 mm/s offset ramp
    ctl.set_signal(Signal("hold", offset_m=0.05))
    ctl.advance(5.0)
    assert ctl.tripped == "following-error"
    d = np.concatenate(blocks, axis=1)
    assert np.max(np.abs(d[F["position"]])) < cfg.soft_max_m


def test_valve_saturation_trip():
    from hydromodal.config import load_config

    cfg = load_config("thesis-a1")  # the gains of this scenario are in A-I's units
    cfg.safety.following_error_abs_m = 0.09  # let the saturation check act first
    blocks = []
    ctl = Controller.on_twin(cfg, on_block=blocks.append)
    ctl.advance(0.1)
    ctl.start_motion()
    ctl.advance(0.2)

    ctl.rig.pp.ksv *= 0.002
    ctl.set_signal(Signal("hold", offset_m=0.05))
    ctl.advance(8.0)
    assert ctl.tripped == "valve-saturation"


def test_valve_stuck_overtravel_is_reported():
    cfg = RigConfig()
    ctl, d = run_with(("valve-stuck", T_FAULT), after=2.0)
    trip = d[F["trip"]]
    k = int(np.argmax(trip > 0))
    assert ctl.tripped == "following-error"
    assert np.all(d[F["command"]][k:] == 0.0)
    x = d[F["position"]]
    overtravel = np.max(np.abs(x[k:] - x[k]))
    t = d[F["time"]]
    closed = k + np.nonzero(d[F["manifold"]][k:] < 0.5)[0][0]
    # the piston keeps moving until the manifold closes, then stops
    assert t[closed] - t[k] == pytest.approx(cfg.simulated_rig.manifold_delay_s, abs=3e-4)
    assert np.ptp(x[closed + 50:]) < 1e-3
    print(f"valve-stuck overtravel after the trip: {overtravel * 1e3:.2f} mm "
          f"(manifold delay {cfg.simulated_rig.manifold_delay_s * 1e3:.0f} ms)")
    assert overtravel < 0.03
    assert np.max(np.abs(x)) < cfg.stroke_max_m


def test_estop_in_configure_latches_and_blocks_control():
    ctl = Controller.on_twin(RigConfig())
    ctl.advance(0.05)
    ctl.estop()
    ctl.advance(0.05)
    assert ctl.tripped == "estop"
    from hydromodal.errors import InputError

    with pytest.raises(InputError, match="latched"):
        ctl.enter_control()
    ctl.reset()
    ctl.advance(0.05)
    assert ctl.tripped is None
    ctl.enter_control()
    ctl.advance(0.05)
    assert ctl.state == "CONTROL"


def test_hardware_estop_line_cannot_be_reset_while_pressed():
    ctl = Controller.on_twin(RigConfig(), faults=[("estop", 0.1)])
    ctl.advance(0.05)
    ctl.start_motion()
    ctl.advance(0.2)
    assert ctl.tripped == "estop"
    assert "hardware line" in [e for e in ctl.events if e.trip][0].message
    ctl.reset()
    ctl.advance(0.1)
    assert ctl.tripped == "estop"  # the button is still pressed on the box
    assert not ctl.cp.safety.estop  # the rig no longer writes the settings array
