"""The structure's field dynamics in the compiled plant (issue 19): amplitude-dependent
modes against the equivalent-linear formula, complex modes and the fixture mass against
the state-space eigen solution, the drift of a free decay's frequency on the twin."""

import math

import numpy as np
import pytest

from hydromodal.config import RigConfig
from hydromodal.plant.compiled import (
    modal_state,
    plant_params,
    plant_state,
    plant_step,
    plant_work,
)
from hydromodal.plant.field import (
    equivalent_linear,
    field_arrays,
    injected_truth,
    modal_matrices,
    true_modes,
)
from hydromodal.plant.structure import StructureMode, load_structure

TOML = """name = "dyn"
exciter_point = "X"
{top}
[[mode]]
name = "m1"
frequency_hz = 2.0
damping_ratio = {z1}
modal_mass_kg = 1e4
shape = {{ X = 0.9, S1 = 1.0, S2 = 0.4, S3 = -0.3 }}
{mode1}
[[mode]]
name = "m2"
frequency_hz = 2.1
damping_ratio = 0.02
modal_mass_kg = 1.5e4
shape = {{ X = 0.5, S1 = -0.6, S2 = 1.0, S3 = 0.8 }}

[[mode]]
name = "m3"
frequency_hz = 6.0
damping_ratio = 0.01
modal_mass_kg = 2e4
shape = {{ X = 1.0, S1 = 0.2, S2 = -1.0, S3 = 1.0 }}

[[sensor]]
name = "S1"
[[sensor]]
name = "S2"
[[sensor]]
name = "S3"
{tail}
"""


def _st(tmp_path, top="", mode1="", tail="", z1=0.01):
    p = tmp_path / "d.toml"
    p.write_text(TOML.format(top=top, mode1=mode1, tail=tail, z1=z1))
    return load_structure(p)


def _free(st, q0, duration, dt=1e-3, nsub=2):
    """Free response of the structure alone: the compiled field plant with the exciter's
    force switched off (zero areas and load terms), from modal state ``q0`` (``(q_r,
    q_r')`` interleaved); returns the modal states the same way, ``(n, 2R)``."""
    p = plant_params(RigConfig())
    p.ah1 = p.ah2 = p.cl = p.kl = 0.0
    cpl, fld = field_arrays(st)
    modes = st.modal_array()
    r = modes.shape[0]
    z, qm = plant_state(), modal_state(r)
    qm["q"], qm["qd"] = q0[0::2], q0[1::2]
    work = plant_work(r)
    fam = np.zeros((1, r))
    n = int(round(duration / dt))
    q = np.empty((n, 2 * r))
    for j in range(n):
        q[j, 0::2], q[j, 1::2] = qm["q"], qm["qd"]
        plant_step(z, qm, p, modes, cpl, fld, fam, 0, 0.0, dt, nsub, work)
    return np.arange(n) * dt, q


def _cycles(t, x):
    """Per cycle (upward zero crossing to the next): frequency [Hz], the mean of its two
    peaks (max and -min) and the log decrement to the next cycle's peaks."""
    i = np.flatnonzero((x[:-1] < 0) & (x[1:] >= 0))
    tc = t[i] - x[i] * (t[i + 1] - t[i]) / (x[i + 1] - x[i])
    amp = np.array([0.5 * (x[a:b].max() - x[a:b].min()) for a, b in zip(i[:-1], i[1:],
                                                                          strict=True)])
    return 1 / np.diff(tc), amp


@pytest.mark.parametrize("gamma", [-2.0e4, -6.0e4])
def test_softening_mode_frequency_at_two_amplitudes(tmp_path, gamma):
    """Free decay of a softening mode alone (gamma < 0): the frequency of each cycle at
    its amplitude Q equals the harmonic-balance formula of equivalent_linear within
    0.05 % (its error is O((gamma Q^2)^2)), at a large and a small amplitude; the change
    between them within 3 % of the predicted change (a 2-7 % frequency drop)."""
    st = _st(tmp_path, mode1=f"cubic_stiffness_per_m2 = {gamma}")
    m = st.modes[0]
    q0 = np.zeros(6)
    q0[0] = 1.0 / math.sqrt(-gamma)  # gamma Q^2 = -1 ... the stiffness floor is not reached
    q0[0] *= 0.35
    t, q = _free(st, q0, 60.0)
    f, amp = _cycles(t, q[:, 0])
    checked = []
    for k in (1, len(amp) - 2):
        want, _ = equivalent_linear(m, amp[k], "sine")
        assert f[k] == pytest.approx(want, rel=5e-4)
        checked.append((f[k], want))
    (fa, wa), (fb, wb) = checked
    assert (fa - fb) / fb == pytest.approx((wa - wb) / wb, rel=0.03)
    assert (wb - wa) / wb > 0.02  # the amplitudes do move the frequency
    # the same amplitude given as the peak modal acceleration w_eq^2 Q
    weq = 2 * math.pi * wa
    assert equivalent_linear(m, weq**2 * amp[1], "sine", "acceleration")[0] == \
        pytest.approx(wa, rel=1e-9)


def test_damping_rising_with_velocity(tmp_path):
    """Velocity-dependent damping: the log decrement per cycle gives zeta_eq(V) of
    equivalent_linear (energy balance, 8 / 3 pi) within 3 % at two amplitudes 2x apart;
    the damping there differs by > 20 %."""
    st = _st(tmp_path, mode1="damping_per_m_s = 14.0")
    m = st.modes[0]
    w = 2 * math.pi * m.frequency_hz
    q0 = np.zeros(6)
    q0[0] = 0.01  # zeta_eq 2.5 % there, 1 % at rest
    t, q = _free(st, q0, 40.0)
    _, amp = _cycles(t, q[:, 0])
    zetas = []
    for k in (1, int(np.argmin(np.abs(amp - amp[1] / 2)))):
        delta = math.log(amp[k - 1] / amp[k + 1]) / 2  # per cycle, around cycle k
        zeta = delta / math.sqrt(4 * math.pi**2 + delta**2)
        _, want = equivalent_linear(m, amp[k], "sine")
        assert zeta == pytest.approx(want, rel=0.03)
        zetas.append(want)
    assert zetas[0] / zetas[1] > 1.2
    assert equivalent_linear(m, 0.0)[1] == pytest.approx(m.damping_ratio, rel=1e-12)
    assert 8 / (3 * math.pi) * 14.0 * w * amp[1] > 0.5  # a real rise


def test_random_equivalent_linear_uses_gaussian_moments(tmp_path):
    """Statistical linearisation: rms s gives w^2 (1 + 3 gamma s^2) and the damping factor
    1 + 2 sqrt(2 / pi) beta w s (E|v|^3 / E v^2 of a Gaussian), checked by sampling."""
    st = _st(tmp_path, mode1="cubic_stiffness_per_m2 = -1e4\ndamping_per_m_s = 20.0")
    m = st.modes[0]
    s = 0.002  # 3 gamma s^2 = -0.12
    rng = np.random.default_rng(0)
    x = s * rng.standard_normal(2_000_000)
    k_eq = np.mean(x * x * (1 + m.cubic_stiffness_per_m2 * x * x)) / np.mean(x * x)
    f, z = equivalent_linear(m, s, "random")
    assert (f / m.frequency_hz) ** 2 == pytest.approx(k_eq, rel=1e-4)
    w = 2 * math.pi * f
    v = w * s * rng.standard_normal(2_000_000)
    c_eq = np.mean(v * v * (1 + 20.0 * np.abs(v))) / np.mean(v * v)
    assert z * w / (m.damping_ratio * 2 * math.pi * m.frequency_hz) == pytest.approx(c_eq,
                                                                                       rel=2e-3)


COUPLED = ('[[damping_coupling]]\nmodes = ["m1", "m2"]\ndamping_ratio = 0.012\n'
           '[[damping_coupling]]\nmodes = ["m2", "m3"]\ndamping_ratio = -0.005\n')


def _eigen_fit(st, t, q, lam):
    """Least-squares fit of ``q(t)`` to ``sum_j u_j e^{lam_j t} + cc``: residual / rms and
    the fitted ``u`` ``(R, J)``."""
    e = np.exp(np.outer(t, lam))
    basis = np.hstack([e, e.conj()])
    u, *_ = np.linalg.lstsq(basis, q.astype(complex), rcond=None)
    res = np.sqrt(np.mean(np.abs(basis @ u - q) ** 2)) / np.sqrt(np.mean(q**2))
    return res, u[: lam.size].T


def test_complex_modes_and_fixture_mass_against_direct_simulation(tmp_path):
    """Damping coupling and a fixture mass: the free response simulated by the compiled
    plant is the sum of the eigen solution's modes (true_modes poles: residual < 1e-5),
    with the complex sensor shapes of true_modes (each within 1e-4); the proportional
    poles do not explain it (residual > 1e-3); the close pair's shapes are complex
    (MPC < 0.9) and the fixture lowers each frequency (single-mode estimate within 10 %)."""
    st = _st(tmp_path, top="fixture_mass_kg = 400.0", tail=COUPLED)
    tm = true_modes(st)
    q0 = np.array([0.01, 0.0, -0.004, 0.02, 0.003, 0.0])
    t, qs = _free(st, q0, 8.0, dt=5e-4)
    q = qs[:, ::2]
    res, u = _eigen_fit(st, t, q, tm.poles)
    assert res < 1e-5
    phis = st.shape_matrix()
    for j in range(u.shape[1]):
        shape = phis @ u[:, j]
        shape = shape / shape[np.argmax(np.abs(shape))]
        want = tm.shapes[:, j]
        assert np.max(np.abs(shape - want)) < 1e-4
    assert tm.mpc[0] < 0.9 and tm.mpd_deg[0] > 10 and tm.mpc[2] > 0.99
    plain = true_modes(st, fixture=False, coupling=False)
    assert np.allclose(plain.mpc, 1.0) and np.allclose(plain.mpd_deg, 0.0, atol=1e-9)
    res_plain, _ = _eigen_fit(st, t, q, plain.poles)
    assert res_plain > 1e-3
    nofix = true_modes(st, fixture=False)
    phix = np.array([m.shape["X"] for m in st.modes])
    mass = np.array([m.modal_mass_kg for m in st.modes])
    drop = 1 - tm.frequency_hz / nofix.frequency_hz
    # single-mode estimate 1 - (1 + m_f phi^2 / m)^-1/2; the other modes share the mass
    assert drop[2] == pytest.approx(1 - (1 + 400 * phix[2] ** 2 / mass[2]) ** -0.5, rel=0.1)
    assert np.all(drop > 0)
    inj = injected_truth(st)  # the fixture's own effect: without the coupling
    drop0 = 1 - true_modes(st, coupling=False).frequency_hz / plain.frequency_hz
    assert inj["fixture"]["frequency_change_percent"]["m3"] == pytest.approx(-100 * drop0[2],
                                                                              rel=1e-9)
    assert set(inj["complex"]) == {"m1", "m2", "m3"} and inj["complex"]["m1"]["mpc"] < 0.9


def test_modal_matrices_of_a_plain_structure_are_diagonal(tmp_path):
    st = _st(tmp_path)
    mm, cc, kk = modal_matrices(st)
    for a in (mm, cc, kk):
        assert np.count_nonzero(a - np.diag(np.diag(a))) == 0
    tm = true_modes(st)
    assert tm.frequency_hz == pytest.approx([m.frequency_hz for m in st.modes], rel=1e-12)
    assert tm.damping_ratio == pytest.approx([m.damping_ratio for m in st.modes], rel=1e-9)
    assert injected_truth(st) == {}


def test_sine_on_random_is_each_alone_at_its_ends_and_both_together():
    """The dwell under an ambient load (field_score): the combined describing function
    reduces to the sine's harmonic balance without the random part and to the random
    part's statistical linearisation without the sine."""
    from hydromodal.plant.field import equivalent_linear_sine_random

    m = StructureMode("soft", 2.0, 0.02, 1e4, {"X": 1.0, "S": 1.0},
                      cubic_stiffness_per_m2=-2e5, damping_per_m_s=30.0)
    q, s = 1e-3, 5e-4
    assert equivalent_linear_sine_random(m, q, 0.0) == pytest.approx(
        equivalent_linear(m, q, "sine"), rel=1e-12)
    assert equivalent_linear_sine_random(m, 0.0, s) == pytest.approx(
        equivalent_linear(m, s, "random"), rel=1e-12)
    f, _ = equivalent_linear_sine_random(m, q, s)
    w0 = 2 * math.pi * 2.0
    assert (2 * math.pi * f) ** 2 == pytest.approx(w0**2 * (1 - 2e5 * (0.75 * q * q
                                                                        + 3 * s * s)))


def _forced(m, force_n, w, duration, fade_s, dt=2e-4):
    """The twin's modal equation of ``m`` (unit shape at the force) driven by
    ``force_n sin(w t)`` faded in over ``fade_s``, integrated with a fixed-step RK4;
    returns the peak displacement over the last tenth of ``duration``."""
    w0, z = 2 * math.pi * m.frequency_hz, m.damping_ratio
    g, b, mm = m.cubic_stiffness_per_m2, m.damping_per_m_s, m.modal_mass_kg

    def rate(t, y):
        q, v = y
        f = force_n * min(t / fade_s, 1.0) * math.sin(w * t) / mm
        kf = max(1 + g * q * q, 0.25)
        return np.array([v, f - 2 * z * w0 * v * (1 + b * abs(v)) - w0 * w0 * kf * q])

    y, t, n = np.zeros(2), 0.0, int(duration / dt)
    peak = 0.0
    for j in range(n):
        k1 = rate(t, y)
        k2 = rate(t + dt / 2, y + dt / 2 * k1)
        k3 = rate(t + dt / 2, y + dt / 2 * k2)
        k4 = rate(t + dt, y + dt * k3)
        y = y + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        t += dt
        if j > 0.9 * n:
            peak = max(peak, abs(y[0]))
    return peak


@pytest.mark.parametrize(("detune", "force"), [(0.0, 400.0), (-0.02, 400.0), (0.03, 1500.0)])
def test_forced_sine_amplitude_against_the_modal_equation(detune, force):
    """Harmonic balance of a driven softening, velocity-damped mode
    (plant.field.forced_sine_amplitude) against the time integration of the twin's
    modal equation: the steady peak within 2 % (the describing function's error is
    O((gamma Q^2)^2) and the third harmonic's), at resonance, below it and above it
    where the softened mode is far from the drive (1-6 % softening)."""
    from hydromodal.plant.field import forced_sine_amplitude

    m = StructureMode("m", 2.0, 0.02, 1e4, {"X": 1.0}, cubic_stiffness_per_m2=-4e3,
                      damping_per_m_s=2.0)
    w = 2 * math.pi * m.frequency_hz * (1 + detune)
    q = forced_sine_amplitude(m, force, w)
    got = _forced(m, force, w, duration=60.0, fade_s=5.0, dt=1e-3)
    assert got == pytest.approx(q, rel=0.02)
    f_eq, _ = equivalent_linear(m, q, "sine")
    assert f_eq < m.frequency_hz * 0.995  # the drive does soften the mode


def test_forced_sine_amplitude_takes_the_branch_reached_from_rest():
    """Below the resonance of a softening mode, driven hard enough, harmonic balance has
    three amplitudes (the Duffing fold: here about 1.1, 2.4 and 3.3 mm); a sine faded
    in from rest stays on the smallest, which is returned (the RK4 integration of the
    twin's equation agrees within 3 %)."""
    from hydromodal.plant.field import equivalent_linear_sine_random, forced_sine_amplitude

    m = StructureMode("m", 2.0, 0.01, 1e4, {"X": 1.0}, cubic_stiffness_per_m2=-2e4)
    w = 2 * math.pi * m.frequency_hz * 0.93
    q = forced_sine_amplitude(m, 200.0, w)

    def excess(x):
        fe, ze = equivalent_linear_sine_random(m, x, 0.0)
        we = 2 * math.pi * fe
        return x * abs(complex(we * we - w * w, 2 * ze * we * w)) - 200.0 / 1e4

    grid = np.geomspace(1e-5, 1e-2, 4000)
    roots = grid[np.flatnonzero(np.diff(np.sign([excess(x) for x in grid])))]
    assert len(roots) == 3 and q == pytest.approx(roots[0], rel=2e-3)
    got = _forced(m, 200.0, w, duration=80.0, fade_s=10.0, dt=1e-3)
    assert got == pytest.approx(q, rel=0.03)
    assert got < 0.5 * roots[-1]
