"""Mode indicator functions of an FRF matrix: CMIF and the (real) MIF of a force vector.

* **CMIF** (complex mode indicator function; Shih, Tsuei, Allemang & Brown 1988): the
  singular values of the ``S x N`` FRF matrix per line, largest first.  A mode shows as
  a peak of the first singular value; a repeated or close pair as peaks of the first
  *and* the second curve at (nearly) one frequency: the count of peaking curves is the
  local multiplicity the references can see.
* **MIF** of a force vector ``F`` (the real-normal-mode indicator of Williams, Crowley &
  Vold 1985, with a given force instead of its minimising one):

      ``MIF(w) = 1 - ||Re(H(w) F)||^2 / ||H(w) F||^2``

  For a receptance or accelerance FRF and real forces, a normal mode excited alone at its
  undamped natural frequency responds in quadrature with the force at every sensor
  (``Re(H F) = 0``): MIF = 1.  The appropriated force that maximises it is in
  :mod:`.appropriation`.
"""

from __future__ import annotations

import numpy as np


def cmif(h: np.ndarray) -> np.ndarray:
    """``(min(S, N), F)`` singular values of the FRF matrix ``h`` ``(S, N, F)`` per line,
    largest first (same unit as ``h``)."""
    h = np.asarray(h, complex)
    return np.linalg.svd(np.moveaxis(h, 2, 0), compute_uv=False).T


def mif(h: np.ndarray, force: np.ndarray) -> np.ndarray:
    """``(F,)`` mode indicator ``1 - ||Re(H F)||^2 / ||H F||^2`` of a real force vector.

    Parameters
    ----------
    h : (S, N, F) complex receptance or accelerance.
    force : (N,) real force ratios, or (N, F) one vector per line.
    """
    h = np.asarray(h, complex)
    f = np.asarray(force, float)
    if f.ndim == 1:
        f = np.broadcast_to(f[:, None], (h.shape[1], h.shape[2]))
    y = np.einsum("sif,if->sf", h, f)
    den = np.sum(np.abs(y) ** 2, axis=0)
    return 1.0 - np.sum(y.real**2, axis=0) / np.maximum(den, 1e-300)


def dwell_mif(response: np.ndarray, force: np.ndarray, ratio: np.ndarray
              ) -> tuple[float, float]:
    """The MIF of one multi-exciter sine dwell from its measured phasors.

    A dwell measures the response ``Y = H F_m`` to one force vector, not ``H``: the MIF
    of :func:`mif` is then ``1 - ||Re(Y e^{-j theta})||^2 / ||Y||^2`` with ``theta`` the
    measured force vector's phase, the argument of its projection on the real target
    ratio, ``theta = arg(ratio^T F_m)`` (the forces of an appropriated dwell are in phase
    or in antiphase up to what the rig achieves; the share of ``F_m`` out of that phase is
    the force ratio's error, reported apart).

    Parameters
    ----------
    response : (S,) complex response phasors (accelerance or receptance units alike).
    force : (N,) complex force phasors measured.
    ratio : (N,) real target force ratios.

    Returns
    -------
    mif : float, 1 for a normal mode alone at its undamped natural frequency.
    theta : the force reference phase [rad].
    """
    y = np.asarray(response, complex)
    theta = float(np.angle(np.asarray(ratio, float) @ np.asarray(force, complex)))
    yr = y * np.exp(-1j * theta)
    den = float(np.sum(np.abs(y) ** 2))
    return 1.0 - float(np.sum(yr.real**2)) / max(den, 1e-300), theta
