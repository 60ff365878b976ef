"""Multi-input FRF estimation per spectral line (H1 for MIMO) with its quality figures.

With ``N`` inputs (the exciters' forces) and ``S`` outputs (accelerations) measured over
``B`` blocks -- periods of uncorrelated multisine realisations, or orthogonal phase
blocks (:mod:`hydromodal.ema.mimo_multisine`) -- the spectral matrices at one line are
the block sums

    ``G_xx = sum_b x_b x_b^H``  (N, N),   ``G_yx = sum_b y_b x_b^H``  (S, N),
    ``G_yy = sum_b |y_b|^2``  (S,)

and the MIMO H1 estimate is ``H = G_yx G_xx^-1`` (Bendat & Piersol, *Random Data*, 4th
ed., ch. 7, the multiple-input model with output noise; Pintelon & Schoukens, *System
Identification*, 2nd ed., ch. 2 for periodic excitation).  It needs ``B >= N`` blocks
with linearly independent force vectors at every line; ``cond(G_xx)`` (2-norm) is
reported per line: near 1 for orthogonal blocks, large where the inputs are (nearly)
coherent and ``H`` is not determined.

* **Multiple coherence** of output ``o``: ``gamma^2_o = (H G_xx H^H)_oo / G_yy,o``, the
  share of its power that the inputs explain linearly (Bendat & Piersol ch. 7).
* **Partial coherence** of output ``o`` with input ``i`` (the other inputs' linear
  effects removed from both): from the inverse ``C = G^-1`` of the ``(N + 1)`` spectral
  matrix of ``[x; y_o]``, ``gamma^2_{io.rest} = |C_io|^2 / (C_ii C_oo)``.
* **Variance of H** from the blocks: with output noise of variance ``sigma^2_o`` per
  block, ``E|dH_oi|^2 = sigma^2_o (G_xx^-1)_ii`` (least squares with the forces as
  regressors); ``sigma^2_o`` is the residual ``sum_b |y_ob - H_o x_b|^2 / (B - N)``
  (unbiased).  Exact, not an approximation, when the force is noise-free; with ``B = N``
  it is not available (no residual degree of freedom) and ``nan`` is returned.

Noise convention as :mod:`hydromodal.analysis.modal.lsfd`: ``sigma`` is the std of the
complex value, ``E|n|^2 = sigma^2``.  Arrays are ``(S, N, F)`` for FRF matrices:
output, input, line.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from hydromodal.errors import InputError


@dataclass
class MimoFrf:
    """The MIMO H1 estimate and its quality figures on a line grid."""

    freqs_hz: np.ndarray  #: (F,) lines [Hz]
    h: np.ndarray  #: (S, N, F) complex, output / input (e.g. accelerance [m/s^2/N])
    sigma: np.ndarray  #: (S, N, F) std of ``h`` from the block residual (nan if B = N)
    condition: np.ndarray  #: (F,) 2-norm condition number of G_xx
    multiple_coherence: np.ndarray  #: (S, F) (nan if B = N: it would be 1 whatever the noise)
    partial_coherence: np.ndarray  #: (S, N, F) (nan if B = N)
    blocks: int  #: B, the blocks averaged

    @property
    def n_outputs(self) -> int:
        return self.h.shape[0]

    @property
    def n_inputs(self) -> int:
        return self.h.shape[1]

    def column(self, i: int) -> tuple[np.ndarray, np.ndarray]:
        """``(h, sigma)`` of reference ``i``, each ``(S, F)``: a SIMO data set."""
        return self.h[:, i, :], self.sigma[:, i, :]


def h1_mimo(x: np.ndarray, y: np.ndarray, freqs_hz: np.ndarray | None = None) -> MimoFrf:
    """MIMO H1, condition, multiple and partial coherence and ``sigma`` per line.

    Parameters
    ----------
    x : (B, N, F) complex input (force) spectra of the blocks [N].
    y : (B, S, F) complex output (acceleration) spectra of the same blocks [m/s^2].
    freqs_hz : (F,) the lines [Hz] (default: ``0 .. F - 1``).

    Returns
    -------
    MimoFrf

    Raises
    ------
    InputError
        Shapes that do not match, fewer blocks than inputs.
    """
    x = np.asarray(x, complex)
    y = np.asarray(y, complex)
    if x.ndim != 3 or y.ndim != 3 or x.shape[0] != y.shape[0] or x.shape[2] != y.shape[2]:
        raise InputError(f"h1_mimo: x {x.shape} must be (B, N, F) and y {y.shape} (B, S, F) "
                         "with the same B and F")
    b, n, nf = x.shape
    if b < n:
        raise InputError(f"h1_mimo: {b} blocks for {n} inputs: at least one block per "
                         "input is needed")
    f = np.arange(nf, dtype=float) if freqs_hz is None else np.asarray(freqs_hz, float)
    xt = np.moveaxis(x, 2, 0)  # (F, B, N)
    yt = np.moveaxis(y, 2, 0)  # (F, B, S)
    gxx = np.einsum("fbi,fbj->fij", xt, xt.conj())  # (F, N, N)
    gyx = np.einsum("fbo,fbj->foj", yt, xt.conj())  # (F, S, N)
    gyy = np.einsum("fbo,fbo->fo", yt, yt.conj()).real  # (F, S)
    sv = np.linalg.svd(gxx, compute_uv=False)
    cond = sv[:, 0] / np.maximum(sv[:, -1], 1e-300 * sv[:, 0] + 1e-300)
    gxx_inv = np.linalg.pinv(gxx, hermitian=True)
    h = gyx @ gxx_inv  # (F, S, N)
    # multiple coherence: (H G_xx H^H)_oo / G_yy
    explained = np.einsum("foi,fij,foj->fo", h, gxx, h.conj()).real
    mcoh = explained / np.maximum(gyy, 1e-300)
    # residual noise per output and the variance of H
    res = yt - np.einsum("foi,fbi->fbo", h, xt)
    dof = b - n
    with np.errstate(invalid="ignore", divide="ignore"):
        s2 = np.sum(np.abs(res) ** 2, axis=1) / dof if dof > 0 else np.full(gyy.shape, np.nan)
    var = s2[:, :, None] * np.real(np.diagonal(gxx_inv, axis1=1, axis2=2))[:, None, :]
    pcoh = _partial_coherence(gxx, gyx, gyy)
    if dof <= 0:  # as many blocks as inputs: H fits every block exactly, and the
        # coherences (1 whatever the noise) say nothing, as the variance does not
        mcoh = np.full(mcoh.shape, np.nan)
        pcoh = np.full(pcoh.shape, np.nan)
    return MimoFrf(f, np.moveaxis(h, 0, 2), np.moveaxis(np.sqrt(var), 0, 2), cond,
                   mcoh.T, np.moveaxis(pcoh, 0, 2), b)


def _partial_coherence(gxx: np.ndarray, gyx: np.ndarray, gyy: np.ndarray) -> np.ndarray:
    """``(F, S, N)`` partial coherence of each output with each input given the others.

    From the inverse of the ``(N + 1)`` spectral matrix of ``[x; y_o]`` per line and
    output: ``|C_io|^2 / (C_ii C_oo)`` (Bendat & Piersol ch. 7, conditioned spectra).
    With one input it is the ordinary coherence.
    """
    nf, s, n = gyx.shape
    g = np.zeros((nf, s, n + 1, n + 1), complex)
    g[:, :, :n, :n] = gxx[:, None]
    g[:, :, :n, n] = gyx.conj()  # G_xy = G_yx^H
    g[:, :, n, :n] = gyx
    g[:, :, n, n] = gyy
    c = np.linalg.pinv(g, hermitian=True)
    cii = np.real(np.diagonal(c, axis1=2, axis2=3))[..., :n]  # (F, S, N)
    coo = np.real(c[..., n, n])  # (F, S)
    num = np.abs(c[..., :n, n]) ** 2
    with np.errstate(invalid="ignore", divide="ignore"):
        out = num / (cii * coo[..., None])
    return np.clip(np.nan_to_num(out, nan=0.0), 0.0, 1.0)


def mimo_response(h: np.ndarray, x: np.ndarray) -> np.ndarray:
    """``(B, S, F)`` output spectra ``y_b = H x_b`` of ``(B, N, F)`` inputs through an
    ``(S, N, F)`` FRF matrix (noise-free synthesis of the blocks)."""
    return np.einsum("sif,bif->bsf", np.asarray(h, complex), np.asarray(x, complex))
