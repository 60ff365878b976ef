"""The EMA's field checks on synthetic data whose answer is known."""

import dataclasses
import math

import numpy as np
import pytest

from hydromodal.analysis.modal import identify
from hydromodal.ema import checks, report
from hydromodal.ema import generator as gen
from hydromodal.ema.multisine import ChannelMonitor, ChannelStats
from hydromodal.plant.structure import load_structure


@pytest.fixture(scope="module")
def bridge():
    return load_structure()


@pytest.fixture(scope="module")
def grid():
    return np.arange(1.01, 10.0, 0.02)


@pytest.fixture(scope="module")
def fitted(bridge, grid):
    rng = np.random.default_rng(3)
    h, sig = gen.synthetic_survey(bridge, grid, rng)
    fit = identify(grid, h, noise=sig, f_lo=1.0, f_hi=10.0, sensor_names=bridge.sensor_names)
    assert len(fit.modes) == 4
    return fit, h, sig


def _stats(ns, **over):
    base = dict(peak=np.full(ns, 1.0), flat_share=np.full(ns, 1e-5), hum=np.full(ns, 2.0),
                hum_m_s2=np.full(ns, 1e-5), rms=np.full(ns, 0.2), std_zero=np.zeros(ns, bool))
    base.update(over)
    return ChannelStats(**base)


def test_sensor_flags_name_dead_clipped_and_hum_channels():
    names = ["a", "b", "c", "d", "e"]
    st = _stats(5, rms=np.array([0.2, 0.001, 0.2, 0.2, 0.0]),
                flat_share=np.array([1e-5, 1e-5, 0.02, 1e-5, 0.0]),
                hum=np.array([2.0, 2.0, 2.0, 300.0, 2.0]),
                std_zero=np.array([False, False, False, False, True]))
    snr = np.array([1e4, 1.1, 1e4, 1e4, 1.0])
    flags = checks.sensor_flags(names, [50.0] * 5, st, snr)
    got = {(f.kind, f.subject) for f in flags}
    assert got == {("sensor-dead", "b"), ("sensor-clipped", "c"), ("sensor-hum", "d"),
                   ("sensor-dead", "e")}
    # a quiet but live channel (its lines well above its noise bins) is not dead
    snr[1] = 50.0
    assert ("sensor-dead", "b") not in {(f.kind, f.subject) for f in checks.sensor_flags(
        names, [50.0] * 5, st, snr)}
    # a channel at its own electrical noise is dead, whatever the others do ...
    snr[1] = 1.8
    flags = checks.sensor_flags(names, [50.0] * 5, st, snr, [5e-4] * 5)
    assert ("sensor-dead", "b") in {(f.kind, f.subject) for f in flags}
    # ... unless it carries the exciter's lines (a live sensor near a node, a noisy one)
    snr[1] = 50.0
    flags = checks.sensor_flags(names, [50.0] * 5, st, snr, [5e-4] * 5)
    assert ("sensor-dead", "b") not in {(f.kind, f.subject) for f in flags}


def test_sensor_flags_quiet_on_healthy_channels_and_common_distortion():
    # the exciter's distortion at 50 Hz on every channel alike is not hum
    st = _stats(4, hum=np.full(4, 60.0))
    assert checks.sensor_flags(list("abcd"), [50.0] * 4, st) == []
    # a channel reaching its declared range is clipped, whatever its shape
    st = _stats(4, peak=np.array([1.0, 49.8, 1.0, 1.0]))
    assert [f.subject for f in checks.sensor_flags(list("abcd"), [50.0] * 4, st)] == ["b"]


def test_channel_monitor_sees_flat_tops_and_a_hum_line():
    fs, n = 1000.0, 20000
    t = np.arange(n) / fs
    rng = np.random.default_rng(0)
    y = np.vstack([np.sin(2 * math.pi * 2.0 * t) * (1 + 0.3 * np.sin(0.7 * t))
                   + 0.2 * np.sin(2 * math.pi * 3.1 * t),
                   np.clip(3 * np.sin(2 * math.pi * 2.0 * t), -1.5, 1.5),
                   0.01 * rng.standard_normal(n) + 0.05 * np.sin(2 * math.pi * 50.0 * t)])
    sp = np.fft.rfft(y, axis=1) * 2 / n
    mon = ChannelMonitor(3, fs / n, fs)
    mon.add(y, sp)
    mon.add(0.9 * y, 0.9 * sp)  # a second, smaller period: the free peaks do not recur
    st = mon.stats()
    assert st.flat_share[0] < CLIP and st.flat_share[1] > 0.1
    assert st.hum[2] > 100 and st.hum[0] < 30
    assert st.hum_m_s2[2] == pytest.approx(0.05, rel=0.05)


CLIP = checks.CLIP_SHARE


def test_shape_flags_find_a_flipped_and_a_mis_scaled_sensor(bridge, grid, fitted):
    fit, h, sig = fitted
    h2 = h.copy()
    h2[1] *= -1  # A2 upside down
    h2[4] *= 1.6  # B2's sensitivity typed wrong
    fit2 = identify(grid, h2, noise=sig * np.array([1, 1, 1, 1, 1.6, 1])[:, None],
                    f_lo=1.0, f_hi=10.0)
    flags = checks.shape_flags(fit2.modes, bridge, list(range(6)))
    assert {(f.kind, f.subject) for f in flags} == {("sensor-polarity", "A2"),
                                                    ("sensor-sensitivity", "B2")}
    assert [f for f in flags if f.subject == "B2"][0].value == pytest.approx(1.6, rel=0.05)
    assert checks.shape_flags(fit.modes, bridge, list(range(6))) == []


def test_a_flipped_sensor_large_in_one_confident_mode_only(bridge, grid, fitted):
    """Model-notes §43: a "medium" mode with a real shape counts, and the sign is judged
    where the model is at least 10 % of its largest (the amplitude where 30 %)."""
    fit, h, sig = fitted
    h2 = h.copy()
    h2[1] *= -1  # A2 upside down: large (1.0) in bending 1 and torsion 1 only
    fit2 = identify(grid, h2, noise=sig, f_lo=1.0, f_hi=10.0)

    def graded(conf, mpc):
        return [dataclasses.replace(m, confidence=conf, mpc=mpc) if i == 1 else m
                for i, m in enumerate(fit2.modes)]

    def subjects(modes, st=bridge):
        return {(f.kind, f.subject) for f in checks.shape_flags(modes, st, list(range(6)))}

    assert ("sensor-polarity", "A2") in subjects(fit2.modes)
    assert ("sensor-polarity", "A2") in subjects(graded("medium", 1.0))
    assert subjects(graded("medium", 0.5)) == set()  # a complex, unclear shape: not
    assert subjects(graded("low", 1.0)) == set()
    # A2 at 20 % of the model's largest in bending 2: its sign there counts
    modes = list(bridge.modes)
    modes[2] = dataclasses.replace(modes[2], shape={**modes[2].shape, "A2": 0.2, "B2": 0.2})
    st = dataclasses.replace(bridge, modes=tuple(modes))
    h3, sig3 = gen.synthetic_survey(st, grid, np.random.default_rng(3))
    h3[1] *= -1
    fit3 = identify(grid, h3, noise=sig3, f_lo=1.0, f_hi=10.0)
    low = [dataclasses.replace(m, confidence="low") if i == 1 else m
           for i, m in enumerate(fit3.modes)]
    assert ("sensor-polarity", "A2") in subjects(low, st)
    assert subjects([m for i, m in enumerate(low) if i != 2], st) == set()


def test_driving_point_polarity(bridge, grid):
    st = dataclasses.replace(bridge, driving_point_sensor="A1")
    rng = np.random.default_rng(1)
    h, sig = gen.synthetic_survey(st, grid, rng)
    fit = identify(grid, h, noise=sig, f_lo=1.0, f_hi=10.0)
    assert checks.driving_point_flags(fit.modes, st, list(range(6))) == []
    h[0] *= -1
    fit = identify(grid, h, noise=sig, f_lo=1.0, f_hi=10.0)
    (fl,) = checks.driving_point_flags(fit.modes, st, list(range(6)))
    assert fl.subject == "A1" and "all" in fl.message


def _shifted(structure, r, rel_f, rel_z=0.0):
    modes = list(structure.modes)
    m = modes[r]
    modes[r] = dataclasses.replace(m, frequency_hz=m.frequency_hz * (1 + rel_f),
                                   damping_ratio=m.damping_ratio * (1 + rel_z))
    return dataclasses.replace(structure, modes=tuple(modes))


def test_dwell_pole_recovers_the_pole_at_the_dwell_amplitude(bridge, fitted):
    fit, _, _ = fitted
    m = fit.modes[0]
    f0 = m.frequency_hz
    # the same mode 1.5 % lower and 30 % more damped at the dwell's amplitude
    moved = _shifted(bridge, 0, -0.015, 0.3)
    h = moved.accelerance(np.array([f0]))[:, 0]
    sol = checks.dwell_pole(fit, m, f0, h, np.full(6, 1e-9))
    # (the residue of a mode moves a little with its pole: 1.5 % of the shift here)
    assert sol["frequency_hz"] == pytest.approx(f0 * 0.985, rel=5e-4)
    assert sol["damping_ratio"] == pytest.approx(0.008 * 1.3, rel=0.02)
    # unchanged: the survey's pole again
    h = bridge.accelerance(np.array([f0]))[:, 0]
    sol = checks.dwell_pole(fit, m, f0, h, np.full(6, 1e-9))
    assert sol["frequency_hz"] == pytest.approx(f0, rel=2e-5)


def test_linearity_flags_only_the_mode_that_moved(bridge, fitted, grid):
    fit, _, _ = fitted
    moved = _shifted(bridge, 1, -0.02)
    dwells = []
    for i, m in enumerate(fit.modes):
        s = moved if i == 1 else bridge
        dwells.append({"frequency_hz": m.frequency_hz, "force_n": 2000.0,
                       "accelerance": s.accelerance(np.array([m.frequency_hz]))[:, 0],
                       "noise": np.full(6, 1e-8)})
    flags, info = checks.linearity_flags(fit, fit.modes, dwells, grid, np.full(grid.size,
                                                                               50.0))
    assert [f.subject for f in flags] == ["mode 2"]
    assert flags[0].value == pytest.approx(-2.0, abs=0.05)
    assert info[1]["dwell_response_rms_m_s2"] > info[1]["survey_response_rms_m_s2"]


def test_two_force_levels_flag_what_the_survey_cannot_resolve(bridge, fitted, grid):
    """The homogeneity check (model-notes §43): under an ambient load the survey's
    sigma hides a 1.8 % softening against the dwell; the two dwell levels show it."""
    fit, _, _ = fitted
    hi, lo = _shifted(bridge, 1, -0.02), _shifted(bridge, 1, -0.002)
    dwells = []
    for m in fit.modes:
        f = np.array([m.frequency_hz])
        d = {"frequency_hz": m.frequency_hz, "force_n": 2000.0,
             "accelerance": hi.accelerance(f)[:, 0], "noise": np.full(6, 1e-8)}
        d["low"] = {"frequency_hz": m.frequency_hz, "force_n": 2000.0 / 3,
                    "accelerance": lo.accelerance(f)[:, 0], "noise": np.full(6, 3e-8)}
        dwells.append(d)
    # the survey's sigma under an ambient load: 1 % of f
    modes = [dataclasses.replace(m, frequency_std_hz=0.01 * m.frequency_hz)
             for m in fit.modes]
    one = [{k: v for k, v in d.items() if k != "low"} for d in dwells]
    flags, info = checks.linearity_flags(fit, modes, one, grid, np.full(grid.size, 50.0))
    assert flags == []  # one level: not resolved
    # ... and the check says how coarse it was: 3 sigma of the survey's 1 %
    assert info[1]["frequency_resolution_pct"] == pytest.approx(3.0, rel=0.02)
    result = type("R", (), {"checks": {"linearity": info}, "flags": flags,
                            "dwells": [{"status": "ok"}] * len(modes), "modes": modes,
                            "settings": None})()
    (line,) = [t for t in report.dwell_text(result) if "coarsely" in t]
    assert "2 (±3 %)" in line and "1 (±3 %)" in line
    flags, info = checks.linearity_flags(fit, modes, dwells, grid, np.full(grid.size, 50.0))
    assert [f.subject for f in flags] == ["mode 2"]
    # the two levels resolve to the 0.5 % floor; the flagged mode is not called coarse
    assert info[0]["frequency_resolution_pct"] == pytest.approx(0.5, rel=1e-6)
    result.checks, result.flags = {"linearity": info}, flags
    assert not [t for t in report.dwell_text(result) if "coarsely" in t]
    assert "second force level" in flags[0].message
    f2 = fit.modes[1].frequency_hz
    assert info[1]["levels_df_hz"] / f2 == pytest.approx(-0.018, abs=0.001)
    assert info[1]["frequency_slope_pct_per_m_s2"] < 0
    assert abs(info[0]["levels_df_hz"]) < 1e-4 * fit.modes[0].frequency_hz
    # a drift the survey's halves showed is carried over the time between the levels:
    # the low level 300 s later and 1 % lower because of it alone is not a change
    f2 = fit.modes[1].frequency_hz
    late = _shifted(bridge, 1, -0.02 - 0.01)
    for d in dwells:
        d["time_s"] = 100.0
        d["low"]["time_s"] = 400.0
        d["low"]["accelerance"] = late.accelerance(np.array([d["frequency_hz"]]))[:, 0] \
            if d is dwells[1] else hi.accelerance(np.array([d["frequency_hz"]]))[:, 0]
    drift = {1: {"rate_hz_per_s": -0.01 * f2 / 300.0, "rate_sigma_hz_per_s": 0.0}}
    flags, info = checks.linearity_flags(fit, modes, dwells, grid, np.full(grid.size, 50.0),
                                         drift=drift)
    assert flags == []
    assert abs(info[1]["levels_df_hz"]) < 5e-4 * f2


class _Design:
    period_s = 100.0


def _periods(structures, grid, rng, noise=1e-7):
    fa = np.full((len(structures), grid.size), 100.0 + 0j)
    ya = np.array([s.accelerance(grid) * 100.0 for s in structures])
    ya = ya + noise * (rng.standard_normal(ya.shape) + 1j * rng.standard_normal(ya.shape))
    return fa, ya


def _drift_survey(before, after, grid, rng, noise_amp=1e-7):
    """Four periods, two of ``before`` then two of ``after``, as a multisine survey."""
    fa, ya = _periods([before, before, after, after], grid, rng, noise_amp)
    noise = np.full((6, grid.size), noise_amp / 100 / 2)
    ms = type("MS", (), dict(freqs=grid, h=np.mean(ya, 0) / 100, noise=noise,
                             period_force=fa, period_acc=ya, design=_Design,
                             period_t_s=np.array([50.0, 150.0, 250.0, 350.0])))()
    return ms, noise


def fit_fn(f, h, n):
    return identify(f, h, noise=n, f_lo=1.0, f_hi=10.0)


def test_drift_between_the_survey_halves_is_flagged_and_widens_sigma(bridge, grid):
    rng = np.random.default_rng(5)
    ms, noise = _drift_survey(bridge, _shifted(bridge, 0, 0.001), grid, rng)
    # (the modes of the whole survey: a step between the halves would split a lightly
    # noisy peak in two, which a continuous drift does not)
    main = fit_fn(grid, bridge.accelerance(grid), noise)
    flags, info = checks.drift_flags(ms, main.modes, fit_fn, 1200.0, list(range(6)))
    assert [f.subject for f in flags] == ["mode 1"]
    # 0.1 % between the halves (centres 200 s apart): 0.6 % over 1200 s
    assert flags[0].value == pytest.approx(0.6, rel=0.05)
    wide = checks.widen(main.modes, info)
    assert wide[0].frequency_std_hz > 10 * main.modes[0].frequency_std_hz
    # the others did not move: their own rates disagree with mode 1's, they stay
    for w, m in zip(wide[1:], main.modes[1:], strict=True):
        assert w.frequency_std_hz < 1.5 * m.frequency_std_hz
    # no drift: no flag
    fa, ya = _periods([bridge] * 4, grid, rng)
    ms.period_acc, ms.period_force = ya, fa
    assert checks.drift_flags(ms, main.modes, fit_fn, 1200.0, list(range(6)))[0] == []


def test_coherent_noise_widens_by_root_s_and_independent_noise_not():
    rng = np.random.default_rng(2)
    s, p, n = 6, 4, 200
    fb = np.linspace(1.0, 3.0, n)
    shape = rng.uniform(0.3, 1.0, s)
    common = rng.standard_normal((p, 1, n)) + 1j * rng.standard_normal((p, 1, n))
    coherent = type("S", (), dict(noise_bins_hz=fb, period_noise=common * shape[None, :, None]))
    indep = type("S", (), dict(noise_bins_hz=fb, period_noise=rng.standard_normal((p, s, n))
                               + 1j * rng.standard_normal((p, s, n))))
    assert checks.coherent_noise_factor(coherent, list(range(s)), 2.0, 0.05) == \
        pytest.approx(math.sqrt(s), rel=0.02)
    assert checks.coherent_noise_factor(indep, list(range(s)), 2.0, 0.05) == \
        pytest.approx(1.0, abs=0.15)


def test_sigma_target_averages_only_for_modes_it_helps():
    from hydromodal.ema.run import EmaSettings, _SigmaTarget

    class M:
        def __init__(self, f, sf, confidence="high"):
            self.frequency_hz, self.damping_ratio = f, 0.01
            self.frequency_std_hz, self.damping_std = sf, 1e-5
            self.confidence = confidence

    sig = {"a": 1.2e-3, "b": 1.0e-5}  # mode a: 2 sigma = 0.12 % against a 0.1 % target

    def ident(f, h, n):
        return type("F", (), {"modes": [M(2.0, sig["a"]), M(5.0, sig["b"])]})()

    ms = type("MS", (), dict(freqs=None, h=None, noise=None, periods_averaged=3,
                             rig_time_s=400.0))()
    t = _SigmaTarget(EmaSettings(), 100.0, ident)
    assert t(ms) is False  # mode a needs 3 x 1.2^2 = 4.3 periods; 4 more fit in 800 s
    ms.periods_averaged, ms.rig_time_s = 4, 500.0
    sig["a"] *= math.sqrt(3 / 4)  # it falls as 1 / sqrt(P): averaging helps
    assert t(ms) is False
    # averaging stopped helping (a drift): the need grew, the survey stops
    ms.periods_averaged, ms.rig_time_s = 5, 600.0
    sig["a"] *= 1.5
    assert t(ms) is True
    out = t.summary(ms)
    assert out["periods_averaged"] == 5
    assert [f.kind for f in t.flags] == ["sigma-target"]
    assert "did not help" in t.flags[0].message
    # a mode that needs more than the budget is averaged to the budget, and named
    t2 = _SigmaTarget(EmaSettings(), 100.0, ident)
    sig["a"] = 4e-3  # 2 sigma 0.4 %: 3 x 16 = 48 periods, 44 more against 2 left
    ms.periods_averaged, ms.rig_time_s = 3, 400.0
    assert t2(ms) is False
    ms.periods_averaged, ms.rig_time_s = 4, 500.0
    sig["a"] *= math.sqrt(3 / 4)
    assert t2(ms) is False
    ms.periods_averaged, ms.rig_time_s = 5, 600.0  # the budget is spent
    sig["a"] *= math.sqrt(4 / 5)
    assert t2(ms) is True
    t2.summary(ms)
    assert len(t2.flags) == 1 and "needs ≈4800 s" in t2.flags[0].message
    # under an ambient load an unconfirmed pole (or none at all) keeps it averaging
    # within the budget: more periods may lift it out of the noise; in a quiet world not
    sig["a"] = 1.0e-5
    low = _SigmaTarget(EmaSettings(), 100.0, lambda f, h, n: type("F", (), {"modes": [
        M(2.0, 1e-5), M(3.0, 1e-3, "low")]})())
    quiet = dict(h=np.ones((2, 10)), force_n=np.ones(10), noise_floor=np.full(2, 1e-4))
    ms = type("MS", (), dict(freqs=None, noise=None, periods_averaged=3, rig_time_s=400.0,
                             **quiet))()
    assert low(ms) is True
    ms.noise_floor = np.full(2, 0.1)  # ambient 22 % of the exciter's response
    assert low(ms) is False
    ms.rig_time_s = 550.0  # no whole period left in the 600 s
    assert low(ms) is True


def test_a_common_drift_no_mode_shows_alone_is_pooled_flagged_and_widens(bridge, grid):
    """Temperature moves every mode: 0.02 % between the halves is under 3 sigma of each
    mode alone at this noise, but the pool of the modes shows it; every mode's sigma then
    spans the drift over the fitted data's time."""
    rng = np.random.default_rng(11)
    drifted = bridge
    for r in range(len(bridge.modes)):
        drifted = _shifted(drifted, r, 0.0002)
    ms, noise = _drift_survey(bridge, drifted, grid, rng, noise_amp=1e-3)
    main = fit_fn(grid, bridge.accelerance(grid), noise)
    flags, info = checks.drift_flags(ms, main.modes, fit_fn, 3000.0, list(range(6)),
                                     fit_span_s=800.0)
    alone = [i for i, d in info.items() if i != "pooled"
             and abs(d["rate_hz_per_s"]) > 3 * d["rate_sigma_hz_per_s"]]
    assert alone == []  # no mode alone is significant ...
    assert [f.subject for f in flags] == ["all modes"]  # ... the pool is
    rate = info["pooled"]["rate_pct_per_h"]
    assert rate == pytest.approx(0.02 / 200 * 3600, rel=0.3)
    wide = checks.widen(main.modes, info)
    for w, m in zip(wide, main.modes, strict=True):
        # half the drift over the 800 s of fitted data, at least
        assert w.frequency_std_hz >= 0.99 * rate / 100 / 3600 * m.frequency_hz * 800 / 2


def _as_surveyed(modes, survey_modes):
    """The run's two steps: the comparison, and the moved modes as the survey gave them."""
    info = checks.consistency(modes, survey_modes)
    return checks.given_as_surveyed(modes, info), info


def test_refinement_that_moves_a_mode_gives_the_survey_s_estimate(fitted):
    """A joint estimate that left the survey's own (a drift or an amplitude-dependent mode
    between the survey and the stepped points) is replaced by the survey's, at the
    larger sigma of the two; modes the refinement left in place keep the joint one."""
    fit, _, _ = fitted
    moved = [dataclasses.replace(m, frequency_hz=m.frequency_hz + (
        10 * m.frequency_std_hz if i == 0 else 0.5 * m.frequency_std_hz),
        frequency_std_hz=0.5 * m.frequency_std_hz)
        for i, m in enumerate(fit.modes)]
    out, info = _as_surveyed(moved, fit.modes)
    assert out[0].frequency_hz == fit.modes[0].frequency_hz
    assert out[0].damping_ratio == fit.modes[0].damping_ratio
    assert out[0].frequency_std_hz == fit.modes[0].frequency_std_hz  # the larger
    np.testing.assert_array_equal(out[0].shape, moved[0].shape)
    assert info[0]["widened"]
    assert info[0]["df_sigmas"] == pytest.approx(10 / math.hypot(1, 0.5))
    for a, b in zip(out[1:], moved[1:], strict=True):
        assert a is b


def test_one_survey_mode_replaces_one_joint_mode_only(fitted):
    """Two poles of the joint fit near one survey mode: the nearer one is compared with
    it (and given as the survey measured it); the other is not made a copy of it."""
    fit, _, _ = fitted
    m = fit.modes[0]
    near = dataclasses.replace(m, frequency_hz=m.frequency_hz + 10 * m.frequency_std_hz,
                               frequency_std_hz=0.5 * m.frequency_std_hz)
    nearer = dataclasses.replace(near, frequency_hz=m.frequency_hz + 8 * m.frequency_std_hz)
    out, info = _as_surveyed([near, nearer], [m])
    assert out[1].frequency_hz == m.frequency_hz and info[1]["widened"]
    assert out[0] is near and 0 not in info


def test_a_tone_or_a_candidate_of_the_survey_never_stands_in_for_a_mode(fitted):
    """The survey's own fit may hold a low-graded pole or a tone right beside a mode:
    the mode is compared with the survey's *mode*, never replaced by those."""
    fit, _, _ = fitted
    m = fit.modes[0]
    joint = dataclasses.replace(m, frequency_hz=m.frequency_hz + 10 * m.frequency_std_hz)
    tone = dataclasses.replace(m, frequency_hz=joint.frequency_hz + 1e-6,
                               damping_ratio=3e-5)
    low = dataclasses.replace(m, frequency_hz=joint.frequency_hz - 1e-6, confidence="low")
    out, info = _as_surveyed([joint], [tone, low, m])
    assert info[0]["survey_frequency_hz"] == m.frequency_hz and info[0]["widened"]
    assert out[0].frequency_hz == m.frequency_hz and out[0].damping_ratio == m.damping_ratio
    assert _as_surveyed([joint], [tone, low]) == ([joint], {})


def test_a_mode_the_data_do_not_locate_is_a_candidate():
    """sigma_f above zeta f / 2 once the ambient's coherent factor is on it: demoted,
    graded low; within it: kept."""
    a = dataclasses.make_dataclass("FM", ["frequency_hz", "damping_ratio",
                                          "frequency_std_hz", "confidence",
                                          ("stable_orders", int, 10),
                                          ("damping_std", float, 1e-4)])
    near = a(2.0, 0.01, 0.004, "medium")  # zeta f / 2 = 0.01 Hz
    far = a(3.0, 0.01, 0.004, "high")  # limit 0.015 Hz
    keep, out = checks.undetermined([near, far], [3.0, 3.0])
    assert keep == [1] and [m.frequency_hz for m in out] == [2.0]
    assert out[0].confidence == "low"
    assert checks.undetermined([near, far]) == ([0, 1], [])


def test_a_dwell_that_clips_a_sensor_names_it():
    """A sine's peak holds 0.45 % of its samples within 1e-4; a clipped one holds tens of
    per cent at its range.  Only the clipped sensor, and not one flagged already."""
    rng = np.random.default_rng(4)
    t = np.arange(20000) / 5000.0
    s = np.sin(2 * math.pi * 2.0 * t)
    acc = np.array([s + 1e-4 * rng.standard_normal(t.size), np.clip(0.8 * s, -0.5, 0.5),
                    0.3 * s])
    share = checks.flat_top_share(acc)
    assert share[0] < 0.01 and share[2] < 0.01 and share[1] > 0.3
    dwells = [{}, {"flat_top_share": share.tolist(), "peak_m_s2": [1.0, 0.5, 0.3]}]
    flags = checks.dwell_clip_flags(["A", "B", "C"], dwells, set())
    assert [(f.kind, f.subject) for f in flags] == [("sensor-clipped", "B")]
    assert "mode 2" in flags[0].message and "0.5 m/s²" in flags[0].message
    assert checks.dwell_clip_flags(["A", "B", "C"], dwells, {"B"}) == []


def test_band_rms_in_groups_is_the_whole_spectrum_s():
    """The band rms of 40 channels, taken 16 at a time: a 3 Hz sine of amplitude A reads
    A / sqrt 2 inside 1-10 Hz and nothing of a 20 Hz one."""
    t = np.arange(5 * 5000) / 5000.0
    amp = np.linspace(0.1, 4.0, 40)[:, None]
    y = amp * np.sin(2 * math.pi * 3.0 * t) + 0.5 * np.sin(2 * math.pi * 20.0 * t) + 2.0
    np.testing.assert_allclose(checks.band_rms(y, 5000.0, 1.0, 10.0),
                               amp[:, 0] / math.sqrt(2), rtol=1e-9)


def test_a_survey_the_ambient_drowned_says_what_it_would_take():
    """No mode identified, lines 2x the unexcited bins per period (3 dB), 4 periods: 9 dB
    reached, 10 dB would need 5 periods = 500 s or sqrt(10 / 8) = 1.1x the force."""
    rng = np.random.default_rng(1)
    noise = rng.standard_normal((4, 2, 50)) + 1j * rng.standard_normal((4, 2, 50))
    noise *= 1.0 / np.sqrt(np.mean(np.abs(noise) ** 2, axis=(0, 2), keepdims=True))
    acc = np.sqrt(2.0) * np.exp(1j * rng.uniform(0, 6.3, (4, 2, 40)))
    ms = type("MS", (), dict(h=np.ones((2, 40)), period_acc=acc, period_noise=noise,
                             periods_averaged=4, design=_Design))()
    flags = checks.unreachable_flag(ms, [0, 1], ["S1", "S2"], 0, 600.0)
    assert len(flags) == 1 and flags[0].subject == "survey"
    assert flags[0].value == pytest.approx(500.0, rel=0.01)
    assert "9.0 dB" in flags[0].message and "1.1x the force" in flags[0].message
    # a mode identified, or lines well above the ambient: nothing to say
    assert checks.unreachable_flag(ms, [0, 1], ["S1", "S2"], 1, 600.0) == []
    ms.period_acc = 10 * acc
    assert checks.unreachable_flag(ms, [0, 1], ["S1", "S2"], 0, 600.0) == []


def test_a_pole_moved_into_a_confident_mode_s_band_is_demoted():
    """The survey's value can put a located pole within a "high" mode's half-width
    (ζf); the identification's shadow rule then applies to it too."""
    from hydromodal.analysis.modal.identify import FitMode

    high = FitMode(2.108, 0.0319, np.ones(2), np.ones(2, complex), np.ones(2), 3e-3, 1e-3,
                   np.nan, np.nan, 17, 1.0, 1e4, "high", "stabilisation", 0.0)
    moved = dataclasses.replace(high, frequency_hz=2.045, damping_ratio=0.0038,
                                frequency_std_hz=3e-3, damping_std=7e-4, stable_orders=0,
                                significance=26.0, confidence="medium", source="residual")
    kept, out = checks.undetermined([moved, high])
    assert kept == [1] and out[0].frequency_hz == 2.045 and out[0].confidence == "low"
