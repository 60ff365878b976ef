"""Multi-input multisine excitation: several exciters, uncorrelated or orthogonal.

To estimate the whole ``S x N`` FRF matrix per line (:func:`hydromodal.analysis.frf_mimo.
h1_mimo`) the ``N`` exciters' forces must be linearly independent at every line over
the blocks measured.  Two designs, both on the odd-bin line grid and under the envelope
shape of the one-input survey (:func:`hydromodal.ema.multisine.design_multisine`, which
gives the lines and the per-line amplitudes):

* ``"random"`` -- ``R`` realisations, each exciter with its own independent uniform
  random phases per line (Pintelon & Schoukens, *System Identification*, 2nd ed.,
  ch. 2-3: random-phase multisines); each realisation is played over several periods
  (the first ones discarded as transient, as for one input), the steady periods give one
  block each.  ``G_xx`` is well conditioned on average, not at every line: with ``R``
  realisations its condition number at a line is random (reported per line); ``R >= 2N``
  keeps it small.
* ``"hadamard"`` -- orthogonal phase blocks: the base multisine of exciter ``i``
  (Schroeder phases, shifted per exciter so that the waveforms differ) is played with
  the sign ``W_bi`` of a Hadamard matrix in block ``b`` (``K`` blocks, ``K`` the
  smallest Hadamard order ``>= N``, :func:`scipy.linalg.hadamard`).  Then
  ``G_xx = sum_b x_b x_b^H = K diag(|x_i|^2)`` exactly at every line (the columns of
  ``W`` are orthogonal): condition number 1 for equal amplitudes, so every line gets
  the least variance of ``H`` for the force spent (the orthogonal multi-input
  multisines of Pintelon & Schoukens, *System Identification*).

The waveforms are scaled together (one factor for every exciter and block) so that the
peak displacement, velocity and acceleration of each stay within ``margin`` of the rig's
limits (:func:`hydromodal.ema.survey.rig_limits`); random phases have a higher crest
factor than Schroeder's, so the random design's lines are lower.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.linalg import hadamard

from hydromodal.config import RigConfig
from hydromodal.ema.multisine import design_multisine
from hydromodal.ema.survey import rig_limits
from hydromodal.errors import InputError

KINDS = ("random", "hadamard")


@dataclass
class MimoMultisineDesign:
    """One period per exciter and block of a multi-input multisine position reference."""

    fs: float  #: tick rate [Hz]
    samples: int  #: samples per period (M)
    bins: np.ndarray  #: (F,) excited DFT bins (odd)
    amplitudes_m: np.ndarray  #: (N, F) displacement amplitude per exciter and line [m]
    phases: np.ndarray  #: (B, N, F) phase per block, exciter and line [rad]
    kind: str  #: "random" or "hadamard"

    @property
    def n_exciters(self) -> int:
        return self.amplitudes_m.shape[0]

    @property
    def n_blocks(self) -> int:
        return self.phases.shape[0]

    @property
    def lines_hz(self) -> np.ndarray:
        return self.bins * self.fs / self.samples

    @property
    def period_s(self) -> float:
        return self.samples / self.fs

    def spectra(self) -> np.ndarray:
        """``(B, N, F)`` complex displacement phasors ``a e^{j phi}`` [m] (cosine
        convention: ``x(t) = sum a cos(w t + phi)``)."""
        return self.amplitudes_m[None] * np.exp(1j * self.phases)

    def waveforms(self) -> np.ndarray:
        """``(B, N, M)`` one period of each exciter's position reference per block [m]."""
        return _waveforms(self.spectra(), self.bins, self.samples)

    def peaks(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(B, N)`` peak displacement [m], velocity [m/s], acceleration [m/s^2]."""
        return _peaks(self.spectra(), self.bins, self.samples, self.fs)


def _waveforms(spec: np.ndarray, bins: np.ndarray, samples: int) -> np.ndarray:
    full = np.zeros((*spec.shape[:2], samples // 2 + 1), complex)
    full[..., bins] = spec * samples / 2
    return np.fft.irfft(full, samples, axis=-1)


def _peaks(spec, bins, samples, fs):
    w = 2 * math.pi * bins * fs / samples
    out = []
    for k in range(3):
        out.append(np.max(np.abs(_waveforms(spec * (1j * w) ** k, bins, samples)), axis=-1))
    return out[0], out[1], out[2]


def hadamard_signs(n_exciters: int) -> np.ndarray:
    """``(K, N)`` signs ``W_bi``: the first ``N`` columns of the smallest Hadamard matrix
    of order ``K >= N`` (a power of two)."""
    if n_exciters < 1:
        raise InputError(f"hadamard_signs: {n_exciters} exciters: at least 1")
    k = 1 << max(0, math.ceil(math.log2(n_exciters)))
    return hadamard(k)[:, :n_exciters].astype(float)


def design_mimo_multisine(cfg: RigConfig, f_lo: float, f_hi: float, line_spacing_hz: float,
                          n_exciters: int, kind: str = "hadamard", realisations: int = 0,
                          seed: int = 0, margin: float = 0.7) -> MimoMultisineDesign:
    """Multi-input multisine over ``[f_lo, f_hi]`` [Hz] for ``n_exciters`` exciters.

    Parameters
    ----------
    cfg : the rig (one configuration for every exciter: same envelope).
    f_lo, f_hi, line_spacing_hz : the lines, as :func:`design_multisine` [Hz].
    n_exciters : N, 1 to 8.
    kind : ``"random"`` (``realisations`` independent random-phase realisations, default
        ``2 N``) or ``"hadamard"`` (orthogonal blocks, ``K >= N`` of them).
    seed : the random phases' generator seed.
    margin : share of the rig's limits the largest waveform may reach.
    """
    if kind not in KINDS:
        raise InputError(f"design_mimo_multisine: kind = {kind!r} must be one of "
                         f"{', '.join(KINDS)}")
    if not 1 <= n_exciters <= 8:
        raise InputError(f"design_mimo_multisine: n_exciters = {n_exciters} outside [1, 8]")
    base = design_multisine(cfg, f_lo, f_hi, line_spacing_hz, margin=margin)
    nf = base.bins.size
    rng = np.random.default_rng([seed, 22])
    if kind == "random":
        r = realisations or 2 * n_exciters
        if r < n_exciters:
            raise InputError(f"design_mimo_multisine: {r} realisations for {n_exciters} "
                             "exciters: at least one per exciter")
        phases = rng.uniform(0, 2 * math.pi, (r, n_exciters, nf))
    else:
        w = hadamard_signs(n_exciters)
        k = np.arange(nf)
        # Schroeder phases, shifted by i F / (2 N) lines for exciter i (distinct waveforms)
        sch = np.array([-math.pi * (k + i * nf // (2 * n_exciters)) * (
            k + i * nf // (2 * n_exciters) + 1) / nf for i in range(n_exciters)])
        phases = sch[None] + np.where(w < 0, math.pi, 0.0)[:, :, None]
    amp = np.broadcast_to(base.amplitudes_m, (n_exciters, nf)).copy()
    spec = amp[None] * np.exp(1j * phases)
    px, pv, pa = _peaks(spec, base.bins, base.samples, base.fs)
    x_lim, v_lim, a_lim = rig_limits(cfg)
    scale = margin * min(x_lim / px.max(), v_lim / pv.max(), a_lim / pa.max())
    return MimoMultisineDesign(base.fs, base.samples, base.bins, amp * scale, phases, kind)
