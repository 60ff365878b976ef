"""The multi-input EMA on the twin of several exciters (ema/mimo_run.py; issue 22,
docs/model-notes.md §45)."""

import dataclasses
import json
import math
from pathlib import Path

import h5py
import numpy as np
import pytest

from hydromodal.analysis.modal import mac
from hydromodal.config import load_config
from hydromodal.ema import generator as gen
from hydromodal.ema.mimo_multisine import design_mimo_multisine
from hydromodal.ema.mimo_run import (
    MimoSettings,
    MimoSurvey,
    MimoTripped,
    check_mimo_structure,
    compare_mimo_with_truth,
    driving_sensors,
    kept_modes,
    mimo_frf,
    run_mimo_ema,
)
from hydromodal.ema.store import SurveyStore
from hydromodal.errors import InputError
from hydromodal.plant.structure import default_structure_path, load_structure
from hydromodal.rig.factory import make_twin_group

TWO_X = default_structure_path().with_name("structure-footbridge-2x.toml")
DRIVING = Path(__file__).with_name("data") / "structure-footbridge-2x-driving.toml"
CFG = load_config("450kg")


# ---- fast: the pieces -------------------------------------------------------------------
def test_driving_sensors_from_the_geometry():
    assert driving_sensors(load_structure(TWO_X)) == [None, None]
    st = load_structure(DRIVING)
    assert driving_sensors(st) == [st.sensor_names.index("AX"), st.sensor_names.index("BX")]
    # a sensor 2 mm off the mount, or measuring another direction, is not at it
    moved = dataclasses.replace(st, sensors=tuple(
        dataclasses.replace(s, coordinates=(28.0, 3.002, 0.0)) if s.name == "BX" else s
        for s in st.sensors))
    assert driving_sensors(moved)[1] is None
    turned = dataclasses.replace(st, sensors=tuple(
        dataclasses.replace(s, direction=2) if s.name == "AX" else s for s in st.sensors))
    assert driving_sensors(turned)[0] is None
    # the first exciter's driving_point_sensor names it without geometry
    named = dataclasses.replace(load_structure(TWO_X), driving_point_sensor="A1")
    assert driving_sensors(named) == [0, None]


def test_one_exciter_or_bad_settings_refused():
    with pytest.raises(InputError, match="1 exciter point"):
        check_mimo_structure(load_structure())
    for bad, needle in ((dict(periods=1), "--mimo-periods 1"),
                        (dict(design="sobol"), "--mimo-design"),
                        (dict(line_spacing_hz=1.0), "--line-spacing")):
        with pytest.raises(InputError, match=needle):
            MimoSettings(**bad).validate()
    with pytest.raises(InputError, match="survey lines"):
        run_mimo_ema(CFG, load_structure(TWO_X), 1.0, 1.1)


def _synthetic_survey(rng, periods=3, sigma_y=(1e-3, 3e-3, 2e-4)):
    """Hadamard blocks of a 2-exciter design through a known H with output noise of
    known std per sensor (E|n|^2 = sigma^2), and the unexcited bins' noise alone."""
    d = design_mimo_multisine(CFG, 1.0, 10.0, 0.05, 2)
    f = d.lines_hz
    s_n = len(sigma_y)
    h = (rng.standard_normal((s_n, 2, f.size)) + 1j * rng.standard_normal((s_n, 2, f.size)))
    sv = MimoSurvey(d, f)
    q = f.size - 1
    sv.noise_bins_hz = 0.5 * (f[1:] + f[:-1])
    sy = np.asarray(sigma_y)[None, :, None]
    for x in d.spectra() * 3e4:  # (N, F) force per block [N]
        noise = (rng.standard_normal((periods, s_n, f.size))
                 + 1j * rng.standard_normal((periods, s_n, f.size))) / math.sqrt(2) * sy
        sv.period_force.append(np.broadcast_to(x, (periods, *x.shape)).copy())
        sv.period_acc.append(np.einsum("sif,if->sf", h, x)[None] + noise)
        sv.noise_force.append(np.zeros((periods, 2, q), complex))
        sv.noise_acc.append((rng.standard_normal((periods, s_n, q))
                             + 1j * rng.standard_normal((periods, s_n, q))) / math.sqrt(2)
                            * sy)
    return sv, h


def test_mimo_frf_sigma_is_what_the_noise_gives():
    """sigma_oi^2 = sigma_o^2 / P (G_xx^-1)_ii from the unexcited bins: the normalised
    error of H has a mean square of 1 (over 2 x 3 x 180 values)."""
    rng = np.random.default_rng(45)
    sv, h = _synthetic_survey(rng)
    frf, floor = mimo_frf(sv, 3)
    z = np.abs(frf.h - h) / frf.sigma
    assert 0.85 <= float(np.mean(z**2)) <= 1.15
    assert np.allclose(frf.condition, 1.0, atol=1e-9)  # Hadamard blocks
    # the noise floor per sensor is the std per bin
    assert floor == pytest.approx([1e-3, 3e-3, 2e-4], rel=0.1)
    # the coherences come from the periods as blocks (B = 6 > N = 2): defined, near 1
    assert frf.blocks == 6 and np.all(np.isfinite(frf.multiple_coherence))


def test_kept_modes_drops_the_null_member_of_a_repeated_root():
    from hydromodal.analysis.modal.polyref import PolyFit, PolyMode

    def mode(f, size):
        return PolyMode(f, 0.01, np.ones(2), np.ones(2, complex), np.full((2, 2), size),
                        1.0, 10.0, 10, True)

    poles = np.array([-0.01 * 2 * np.pi * 5 + 2j * np.pi * 5] * 2)
    fit = PolyFit([mode(5.0, 1e-6), mode(5.0, 1e-12)], poles, np.ones((2, 2)), None, 1.0,
                  np.zeros(1), 1.0, 10.0, {}, [])
    assert [m.residues[0, 0] for m in kept_modes(fit)] == [1e-6]
    assert "not a mode" in fit.log[-1]
    fit.modes[1] = mode(5.0, 2e-8)  # 2 % of the other: a mode of the pair, kept
    assert len(kept_modes(fit)) == 2


# ---- slow: whole multi-input tests on the twin -------------------------------------------
@pytest.fixture(scope="module")
def footbridge_run(tmp_path_factory):
    st = load_structure(DRIVING)
    path = tmp_path_factory.mktemp("mimo") / "ema.h5"
    store = SurveyStore(path, CFG, st, DRIVING.read_text(), settings=MimoSettings(),
                        f_range=(1.0, 10.0), exciters=st.exciter_points)
    r = run_mimo_ema(CFG, st, 1.0, 10.0, survey_recorder=store)
    store.write_mimo(r)
    store.close()
    return st, r, path


@pytest.mark.slow
def test_two_exciter_footbridge_finds_its_modes(footbridge_run):
    st, r, _ = footbridge_run
    assert len(r.modes) == 4
    truth = compare_mimo_with_truth(r, st)
    assert [t["true_mode"] for t in truth] == [m.name for m in st.modes]
    for t in truth:
        # the clean twin: the survey's noise alone; 0.05 % and 2 % are 100x what was
        # measured (docs/model-notes.md §45) and far below the 0.5 % / 10 % of the issue
        assert abs(t["frequency_error_pct"]) < 0.05
        assert abs(t["damping_error_pct"]) < 2.0
        assert t["mac"] > 0.999
    # participation: bending 1 and torsion 2 in phase at X and XB, torsion 1 and
    # bending 2 in antiphase, equal magnitudes (the mounts' +-0.809 / +-0.951)
    for m, sign in zip(r.modes, (1, -1, -1, 1), strict=True):
        lx, lxb = m.participation
        assert abs(lx) == pytest.approx(abs(lxb), rel=0.01)
        assert np.sign((lxb / lx).real) == sign and abs((lxb / lx).imag) < 0.01
    # the input matrix: Hadamard blocks, well conditioned everywhere
    assert float(np.max(r.frf.condition)) < 10.0
    assert float(np.nanmin(r.frf.multiple_coherence)) > 0.99
    assert r.trips == []
    # the appropriated dwells on the identified modes (model-notes §46, the issue's
    # MIF >= 0.95 on every footbridge mode with two exciters)
    assert [d["frequency_hz"] for d in r.dwells] == pytest.approx([1.85, 3.4, 6.9, 8.7],
                                                                 rel=1e-3)
    for d in r.dwells:
        assert d["status"] == "ok" and d["mif"] >= 0.95, d
        assert d["max_phase_dev_deg"] < 5.0 and d["ratio_error"] < 0.02


@pytest.mark.slow
def test_shipped_two_exciter_footbridge_finds_its_four_modes():
    """data/structure-footbridge-2x.toml (no sensor on a mount): its four modes, and no
    fifth (a null member of a repeated root is not a mode: model-notes §45.5)."""
    st = load_structure(TWO_X)
    r = run_mimo_ema(CFG, st, 1.0, 10.0)
    truth = compare_mimo_with_truth(r, st)
    assert [t["true_mode"] for t in truth] == [m.name for m in st.modes]
    for t in truth:
        assert abs(t["frequency_error_pct"]) < 0.05 and abs(t["damping_error_pct"]) < 2.0
        assert t["mac"] > 0.999
    assert r.reciprocity == [] and r.driving_point == []  # no mount carries a sensor
    assert len(r.modes) == 4
    # the appropriated dwells of the identified fit: every mode alone (MIF >= 0.95), in
    # phase or in antiphase as the structure's symmetry says
    assert [d["status"] for d in r.dwells] == ["ok"] * 4
    assert [d["mode"] for d in r.dwells] == [1, 2, 3, 4]
    for d, m in zip(r.dwells, st.modes, strict=True):
        assert d["mif"] >= 0.95 and d["max_phase_dev_deg"] < 5.0
        x, xb = d["target_ratio"]
        want = np.sign(m.shape["XB"] / m.shape["X"])
        assert abs(abs(x) - abs(xb)) < 0.02 and np.sign(xb / x) == want


@pytest.mark.slow
def test_reciprocity_and_driving_point_phase(footbridge_run):
    st, r, _ = footbridge_run
    assert len(r.reciprocity) == 4  # one band per mode, X/XB
    for c in r.reciprocity:
        assert c.relative_difference < 0.02 and c.ok
    assert [c.ref for c in r.driving_point] == [0, 1]
    for c in r.driving_point:
        assert c.ok and c.share_in_range >= 0.95
        # between 0 and 180 degrees at every mode's nearest line (90 at the resonance
        # itself; a line up to half a spacing off it, 0.01 Hz against bending 1's
        # half-power half-width of 0.015 Hz, is up to 34 degrees from it)
        assert all(0.0 < p < 180.0 for p in c.phase_at_modes_deg)
    # the check can fail: BX's FRFs 5 % high break reciprocity
    from hydromodal.analysis.mimo_checks import reciprocity

    h = r.frf.h.copy()
    h[r.driving_sensors[1]] *= 1.05
    bad = reciprocity(r.frf.freqs_hz, h, r.driving_sensors,
                      [(m.frequency_hz, m.damping_ratio) for m in r.modes], r.frf.sigma)
    assert all(not c.ok for c in bad)


@pytest.mark.slow
def test_ema_h5_carries_the_mimo_results(footbridge_run):
    st, r, path = footbridge_run
    with h5py.File(path, "r") as f:
        g = f["mimo"]
        s_n, n_x = len(st.sensors), 2
        assert g["h_re"].shape == (s_n, n_x, r.frf.freqs_hz.size)
        assert g["partial_coherence"].shape == (s_n, n_x, r.frf.freqs_hz.size)
        assert g["cmif"].shape == (2, r.frf.freqs_hz.size)
        assert g["participation_re"].shape == (4, 2) and g["shapes"].shape == (s_n, 4)
        assert json.loads(g.attrs["exciter_names"]) == ["X", "XB"]
        assert len(json.loads(g.attrs["checks"])["reciprocity"]) == 4
        # every exciter's channels recorded, the whole test long
        n = f["raw/XB.force"].shape[0]
        assert f["raw/X.force"].shape[0] == n == f["raw/acc_BX"].shape[0]
        assert n / f["raw/XB.force"].attrs["rate_hz"] == pytest.approx(r.simulated_s, abs=2)
        np.testing.assert_allclose(f["frf/h_re"][()], r.frf.h[:, 0].real)
    from hydromodal.ema.store import load_frf

    assert load_frf(path).h.shape == (s_n, r.frf.freqs_hz.size)  # ema identify reads it


@pytest.mark.slow
def test_symmetric_repeated_pair_both_modes_found_by_mimo():
    """Seed 0: a repeated pair (equal frequencies, damping 5-15 % apart) -- the
    poly-reference run on the twin finds both members, told apart by their shapes."""
    import sys

    sys.path.insert(0, str(Path(__file__).parents[2] / "benchmarks"))
    from bench_mimo_id import match, pair_row

    case = gen.symmetric_structure(0)
    assert case.kind == "repeated"
    st = case.structure
    r = run_mimo_ema(CFG, st, 1.0, 10.0)
    got, spurious = match(st, r.modes)
    n, pair_mac = pair_row(case, got)
    assert n == 2 and pair_mac <= 0.1
    assert len(got) == len(st.modes) and spurious == 0
    a, b = (got[k] for k in case.pair)
    assert mac(a.shape, b.shape) <= 0.1


@pytest.mark.slow
def test_a_trip_mid_survey_stops_every_exciter_and_keeps_the_data(tmp_path):
    st = load_structure(TWO_X)
    rig = make_twin_group(CFG, st, faults={"XB": [("estop", 150.0)]})
    path = tmp_path / "ema.h5"
    store = SurveyStore(path, CFG, st, TWO_X.read_text(), f_range=(1.0, 10.0),
                        exciters=st.exciter_points)
    with pytest.raises(MimoTripped, match="exciter 'XB' tripped") as exc:
        run_mimo_ema(CFG, st, 1.0, 10.0, rig=rig, survey_recorder=store)
    store.write_trip(str(exc.value), exc.value.events)
    store.close()
    kinds = {(e["exciter"], e["kind"]) for e in exc.value.events}
    assert (None, "group-trip") in kinds
    with h5py.File(path, "r") as f:
        rate = f["raw/X.force"].attrs["rate_hz"]
        n = f["raw/X.force"].shape[0]
        # recorded up to the trip and a little beyond (the shutdown), not more
        assert 150.0 <= n / rate <= 152.0
        cmd_x = f["raw/X.reference"][()]
        assert "XB" in f.attrs["trip"]
    t = np.arange(n) / rate
    assert np.max(np.abs(cmd_x[t < 149.0])) > 1e-4  # the survey ran before the trip


@pytest.mark.slow
def test_a_trip_in_the_dwells_keeps_the_identification_and_the_dwells_before_it():
    """An E-stop on XB during the appropriated dwells (the survey ends at ~805 s): every
    exciter stops, and the modes identified and the dwells done before it are kept
    (``MimoTripped.result``), the stopped dwell marked tripped; the dwells are numbered
    as the result's modes."""
    st = load_structure(TWO_X)
    rig = make_twin_group(CFG, st, faults={"XB": [("estop", 860.0)]})
    with pytest.raises(MimoTripped, match="exciter 'XB' tripped") as exc:
        run_mimo_ema(CFG, st, 1.0, 10.0, rig=rig)
    r = exc.value.result
    assert r is not None and len(r.modes) == 4 and r.trips
    assert r.stages[-1]["stage"] == "dwells"
    status = [d["status"] for d in r.dwells]
    # run from the highest mode down (listed in the fit's order): at 860 s the three
    # upper ones are done, bending 1's is the one the trip stopped
    assert status == ["tripped", "ok", "ok", "ok"]
    number = {id(m.mode): m.index for m in r.modes}
    assert all(d["mode"] == number[id(r.fit.modes[d["fit_mode"]])] for d in r.dwells)
    done = [d for d in r.dwells if d["status"] == "ok"]
    assert all(d["mif"] >= 0.95 for d in done)
