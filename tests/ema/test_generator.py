import json
import math

import numpy as np
import pytest

from hydromodal.analysis.modal import identify, mac
from hydromodal.ema import generator as gen


@pytest.fixture(scope="module")
def suite():
    return gen.random_structures(60, seed=0)


def test_generator_is_seeded():
    a, b = gen.random_structure(7), gen.random_structure(7)
    assert a == b
    assert a != gen.random_structure(8)


def test_generator_covers_the_issue_ranges(suite):
    n_modes = [len(s.modes) for s in suite]
    n_sens = [len(s.sensors) for s in suite]
    assert min(n_modes) == 2 and max(n_modes) == 8
    assert min(n_sens) >= 3 and max(n_sens) <= 12 and max(n_sens) >= 10
    modes = [m for s in suite for m in s.modes]
    f = np.array([m.frequency_hz for m in modes])
    z = np.array([m.damping_ratio for m in modes])
    mass = np.array([m.modal_mass_kg for m in modes])
    assert f.min() >= 1.02 and f.max() <= 9.8
    assert np.sum(f <= 1.05) >= 3 and np.sum(f >= 9.5) >= 3
    assert z.min() >= 0.003 and z.max() <= 0.05 and z.min() < 0.0035 and z.max() > 0.045
    assert mass.min() >= 1e4 and mass.max() <= 5e5
    noise = np.array([s.noise_density for st in suite for s in st.sensors])
    assert noise.min() >= 1e-5 and noise.max() <= 1e-4
    part, closest = [], []
    for st in suite:
        sh = st.shape_matrix()
        for r, m in enumerate(st.modes):
            allv = np.append(sh[:, r], m.shape["X"])
            part.append(abs(m.shape["X"]) / np.max(np.abs(allv)))
        macs = [mac(sh[:, i], sh[:, j]) for i in range(sh.shape[1])
                for j in range(i + 1, sh.shape[1])]
        assert max(macs) < 0.9
        for a, b in zip(st.modes[:-1], st.modes[1:], strict=True):
            bw = (a.damping_ratio + b.damping_ratio) * a.frequency_hz
            closest.append((b.frequency_hz - a.frequency_hz) / bw)
    assert min(part) == pytest.approx(0.2, abs=0.01) and np.mean(np.array(part) < 0.3) > 0.05
    assert min(closest) >= 0.99 and sum(c < 1.5 for c in closest) >= 10


def test_synthetic_survey_noise_level():
    st = gen.random_structure(3)
    f = np.full(4000, 4.0)
    h, sig = gen.synthetic_survey(st, f, np.random.default_rng(0))
    ex = gen.default_exciter()
    # 4 Hz: a 2-cycle window (0.5 s); force M w^2 A at the envelope
    assert ex.force([4.0])[0] == pytest.approx(
        ex.moving_mass_kg * (2 * math.pi * 4.0) ** 2 * ex.envelope(4.0))
    expected = st.sensors[0].noise_density * math.sqrt(2 / (2 / 4.0)) / ex.force([4.0])[0]
    assert sig[0, 0] == pytest.approx(expected)
    n = h - st.accelerance(f)
    assert np.sqrt(np.mean(np.abs(n[0]) ** 2)) == pytest.approx(expected, rel=0.05)
    assert np.std(n[0].real) == pytest.approx(expected / math.sqrt(2), rel=0.05)


def test_detectability_is_20_db_on_the_best_sensor():
    st = gen.random_structure(5)
    snr = gen.resonant_snr(st)
    assert np.all(gen.detectable(st) == (snr >= 10))
    m = st.modes[0]
    ex = gen.default_exciter()
    f = np.array([m.frequency_hz])
    sig = gen.noise_std(st, f)[:, 0]
    resp = np.abs(st.accelerance(f)[:, 0])  # includes the other modes: close to its own
    assert np.max(resp / sig) == pytest.approx(snr[0], rel=0.2)
    assert ex.force(f)[0] > 1000


@pytest.mark.parametrize("seed", [0, 4, 11, 23, 42])
def test_generated_structures_are_identified(seed):
    st = gen.random_structure(seed)
    rng = np.random.default_rng(10_000 + seed)
    f, h, s, fit = gen.zoomed_survey(
        st, rng, lambda f, h, s: identify(f, h, noise=s, f_lo=1.0, f_hi=10.0))
    det = gen.detectable(st)
    sh = st.shape_matrix()
    assert len(fit.modes) == len(st.modes)
    for r, t in enumerate(st.modes):
        m = min(fit.modes, key=lambda m: abs(m.frequency_hz - t.frequency_hz))
        if not det[r]:
            continue
        assert abs(m.frequency_hz / t.frequency_hz - 1) < 0.002
        assert abs(m.damping_ratio / t.damping_ratio - 1) < 0.05
        assert mac(m.shape, sh[:, r]) >= 0.98
    assert fit.unexplained == []


# ---- field conditions (issue 19) ------------------------------------------------------
@pytest.fixture(scope="module")
def field_suite():
    return [gen.random_structure(s, field=True) for s in range(50)]


def test_field_draws_keep_the_structure_and_are_seeded(field_suite):
    from dataclasses import replace

    for seed in (0, 13):
        clean, fld = gen.random_structure(seed), field_suite[seed]
        assert gen.random_structure(seed, field=False) == clean
        assert fld.field is not None and fld.has_field and not clean.has_field
        # the same modes and sensors, field terms aside
        assert [replace(m, cubic_stiffness_per_m2=0.0, damping_per_m_s=0.0)
                for m in fld.modes] == list(clean.modes)
        assert [replace(s, fault=None) for s in fld.sensors] == list(clean.sensors)
    assert gen.random_structure(5, field=True) == field_suite[5]
    assert gen.random_structure(6, field=True) != field_suite[5]
    assert gen.random_structures(3, seed=4, field=True) == field_suite[4:7]


def test_field_draws_cover_the_issue_ranges(field_suite):
    from hydromodal.plant.field import equivalent_linear, injected_truth

    ratios, kinds, n_faults, drifts, nl, cx = [], set(), [], [], 0, 0
    for st in field_suite:
        ratios.append(float(np.max(gen.ambient_ratio(st))))
        inj = injected_truth(st)
        json.dumps(inj, allow_nan=False)  # plain JSON for --json and ema.h5
        faults = inj.get("sensors", {})
        n_faults.append(len(faults))
        for name, f in faults.items():
            kinds.update(f["kinds"])
            if "clipped" in f["kinds"]:  # clips the sensor's resonant response
                k = st.sensor_names.index(name)
                amp = gen.resonant_amplitudes(st) * np.abs(st.shape_matrix()[k])
                assert f["clip_m_s2"] < 0.61 * amp.max()
        amp = gen.resonant_amplitudes(st)
        for r, m in enumerate(st.modes):
            if m.cubic_stiffness_per_m2:
                nl += 1
                f_nl, z_nl = equivalent_linear(m, amp[r], "sine", "acceleration")
                drop = 1 - f_nl / m.frequency_hz
                assert 0.005 - 1e-9 <= drop <= 0.04 + 1e-9
                assert 1.0 - 1e-9 <= z_nl * f_nl / (m.damping_ratio * m.frequency_hz) <= 1.5
        if "drift" in inj:
            drifts.append(abs(inj["drift"]["frequency_change_percent"]))
        cx += "complex" in inj
    ratios = np.array(ratios)
    assert np.all(ratios <= 1.0 + 1e-9) and ratios.min() < 0.1 and ratios.max() > 0.9
    assert kinds == set(gen.FAULT_KINDS)
    assert max(n_faults) == 2 and min(n_faults) == 0 and 0.5 < np.mean(n_faults) < 1.2
    assert nl >= 10 and 10 <= len(drifts) <= 40 and max(drifts) > 0.2 and 10 <= cx <= 35


def test_ambient_ratio_against_the_response_psd():
    """One mode: the ratio's numerator is the band-integrated ambient response PSD of
    plant.field (which the twin reproduces, tests/rig/test_field_twin.py) within 1e-3."""
    from dataclasses import replace

    from hydromodal.plant.field import AmbientSource, FieldConditions, ambient_response_psd
    from hydromodal.plant.structure import Structure

    st = gen.random_structure(3)
    one = Structure("one", "X", st.modes[:1], st.sensors)
    one = replace(one, field=FieldConditions((AmbientSource("S1", "pink", 80.0),
                                              AmbientSource("X", "crowd", 30.0))))
    m = one.modes[0]
    f = m.frequency_hz * (1 + m.damping_ratio * np.linspace(-10, 10, 4001))
    psd = ambient_response_psd(one, f, gen.FIELD_RATE_HZ)
    k = int(np.argmax(np.abs(one.shape_matrix()[:, 0])))
    rms = np.sqrt(np.trapezoid(psd[k], f))
    # the exciter's survey response in the same band, from the twin's own FRF
    from hydromodal.config import load_config
    from hydromodal.ema.multisine import design_multisine

    fl, force = gen.default_exciter().survey_force()
    d = design_multisine(load_config("450kg"), 1.0, 10.0, 0.02)
    assert np.allclose(fl, d.lines_hz)
    band = (fl >= f[0]) & (fl <= f[-1])
    assert band.sum() >= 2
    hk = one.accelerance(fl[band])[k]
    res = np.sqrt(0.5 * np.sum(np.abs(hk * force[band]) ** 2))
    assert gen.ambient_ratio(one)[0] == pytest.approx(rms / res, rel=1e-3)


def test_a_field_structure_runs_on_the_twin(field_suite):
    from hydromodal.config import RigConfig
    from hydromodal.control.params import controller_params, controller_state
    from hydromodal.rig.simulated import SimulatedRig

    st = next(s for s in field_suite if s.field.drift and any(x.fault for x in s.sensors))
    cfg = RigConfig()
    rig = SimulatedRig(cfg, structure=st)
    out = rig.run_block(controller_state(), controller_params(cfg, runtime=True), 2000)
    assert np.all(np.isfinite(out)) and np.std(out[-len(st.sensors):], axis=1).max() > 0
