"""The structure twin in field conditions (issue 19): sensor faults in the recorded
channels, unmeasured ambient forces at rest, the block and per-sample paths agreeing."""

import math

import numpy as np
import pytest
from numpy.lib.recfunctions import structured_to_unstructured as flat

from hydromodal.config import RigConfig
from hydromodal.control.params import Signal, controller_params, controller_state
from hydromodal.control.tick import tick
from hydromodal.plant.field import ambient_response_psd
from hydromodal.plant.structure import load_structure
from hydromodal.rig.base import N_RECORD
from hydromodal.rig.simulate import with_gains
from hydromodal.rig.simulated import SimulatedRig

TOML = """name = "field"
exciter_point = "X"
unmeasured_points = ["W"]
{top}
[[mode]]
name = "m1"
frequency_hz = {f1}
damping_ratio = {z}
modal_mass_kg = 2e5
shape = {{ X = 0.8, S1 = 1.0, S2 = 0.5, W = 0.7 }}
{mode1}
[[mode]]
name = "m2"
frequency_hz = {f2}
damping_ratio = {z}
modal_mass_kg = 2e5
shape = {{ X = 0.6, S1 = -0.5, S2 = 1.0, W = -0.6 }}

[[sensor]]
name = "S1"
noise_density_m_s2_rthz = {nd}
{s1}
[[sensor]]
name = "S2"
noise_density_m_s2_rthz = {nd}
{tail}
"""


def _st(tmp_path, top="", mode1="", s1="", tail="", nd="0.0", name="s.toml", z=0.05,
        f1=3.0, f2=7.0):
    p = tmp_path / name
    p.write_text(TOML.format(top=top, mode1=mode1, s1=s1, tail=tail, nd=nd, z=z, f1=f1,
                             f2=f2))
    return load_structure(p)


CFG = with_gains(RigConfig(), kp=1.0, td=0.0)


SINE = Signal("sine", 0.002, 3.0)


def _block(st, sig=SINE, n=10000, runtime=False, cfg=CFG):
    rig = SimulatedRig(cfg, manifold_open=not runtime, structure=st)
    out = rig.run_block(controller_state(), controller_params(cfg, None if runtime else sig,
                                                             runtime=runtime), n)
    return rig, out


def _frf(out, row, f, rate):
    """Sine-correlation FRF (sensor / load cell) at ``f`` over whole cycles of the
    second half."""
    n = out.shape[1]
    k = slice(n // 2, n // 2 + int(round(int(n / 2 * f / rate) * rate / f)))
    t = np.arange(n)[k] / rate
    e = np.exp(-2j * math.pi * f * t)
    return np.sum(out[row, k] * e) / np.sum(out[N_RECORD, k] * e)


def test_flipped_gain_clip_dead_in_the_recorded_channels(tmp_path):
    """The faults change what is recorded, not the structure: a flipped sensor's FRF is
    the clean one's negative, a sensitivity typed x1.5 gives 1.5x the FRF, a clipped
    channel never exceeds its clip, a dead one records only its noise."""
    # a neutral fault key puts the clean twin on the field path as well
    clean = _st(tmp_path, s1="gain_factor = 1.0", name="a.toml")
    rig, a = _block(clean)
    assert rig.field_on
    r1, r2 = N_RECORD + 1, N_RECORD + 2
    _, plain = _block(_st(tmp_path, name="p.toml"))  # the plain coupled loop
    assert np.allclose(a, plain, rtol=1e-9, atol=1e-12 * np.max(np.abs(plain)))
    flip = _st(tmp_path, s1="flipped = true", tail="gain_factor = 1.5", name="b.toml")
    _, b = _block(flip)
    assert np.array_equal(b[:r1], a[:r1])  # exciter, force: the same run
    assert np.array_equal(b[r1], -a[r1])
    assert np.allclose(b[r2], 1.5 * a[r2], rtol=1e-15, atol=0)
    h_a, h_b = _frf(a, r1, 3.0, CFG.controller.rate_hz), _frf(b, r1, 3.0, CFG.controller.rate_hz)
    assert abs(h_a) > 1e-5 and h_b == pytest.approx(-h_a, rel=1e-12)
    peak = float(np.max(np.abs(a[r1])))
    clip = _st(tmp_path, s1=f"clip_m_s2 = {0.5 * peak}", tail='dead = "zero"', name="c.toml")
    _, c = _block(clip)
    assert np.max(np.abs(c[r1])) == 0.5 * peak and np.mean(np.abs(c[r1]) == 0.5 * peak) > 0.1
    assert not np.any(c[r2])
    dead = _st(tmp_path, s1='dead = "noise"', nd="1e-4", name="d.toml")
    rig, d = _block(dead)
    # the block's noise draws, as the twin makes them (its seed, one (S, n) draw)
    draws = np.random.default_rng(CFG.simulated_rig.seed).standard_normal((2, d.shape[1]))
    assert np.array_equal(d[r1], rig.noise[0] * draws[0])  # its noise only
    assert np.std(d[r1]) == pytest.approx(rig.noise[0], rel=0.03)
    assert np.allclose(d[r2], a[r2] + rig.noise[1] * draws[1], rtol=0, atol=1e-15)


def test_hum_in_the_recorded_channel(tmp_path):
    st = _st(tmp_path, s1="hum_m_s2 = 0.003\nhum_hz = 50\nhum_harmonics = [1.0, 0.0, 0.4]")
    _, out = _block(st, Signal("hold"), n=5000)
    x = out[N_RECORD + 1]
    spec = np.abs(np.fft.rfft(x)) * 2 / x.size
    freq = np.fft.rfftfreq(x.size, 1 / CFG.controller.rate_hz)
    assert spec[np.argmin(np.abs(freq - 50))] == pytest.approx(0.003, rel=1e-3)
    assert spec[np.argmin(np.abs(freq - 150))] == pytest.approx(0.0012, rel=1e-3)
    assert np.max(np.abs(out[N_RECORD + 2])) < 1e-6  # the other channel has none


AMBIENT = ('[[ambient]]\npoint = "W"\nspectrum = "pink"\nrms_n = 300.0\nband_hz = [0.5, 40]\n'
           '[[ambient]]\npoint = "S2"\nspectrum = "traffic"\nrms_n = 150.0\n')


def test_ambient_response_at_rest_matches_the_modal_prediction(tmp_path):
    """Exciter at rest (power-on: valve and manifold off), 200 s: the sensors' Welch
    PSD over each mode's band (f_r +- 30 %) matches the modal model's (the exciter's
    locked moving mass lumped at the mount) within 20 %, their mean within 12 %, and the
    response is stationary from t = 0 (first vs last 20 s within 25 % rms).

    Tolerance: a mode of damping zeta at f has a correlation time 1 / (2 pi zeta f), so
    200 s hold 2 pi zeta f * 100 independent envelope samples — 250 at 4 Hz, 10 %: the
    band power's 1-sigma error is 6 %, 20 % is 3 sigma (seeds 1-3 gave 0.86-1.12 at 3 Hz,
    5 % damping, 10 % sigma: hence the more damped modes here)."""
    from scipy.signal import welch

    from hydromodal.rig.base import RECORD_FIELDS

    st = _st(tmp_path, tail=AMBIENT, z=0.1, f1=4.0, f2=9.0)
    rate = CFG.controller.rate_hz
    rig, out = _block(st, n=int(200 * rate), runtime=True)
    assert np.max(np.abs(out[RECORD_FIELDS.index("position")])) < 1e-4  # the piston stayed
    moving = CFG.load.mass_kg + CFG.actuator.piston_mass_kg
    f, p = welch(out[N_RECORD + 1:], fs=rate, nperseg=int(8 * rate))
    pred = ambient_response_psd(st, f, rate, fixture_kg=moving)
    ratios = []
    for fr in (4.0, 9.0):
        band = (f > 0.7 * fr) & (f < 1.3 * fr)
        ratio = np.trapezoid(p[:, band], f[band]) / np.trapezoid(pred[:, band], f[band])
        assert ratio == pytest.approx(1.0, abs=0.2), (fr, ratio)
        ratios.extend(ratio)
    assert np.mean(ratios) == pytest.approx(1.0, abs=0.12)
    acc = out[N_RECORD + 1]
    n20 = int(20 * rate)
    assert np.std(acc[:n20]) == pytest.approx(np.std(acc[-n20:]), rel=0.25)


def test_ambient_is_deterministic_for_the_twin_seed(tmp_path):
    st = _st(tmp_path, tail=AMBIENT)
    _, a = _block(st, n=3000, runtime=True)
    _, b = _block(st, n=3000, runtime=True)
    assert np.array_equal(a[N_RECORD + 1:], b[N_RECORD + 1:]) and np.std(a[N_RECORD + 1]) > 0
    cfg = RigConfig()
    cfg.simulated_rig.seed = 7
    _, c = _block(st, n=3000, runtime=True, cfg=cfg)
    assert not np.allclose(a[N_RECORD + 1], c[N_RECORD + 1])


def _per_sample(rig, cs, cp, n):
    rows = []
    for _ in range(n):
        m = rig.read()
        u = tick(cs, cp, m.lvdt_v, m.supply_pa, m.cycle_s, m.estop_pressed, None,
                 m.valve_current_a)
        rig.write(u, bool(cs.manifold))
        rows.append((m.time_s, *m.extra))
    return np.array(rows).T


ALL_ON = dict(top="fixture_mass_kg = 300.0",
              mode1="cubic_stiffness_per_m2 = -3e4\ndamping_per_m_s = 40.0",
              s1="flipped = true\nhum_m_s2 = 0.001\nclip_m_s2 = 0.02\n"
                 "rattle_threshold_m_s2 = 0.01\nrattle_spike_m_s2 = 0.05",
              tail=AMBIENT + '[[damping_coupling]]\nmodes = ["m1", "m2"]\n'
                   'damping_ratio = 0.02\n[drift]\nfrequency_percent_per_hour = -20\n'
                   'frequency_walk_percent_rthour = 2.0\n')


@pytest.mark.parametrize("field", [False, True])
def test_block_and_per_sample_paths_agree(tmp_path, field):
    """The same ticks through run_block and through read/tick/write record the same load
    cell and accelerations (noise off; every field condition on, drift updates across
    the 1 s grid included)."""
    st = _st(tmp_path, **(ALL_ON if field else {}))
    sig = Signal("sine", 0.002, 3.0)
    n = int(1.3 * CFG.controller.rate_hz)
    ra = SimulatedRig(CFG, manifold_open=True, structure=st)
    a = ra.run_block(controller_state(), controller_params(CFG, sig), n)
    rb = SimulatedRig(CFG, manifold_open=True, structure=st)
    b = _per_sample(rb, controller_state(), controller_params(CFG, sig), n)
    assert np.array_equal(a[0], b[0])
    scale = np.max(np.abs(a[N_RECORD:]), axis=1, keepdims=True)
    assert np.max(np.abs(a[N_RECORD:] - b[1:]) / scale) < 1e-9
    for x, y in ((ra.z.array, rb.z.array), (ra.qm, rb.qm)):
        assert np.allclose(flat(x), flat(y), rtol=1e-9, atol=1e-15)


def test_default_twin_has_no_field_path():
    st = load_structure(None)
    rig = SimulatedRig(RigConfig(), structure=st)
    assert not rig.field_on


def _decay(rig, n, q0):
    rig.qm[0]["q"] = q0
    out = rig.run_block(controller_state(), controller_params(CFG, runtime=True), n)
    return out[N_RECORD + 1]


def _damped_sine_fit(t, y, f0, z0):
    from scipy.optimize import curve_fit

    def model(t, a, f, z, ph):
        w = 2 * math.pi * f
        return a * np.exp(-z * w * t) * np.cos(w * math.sqrt(1 - z * z) * t + ph)

    a0 = float(np.max(np.abs(y)))
    p, _ = curve_fit(model, t, y, p0=[a0, f0, z0, 0.0], maxfev=20000)
    if p[0] < 0:
        p[0], p[3] = -p[0], p[3] + math.pi
    return p[1], p[2]


def test_drift_of_the_free_decay_frequency(tmp_path):
    """A linear drift of -2 %/h in frequency and +20 %/h in damping: the free decay of
    mode 1 (exciter at rest) measured at t = 0 and at t = 30 min gives the drift's
    factors, frequency within 0.02 % and damping within 2 %, as injected_truth states."""
    from hydromodal.plant.field import injected_truth

    st = _st(tmp_path, tail="[drift]\nfrequency_percent_per_hour = -2.0\n"
                            "damping_percent_per_hour = 20.0\n", z=0.02)
    rate = CFG.controller.rate_hz
    n = int(15 * rate)
    t = np.arange(n) / rate
    fits = []
    for start in (0.0, 1800.0):
        rig = SimulatedRig(CFG, structure=st)
        rig.rs.t = start
        y = _decay(rig, n, 0.01)
        fits.append(_damped_sine_fit(t, y, 3.0, 0.02))
    (f0, z0), (f1, z1) = fits
    assert f0 == pytest.approx(3.0, rel=0.01)
    assert f1 / f0 == pytest.approx(1 - 0.01, rel=2e-4)
    assert z1 / z0 == pytest.approx(1.10, rel=0.02)
    inj = injected_truth(st, duration_s=1800.0)["drift"]
    assert inj["frequency_change_percent"] == pytest.approx(-1.0, rel=1e-9)
    assert inj["damping_change_percent"] == pytest.approx(10.0, rel=1e-9)


def test_random_walk_drift_is_seeded_and_scaled():
    from hydromodal.plant.field import Drift

    d = Drift(frequency_walk_percent_rthour=1.0, damping_walk_percent_rthour=10.0)
    ends = np.array([d.factors(3600.0, s) for s in range(400)])
    assert np.std(ends[:, 0] - 1) == pytest.approx(0.01, rel=0.15)  # 1 % rms after 1 h
    assert np.std(ends[:, 1] - 1) == pytest.approx(0.10, rel=0.15)
    assert d.factors(1234.5, 3) == d.factors(1234.5, 3) and d.factors(0.0, 3) == (1.0, 1.0)
