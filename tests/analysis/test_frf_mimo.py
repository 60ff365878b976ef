"""MIMO H1 (analysis/frf_mimo.py) on known FRF matrices, with the multi-input designs of
ema/mimo_multisine.py: exact without noise, within its own sigma with noise."""

import math

import numpy as np
import pytest

from hydromodal.analysis.frf_mimo import h1_mimo, mimo_response
from hydromodal.config import load_config
from hydromodal.ema.generator import mimo_accelerance
from hydromodal.ema.mimo_multisine import design_mimo_multisine, hadamard_signs
from hydromodal.errors import InputError
from tests.analysis.modal.helpers import footbridge_two


def _forces(design, cfg):
    m = cfg.load.mass_kg + cfg.actuator.piston_mass_kg
    w = 2 * math.pi * design.lines_hz
    return m * w**2 * design.spectra()  # (B, N, F), force of the moving mass [N]


@pytest.mark.parametrize("kind", ["hadamard", "random"])
def test_h1_recovers_a_known_matrix_exactly(kind):
    cfg = load_config("450kg")
    d = design_mimo_multisine(cfg, 1.0, 10.0, 0.05, 2, kind=kind, seed=3)
    st = footbridge_two()
    h = mimo_accelerance(st, ["X", "XB"], d.lines_hz)
    x = _forces(d, cfg)
    est = h1_mimo(x, mimo_response(h, x), d.lines_hz)
    assert est.h.shape == (6, 2, d.lines_hz.size)
    np.testing.assert_allclose(est.h, h, rtol=1e-9, atol=1e-12 * np.abs(h).max())
    if est.blocks > 2:  # noise-free: every response explained
        np.testing.assert_allclose(est.multiple_coherence, 1.0, atol=1e-9)
    else:  # as many blocks as inputs: the coherences cannot be estimated
        assert np.all(np.isnan(est.multiple_coherence))
        assert np.all(np.isnan(est.partial_coherence))
    if kind == "hadamard":  # orthogonal blocks, equal amplitudes: G_xx = K diag(|x|^2)
        np.testing.assert_allclose(est.condition, 1.0, atol=1e-9)
    else:
        assert np.all(est.condition >= 1.0) and np.median(est.condition) < 10


def test_hadamard_columns_orthogonal():
    for n in (1, 2, 3, 4):
        w = hadamard_signs(n)
        assert w.shape[0] >= n and w.shape[0] & (w.shape[0] - 1) == 0
        np.testing.assert_allclose(w.T @ w, w.shape[0] * np.eye(n))


def test_waveforms_within_limits_and_match_spectra():
    from hydromodal.ema.survey import rig_limits

    cfg = load_config("450kg")
    for kind in ("hadamard", "random"):
        d = design_mimo_multisine(cfg, 1.0, 10.0, 0.1, 3, kind=kind, margin=0.7)
        px, pv, pa = d.peaks()
        lim = rig_limits(cfg)
        worst = max(px.max() / lim[0], pv.max() / lim[1], pa.max() / lim[2])
        assert worst == pytest.approx(0.7, rel=1e-9)
        wf = d.waveforms()
        spec = np.fft.rfft(wf, axis=-1)[..., d.bins] * 2 / d.samples
        np.testing.assert_allclose(spec, d.spectra(), atol=1e-12 * np.abs(spec).max())


def test_h1_within_its_sigma_with_noise():
    """Output noise of known std: the normalised error |H - H_true| / sigma has a mean
    square of 1 (chi^2 with 2 (B - N) degrees of freedom per line: 0.9-1.1 over 4000
    values), and the residual-based sigma matches the true one."""
    rng = np.random.default_rng(5)
    s, n, nf, b = 4, 2, 500, 8
    h = rng.standard_normal((s, n, nf)) + 1j * rng.standard_normal((s, n, nf))
    x = rng.standard_normal((b, n, nf)) + 1j * rng.standard_normal((b, n, nf))
    sig_y = 0.3
    noise = sig_y * (rng.standard_normal((b, s, nf)) + 1j * rng.standard_normal((b, s, nf)))
    est = h1_mimo(x, mimo_response(h, x) + noise / math.sqrt(2))
    # the true sigma: sig_y sqrt((G_xx^-1)_ii)
    gxx = np.einsum("bif,bjf->fij", x, x.conj())
    true_sig = sig_y * np.sqrt(np.real(np.diagonal(np.linalg.inv(gxx), axis1=1, axis2=2))).T
    z2 = np.abs(est.h - h) ** 2 / true_sig[None] ** 2
    assert 0.9 < z2.mean() < 1.1
    ratio = np.mean(est.sigma**2) / np.mean(np.broadcast_to(true_sig, est.sigma.shape) ** 2)
    assert 0.9 < ratio < 1.1
    assert np.all(est.multiple_coherence < 1) and np.all(est.partial_coherence <= 1)


def test_partial_coherence_finds_the_input_that_matters():
    """Output 0 depends on input 0 only, output 1 on input 1 only: partial coherence near 1
    where a path exists, near 0 where it does not (noise 10 % of the response)."""
    rng = np.random.default_rng(1)
    b, nf = 16, 50
    x = rng.standard_normal((b, 2, nf)) + 1j * rng.standard_normal((b, 2, nf))
    h = np.zeros((2, 2, nf), complex)
    h[0, 0], h[1, 1] = 1.0, 2.0 + 1j
    y = mimo_response(h, x) + 0.1 * (rng.standard_normal((b, 2, nf))
                                     + 1j * rng.standard_normal((b, 2, nf)))
    pc = h1_mimo(x, y).partial_coherence
    assert pc[0, 0].min() > 0.95 and pc[1, 1].min() > 0.95
    assert pc[0, 1].max() < 0.5 and pc[1, 0].max() < 0.5


def test_refusals():
    with pytest.raises(InputError, match="at least one block per input"):
        h1_mimo(np.ones((1, 2, 3)), np.ones((1, 4, 3)))
    with pytest.raises(InputError, match=r"\(B, N, F\)"):
        h1_mimo(np.ones((2, 3)), np.ones((2, 4, 3)))
    with pytest.raises(InputError, match="kind"):
        design_mimo_multisine(load_config("450kg"), 1, 10, 0.1, 2, kind="chirp")


def test_survey_to_identification_footbridge_two_exciters():
    """End to end without the rig: Hadamard blocks over 3 periods each for 2 exciters on
    the footbridge (forces of the 450 kg preset's moving mass, sensor noise of one period
    per block), MIMO H1 with its own sigma, then the poly-reference identification: the
    four modes within 0.5 % in f, 10 % in zeta, MAC >= 0.95, nothing spurious."""
    from hydromodal.analysis.modal import mac
    from hydromodal.analysis.modal.polyref import identify_polyref

    cfg = load_config("450kg")
    d = design_mimo_multisine(cfg, 1.0, 10.0, 0.01, 2, kind="hadamard")
    st = footbridge_two()
    f = d.lines_hz
    h = mimo_accelerance(st, ["X", "XB"], f)
    x1 = _forces(d, cfg)  # (K, N, F)
    periods = 3
    x = np.concatenate([x1] * periods)
    rng = np.random.default_rng(11)
    nd = np.array([s.noise_density for s in st.sensors])
    sig_y = nd[None, :, None] * math.sqrt(2 / d.period_s)
    noise = sig_y * (rng.standard_normal((x.shape[0], 6, f.size))
                     + 1j * rng.standard_normal((x.shape[0], 6, f.size))) / math.sqrt(2)
    est = h1_mimo(x, mimo_response(h, x) + noise, f)
    assert est.blocks == 6 and np.all(np.isfinite(est.sigma))
    fit = identify_polyref(f, est.h, est.sigma)
    sh = st.shape_matrix()
    assert len(fit.modes) == 4
    for r, (m, t) in enumerate(zip(fit.modes, st.modes, strict=True)):
        assert abs(m.frequency_hz / t.frequency_hz - 1) <= 0.005
        assert abs(m.damping_ratio / t.damping_ratio - 1) <= 0.10
        assert mac(m.shape, sh[:, r]) >= 0.95
