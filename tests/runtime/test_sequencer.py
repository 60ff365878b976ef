import pytest

from hydromodal.config import load_config
from hydromodal.runtime.controller import Controller
from hydromodal.runtime.plan import default_plan_path, load_plan, parse_plan
from hydromodal.runtime.sequencer import Sequencer


def _run(cfg, plan, compensate=True):
    ctl = Controller.on_twin(cfg)
    ctl.advance(0.1)
    ctl.start_motion()
    ctl.advance(0.3)
    phases = []
    res = Sequencer(ctl, compensate, progress=lambda i, n, ph, info: phases.append((i, ph))).run(
        plan)
    return ctl, res, phases


@pytest.mark.parametrize("mass", [0.0, 450.0])
def test_default_plan_every_mode_within_0_05_pct(mass):
    """Table 2.3 at 0 and 450 kg with the mass alone choosing the gains (issue 13)."""
    cfg = load_config("default").with_load_mass(mass)
    plan = load_plan(default_plan_path(), cfg)
    ctl, res, phases = _run(cfg, plan)
    assert ctl.tripped is None
    assert len(res) == 17
    for r in res:
        assert r.status == "ok", r
        assert abs(r.main_harmonic_error_pct) <= 0.05, r
        assert abs(r.true_main_harmonic_error_pct) <= 0.05, r
        assert 0.9 <= r.compensation_ratio <= 1.1
        assert r.dwell_cycles >= 10
        assert r.duration_s > 0
    assert [p for p in phases if p[0] == 1] == [
        (1, "fade-in"), (1, "settle"), (1, "compensate"), (1, "dwell"), (1, "fade-out"),
        (1, "done")]


def test_without_compensator_errors_are_the_plain_pid_ones():
    cfg = load_config("default")
    plan = parse_plan("10 1.27\n", cfg)
    _, res, _ = _run(cfg, plan, compensate=False)
    assert res[0].compensation_ratio == 1.0
    assert abs(res[0].main_harmonic_error_pct) > 0.5  # the P-D loop alone at 10 Hz


def test_timeout_reported_when_compensator_range_too_small():
    cfg = load_config("default")
    cfg.compensator.ratio_min = 0.999
    cfg.compensator.ratio_max = 1.001
    cfg.sequencer.compensate_timeout_s = 3.0
    plan = parse_plan("10 1.27\n", cfg)
    ctl, res, _ = _run(cfg, plan)
    assert res[0].status == "timeout"
    assert any("did not converge" in e.message for e in ctl.events)


def test_trip_stops_the_plan_and_marks_remaining_modes():
    cfg = load_config("default")
    plan = parse_plan("2 10\n3 5\n4 2\n", cfg)
    ctl = Controller.on_twin(cfg, faults=[("estop", 4.0)])
    ctl.advance(0.1)
    ctl.start_motion()
    ctl.advance(0.3)
    res = Sequencer(ctl).run(plan)
    assert [r.status for r in res] == ["tripped", "not-run", "not-run"]
    # recording went on for at least 1 s after the trip
    assert ctl.time_s - 4.0 >= cfg.sequencer.post_trip_record_s


@pytest.mark.parametrize("rel", [0.05, 0.5, 5.0, 50.0])
def test_noise_averaging_tolerances_stay_what_the_compensator_accepts(rel):
    """A small dwell far under the LVDT noise (an EMA dwell on a noisy rig) once asked the
    compensator for a 1.47 spread and a 0.6 convergence, which it refuses (InputError:
    the whole EMA ended).  The tolerances are clamped to its ranges, and applied."""
    from hydromodal.config import RigConfig

    ctl = Controller.on_twin(RigConfig())
    seq = Sequencer(ctl)
    a = 1e-4
    seq.noise_m = rel * a
    avg = seq.averaging(10.0, a)
    for k in ("steady_tolerance", "fine_steady_tolerance"):
        assert 0 < getattr(avg, k) <= 1.0
    for k in ("converge_tolerance", "fine_converge_tolerance"):
        assert 0 < getattr(avg, k) <= 0.1
    if rel >= 5:  # the unclamped spread was out of range here
        assert avg.steady_tolerance == 1.0
    ctl.set_compensator_averaging(avg.cycles_per_update, avg.steady_tolerance,
                                  avg.converge_tolerance)
    ctl.set_compensator_averaging(max(avg.fine_cycles, 1), avg.fine_steady_tolerance,
                                  avg.fine_converge_tolerance)
