"""Appropriated multi-exciter sine dwells on the twin (ema/appropriated.py, issue 22,
docs/model-notes.md §46): the two-exciter footbridge, a heavy second exciter whose force
the structure's motion dominates, a close pair one exciter cannot isolate, a pair no
force ratio can, the tuning to the phase resonance, and a trip mid-dwell."""

import dataclasses
import json

import numpy as np
import pytest

from hydromodal.analysis.modal.appropriation import Appropriation, appropriate_modes
from hydromodal.analysis.modal.polyref import identify_polyref
from hydromodal.config import RigConfig
from hydromodal.ema.appropriated import AppropriatedSettings, run_appropriated_dwells
from hydromodal.errors import InputError
from hydromodal.plant.structure import default_structure_path, load_structure
from hydromodal.rig.factory import make_twin_group
from hydromodal.runtime.group import ControllerGroup

GRID = np.round(np.arange(1.0, 10.0 + 1e-9, 0.005), 6)
#: each judged sensor's phase within this of -90 deg on the footbridge: the other modes'
#: and the residual share at a line shift it by up to ~2 deg (bending 2 and torsion 2,
#: whose MIF by the fit itself is 0.998-0.999)
PHASE_TOL_DEG = 3.0


def _two_x():
    return load_structure(default_structure_path().with_name("structure-footbridge-2x.toml"))


def _fit(st):
    """The poly-reference fit of the structure's exact accelerance matrix."""
    h = st.accelerance_matrix(GRID)
    return identify_polyref(GRID, h, 1e-3 * np.abs(h) + 1e-9)


def _group(st, cfgs=None, faults=None):
    cfgs = cfgs or RigConfig()
    grp = ControllerGroup(cfgs, make_twin_group(cfgs, st, faults=faults))
    grp.close_loop()
    return grp


def _variant(st, mode: int, **kw):
    """``st`` with one mode changed (``frequency_hz``, or ``xb`` its shape at XB)."""
    ms = list(st.modes)
    m = ms[mode]
    if "xb" in kw:
        m = dataclasses.replace(m, shape={**m.shape, "XB": kw.pop("xb")})
    ms[mode] = dataclasses.replace(m, **kw)
    return dataclasses.replace(st, modes=tuple(ms))


@pytest.fixture(scope="module")
def footbridge():
    st = _two_x()
    return st, _fit(st)


@pytest.mark.slow
def test_every_mode_of_the_two_exciter_footbridge_reaches_mif_095(footbridge):
    st, fit = footbridge
    grp = _group(st)
    res = run_appropriated_dwells(grp, fit)
    assert [d.mode for d in res] == [0, 1, 2, 3]
    for d, t in zip(res, st.modes, strict=True):
        assert d.status == "ok", d.reason
        assert d.mif >= 0.95  # the target (measured 0.998-1.000)
        assert d.max_phase_dev_deg <= PHASE_TOL_DEG
        # bending 2 and torsion 2 have nodes at A2 and B2 (mid-span): reported, not judged
        assert d.judged.sum() == (4 if t.name.endswith("2") else 6)
        # in phase where the mode has one sign at both mounts (bending 1, torsion 2), in
        # antiphase where not (torsion 1, bending 2), and the forces do what was asked
        ach = d.achieved_ratio
        assert np.sign(ach[0].real * ach[1].real) == np.sign(t.shape["X"] * t.shape["XB"])
        assert d.last.ratio_error <= 0.02
        assert np.max(np.abs(ach.imag)) < 0.01
        assert d.refined_frequency_hz == pytest.approx(t.frequency_hz, rel=2e-4)
        assert all(0.9 <= r <= 1.1 for r in d.compensation_ratio)
        assert "envelope" in d.level_limit and not d.scaled
    out = json.loads(json.dumps([d.to_json() for d in res]))
    assert out[0]["status"] == "ok" and len(out[0]["sensor_phase_deg"]) == 6
    assert out[1]["target_ratio"][0] * out[1]["target_ratio"][1] < 0
    assert not grp.any_tripped and not grp.running


@pytest.mark.slow
def test_a_heavy_exciter_has_its_force_ratio_held(footbridge):
    """XB carries 450 kg: its load cell reads mostly the structure's motion at its mount,
    so the commands from the moving masses miss the ratio by ~70 %.  The measured
    commands-to-forces matrix (one probe per exciter) and one Newton step hold it within
    2 %; without corrections the dwell says the ratio is off."""
    st, fit = footbridge
    cfgs = [RigConfig(), RigConfig().with_load_mass(450.0)]
    d = run_appropriated_dwells(_group(st, cfgs), fit, AppropriatedSettings(modes=(1,)))[0]
    first = d.points[0]
    assert first.ratio_error > 0.5
    assert sum(p.probe for p in d.points) == 2
    assert d.status == "ok", d.reason
    assert d.last.ratio_error <= 0.02 and not d.last.probe
    assert d.mif >= 0.95 and d.max_phase_dev_deg <= PHASE_TOL_DEG
    raw = run_appropriated_dwells(_group(st, cfgs), fit, AppropriatedSettings(
        modes=(1,), force_iterations=0))[0]
    assert raw.status == "phase-off" and "force ratio" in raw.reason
    assert len(raw.points) == 1 and raw.last.ratio_error > 0.5


def test_a_close_pair_one_exciter_cannot_isolate_the_pair_does():
    """Torsion 1 moved to 1.90 Hz, 2.7 % above bending 1: X alone at bending 1 drives
    torsion 1 too (MIF 0.90, the far edge 21 deg off quadrature); X and XB in phase
    cancel it (MIF > 0.9999)."""
    st = _variant(_two_x(), 1, frequency_hz=1.90)
    fit = _fit(st)
    assert len(fit.modes) == 4
    pair = run_appropriated_dwells(_group(st), fit, AppropriatedSettings(modes=(0,)))[0]
    alone = [Appropriation(a.frequency_hz, np.array([1.0, 0.0]), a.mif, a.purity)
             for a in appropriate_modes(fit)]
    one = run_appropriated_dwells(_group(st), fit, AppropriatedSettings(
        modes=(0,), isolate_min=0.0), appropriations=alone)[0]
    assert pair.status == "ok" and pair.mif > 0.9999
    assert pair.max_phase_dev_deg < 1.0
    assert one.status == "mif-low" and 0.85 < one.mif < 0.93
    assert one.max_phase_dev_deg > 15.0


def test_a_pair_the_exciter_points_cannot_tell_apart_is_reported():
    """Torsion 1 at 1.90 Hz with the same sign at XB as bending 1 (+0.809): both modes
    have the same participation at the two mounts, no force ratio drives one without
    the other (the fit's best reaches MIF 0.90), so neither is dwelled."""
    st = _variant(_two_x(), 1, frequency_hz=1.90, xb=0.809)
    fit = _fit(st)
    grp = _group(st)
    t0 = grp.time_s
    res = run_appropriated_dwells(grp, fit, AppropriatedSettings(modes=(0, 1)))
    for d in res:
        assert d.status == "not-isolable" and not d.points
        assert "cannot isolate" in d.reason and "MIF 0.9" in d.reason
    assert grp.time_s == t0  # nothing ran
    assert res[0].to_json()["mif"] is None


def test_the_dwell_tunes_to_the_phase_resonance_and_refines_the_damping():
    """A fit 0.5 % high on bending 1 (1.86 Hz for 1.85): the first point is 30 deg off
    quadrature; the tuning steps reach the twin's phase resonance and the two points'
    phases give its damping."""
    st = _two_x()
    fit = _fit(_variant(st, 0, frequency_hz=1.86))
    d = run_appropriated_dwells(_group(st), fit, AppropriatedSettings(modes=(0,)))[0]
    assert abs(d.points[0].modal_phase_deg + 90.0) > 20.0
    assert d.status == "ok", d.reason
    assert abs(d.last.modal_phase_deg + 90.0) <= 0.5
    assert d.last.frequency_hz == pytest.approx(1.85, rel=5e-4)
    assert d.refined_frequency_hz == pytest.approx(1.85, rel=2e-4)
    assert d.refined_damping_ratio == pytest.approx(0.008, rel=0.1)
    assert d.mif >= 0.95


def test_a_trip_on_one_exciter_mid_dwell_stops_all_and_returns_what_it_has(footbridge):
    """An E-stop on XB at 10 s, in the settling of the second dwell (bending 2; torsion 2
    is done): every exciter stops in that tick, the dwell returns at once as tripped, the
    finished dwell is kept and no later mode is run."""
    st, fit = footbridge
    grp = _group(st, faults={"XB": [("estop", 10.0)]})
    res = run_appropriated_dwells(grp, fit)
    assert [d.mode for d in res] == [2, 3]
    assert res[1].status == "ok" and res[1].mif >= 0.95
    d = res[0]
    assert d.status == "tripped" and d.trip == ("XB", "estop")
    assert "exciter 'XB' tripped" in d.reason
    assert grp.tripped == {"X": "group", "XB": "estop"}
    assert 10.0 <= d.time_s <= 11.0
    assert d.to_json()["trip"] == ["XB", "estop"]
    with pytest.raises(InputError, match="tripped .exciter 'XB': estop.; reset it first"):
        run_appropriated_dwells(grp, fit)


def test_refusals():
    st = _two_x()
    fit = _fit(st)
    grp = ControllerGroup(RigConfig(), make_twin_group(RigConfig(), st))
    with pytest.raises(InputError, match="ratio_tol"):
        run_appropriated_dwells(grp, fit, AppropriatedSettings(ratio_tol=0.0))
    with pytest.raises(InputError, match="modes"):
        run_appropriated_dwells(grp, fit, AppropriatedSettings(modes=(7,)))
    h = st.accelerance_matrix(GRID)[:, :1]
    fit1 = identify_polyref(GRID, h, 1e-3 * np.abs(h) + 1e-9)
    with pytest.raises(InputError, match="1 references but the group 2"):
        run_appropriated_dwells(grp, fit1)


def test_the_force_vector_is_scaled_as_a_whole_never_one_exciter():
    """XB allowed half the acceleration of X: XB's envelope sets the level and X runs
    below its own, the ratio unchanged; at the full envelope (share 1) a tuning step
    that needs 1 % more stroke scales the whole vector down and says so."""
    from hydromodal.ema.survey import envelope_amplitude

    st = _two_x()
    fit = _fit(st)
    cfg = RigConfig()
    half = dataclasses.replace(cfg, limits=dataclasses.replace(
        cfg.limits, max_acceleration_m_s2=0.5 * cfg.limits.max_acceleration_m_s2))
    d = run_appropriated_dwells(_group(st, [cfg, half]), fit,
                                AppropriatedSettings(modes=(1,)))[0]
    assert d.status == "ok", d.reason
    assert d.level_limit == "exciter 'XB' at 0.6 of its envelope"
    amp = np.abs(d.last.command_m)
    assert amp[1] == pytest.approx(0.6 * envelope_amplitude(half, d.last.frequency_hz),
                                   rel=1e-3)
    assert amp[0] == pytest.approx(amp[1], rel=1e-3)  # equal forces: X at 0.3 of its own
    assert d.last.ratio_error <= 0.02
    # a stroke-limited envelope (80 mm of stroke: 31 mm at 1.85 Hz, both frequencies),
    # the full envelope and a fit 0.5 % high: the step down in frequency needs more
    # stroke for the same force, and the whole vector is scaled down
    short = dataclasses.replace(cfg, actuator=dataclasses.replace(cfg.actuator,
                                                                  stroke_m=0.08))
    fit_hi = _fit(_variant(st, 0, frequency_hz=1.86))
    d = run_appropriated_dwells(_group(st, short), fit_hi, AppropriatedSettings(
        modes=(0,), share=1.0, max_response_m_s2=100.0))[0]
    f0, f1 = d.points[0].frequency_hz, d.last.frequency_hz
    assert (f1 / f0) ** 2 == pytest.approx(0.989, abs=5e-4)
    assert len(d.scaled) == 1 and "force vector scaled to 98.9%" in d.scaled[0]
    env = envelope_amplitude(short, f1)
    assert np.abs(d.last.command_m) == pytest.approx([env, env], rel=1e-6)
    assert d.last.ratio_error <= 0.02 and d.status == "ok", d.reason


def test_a_singular_force_correction_refuses_that_mode_only(footbridge, monkeypatch):
    """A commands-to-forces matrix that cannot be inverted (np.linalg raising in the
    correction) refuses that mode's dwell with the reason named, the signals stopped,
    and the next mode is dwelled: no traceback, nothing lost (review, session 9)."""
    from hydromodal.ema import appropriated

    st, fit = footbridge
    grp = _group(st)
    real = appropriated._Runner._dwell
    calls = []

    def failing(self, d, r, app):
        calls.append(r)
        if len(calls) == 1:
            grp.start_signals()  # running when it fails, as in a correction step
            raise np.linalg.LinAlgError("Singular matrix")
        return real(self, d, r, app)

    monkeypatch.setattr(appropriated._Runner, "_dwell", failing)
    res = run_appropriated_dwells(grp, fit, AppropriatedSettings(modes=(3, 2)))
    by_mode = {d.mode: d for d in res}  # run from the highest down: mode 3 first
    assert calls[0] == 3 and {k: d.status for k, d in by_mode.items()} == {
        3: "refused", 2: "ok"}
    assert "force correction failed" in by_mode[3].reason
    assert "Singular" in by_mode[3].reason
    assert by_mode[2].mif >= 0.95 and not grp.any_tripped
