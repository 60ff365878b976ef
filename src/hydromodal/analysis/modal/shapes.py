"""Mode shapes from residues: real shapes, modal constants, complexity (MPC, MPD), MAC."""

from __future__ import annotations

import numpy as np


def mac(a: np.ndarray, b: np.ndarray) -> float:
    """Modal assurance criterion of two (real or complex) shape vectors."""
    a, b = np.asarray(a), np.asarray(b)
    den = np.real(np.vdot(a, a) * np.vdot(b, b))
    return float(np.abs(np.vdot(a, b)) ** 2 / den) if den > 0 else 0.0


def mac_matrix(a: np.ndarray, b: np.ndarray | None = None) -> np.ndarray:
    """MAC between the columns of ``a`` ``(S, R1)`` and of ``b`` ``(S, R2)``."""
    b = a if b is None else b
    return np.array([[mac(a[:, i], b[:, j]) for j in range(b.shape[1])]
                     for i in range(a.shape[1])])


def mpc(v: np.ndarray) -> float:
    """Modal phase collinearity (1: a real/normal mode, 0: fully complex)."""
    v = np.asarray(v, complex)
    sxx = float(np.dot(v.real, v.real))
    syy = float(np.dot(v.imag, v.imag))
    sxy = float(np.dot(v.real, v.imag))
    if sxx + syy == 0:
        return 0.0
    return float(((sxx - syy) ** 2 + 4 * sxy**2) / (sxx + syy) ** 2)


def mpd(v: np.ndarray) -> float:
    """Mean phase deviation [deg] (0: a real/normal mode, up to 90: fully complex).

    The magnitude-weighted mean angle between each component of ``v`` and the
    best-fitting straight line through the origin of the complex plane (the principal
    direction of ``[Re, Im]``, as in :func:`real_shape`): Reynders, Houbrechts and De
    Roeck (2012), "Fully automated (operational) modal analysis", eq. 21; the line's
    direction being undirected, each deviation lies in [0, 90] degrees.
    """
    v = np.asarray(v, complex)
    a = np.abs(v)
    if not np.any(a > 0):
        return 0.0
    _, _, vt = np.linalg.svd(np.column_stack([v.real, v.imag]), full_matrices=False)
    theta = float(np.arctan2(vt[0, 1], vt[0, 0]))
    dev = np.angle(v * np.exp(-1j * theta))  # (-pi, pi]
    dev = np.abs((dev + np.pi / 2) % np.pi - np.pi / 2)  # to the undirected line: [0, pi/2]
    return float(np.degrees(np.sum(a * dev) / np.sum(a)))


def real_shape(residues: np.ndarray, pole: complex) -> tuple[np.ndarray, np.ndarray, float]:
    """Real shape, modal constants and MPC of one mode from its complex residues.

    For a normal mode the receptance residue is ``A_s = phi_s phi_m / (2 j w_d m)``; the
    modal constant ``2 j w_d A_s`` (accelerance units, ``phi_s phi_m / m``) is then real.
    The constants are rotated onto the best-fitting real line (principal direction of
    ``[Re, Im]``, the rotation kept within +-90 degrees of the normal-mode phase) and the
    real part is taken.

    Returns
    -------
    shape : (S,) unit norm, largest entry positive.
    constants : (S,) real modal constants ``phi_s phi_m / m_r`` [1/kg].
    mpc : modal phase collinearity of the constants.
    """
    v = 2j * pole.imag * np.asarray(residues, complex)
    m = np.column_stack([v.real, v.imag])
    _, _, vt = np.linalg.svd(m, full_matrices=False)
    theta = np.arctan2(vt[0, 1], vt[0, 0])
    if theta > np.pi / 2:
        theta -= np.pi
    elif theta <= -np.pi / 2:
        theta += np.pi
    consts = (v * np.exp(-1j * theta)).real
    norm = np.linalg.norm(consts)
    shape = consts / norm if norm > 0 else consts
    if shape.size and shape[np.argmax(np.abs(shape))] < 0:
        shape = -shape
    return shape, consts, mpc(v)
