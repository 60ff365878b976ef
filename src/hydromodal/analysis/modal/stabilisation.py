"""Stabilisation diagram and automatic pole selection.

Per model order the physical poles (band, ``0 < zeta < zeta_max``) are compared with
those of the next lower order: a pole is *stable* when a pole of the lower order lies
within ``df`` in frequency (relative, and at most ``df_bw`` half-power half-widths),
within ``dzeta`` relative in damping and with a shape MAC of at least ``mac_min``.
Stable poles are clustered across orders (nearest cluster in frequency, measured in
half-power half-widths ``zeta f``, with a shape MAC check); a cluster with poles from at
least ``min_orders`` orders is a candidate mode.  Its median frequency and damping start
the joint fit and its scatter is one of the confidence figures.  Hand-written: the
stabilisation of sdypy-EMA uses fixed tolerances that reject lightly damped poles and
has no clustering.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from hydromodal.analysis.modal.lscf import OrderPoles
from hydromodal.analysis.modal.shapes import mac


@dataclass
class StabilityCriteria:
    """Tolerances of the stabilisation diagram and of the automatic selection."""

    df: float = 0.005  #: relative frequency change between orders
    df_bw: float = 0.5  #: ... and in half-power half-widths (zeta f)
    dzeta: float = 0.10  #: relative damping change
    mac_min: float = 0.95  #: shape MAC between orders
    zeta_max: float = 0.2  #: physical damping bound (0 < zeta < zeta_max)
    cluster_bw: float = 0.5  #: cluster radius in half-power half-widths
    min_orders: int = 4  #: orders a cluster needs to count as a mode


@dataclass
class Candidate:
    """A cluster of stable poles."""

    frequency_hz: float
    damping_ratio: float
    frequency_std_hz: float
    damping_std: float
    orders: list[int] = field(default_factory=list)
    shape: np.ndarray | None = None

    @property
    def pole(self) -> complex:
        wn = 2 * np.pi * self.frequency_hz
        z = self.damping_ratio
        return complex(-z * wn, wn * np.sqrt(max(1 - z * z, 1e-12)))


def _fz(poles: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    wn = np.abs(poles)
    return wn / (2 * np.pi), -poles.real / np.maximum(wn, 1e-300)


def diagram(orders: list[OrderPoles], f_lo: float, f_hi: float,
            crit: StabilityCriteria, by_shape: bool = False) -> dict:
    """Stabilisation-diagram data: per order the physical poles and their stability.

    ``by_shape``: compare a pole with the lower order's pole of the highest shape MAC
    among those within the frequency tolerance (default: the nearest in frequency) -- for
    poly-reference poles, where a repeated pair sits at one frequency with two shapes.

    Returns a dict of flat arrays ``order``, ``frequency_hz``, ``damping_ratio``,
    ``stable_f``, ``stable_zeta``, ``stable_shape``, ``stable`` (all three) and the
    complex ``shape`` list (not JSON).
    """
    rows: dict[str, list] = {k: [] for k in ("order", "frequency_hz", "damping_ratio",
                                             "stable_f", "stable_zeta", "stable_shape",
                                             "stable", "shape")}
    prev = None
    for op in orders:
        f, z = _fz(op.poles)
        ok = (f >= f_lo) & (f <= f_hi) & (z > 0) & (z < crit.zeta_max)
        f, z, sh = f[ok], z[ok], op.shapes[:, ok]
        for i in range(f.size):
            sf = sz = ss = False
            if prev is not None and prev[0].size:
                j = int(np.argmin(np.abs(prev[0] - f[i])))
                if by_shape:
                    near = np.nonzero(np.abs(prev[0] - f[i]) <= crit.df * f[i])[0]
                    if near.size > 1:
                        j = int(near[np.argmax([mac(prev[2][:, q], sh[:, i])
                                                for q in near])])
                d = abs(prev[0][j] - f[i])
                sf = bool(d <= crit.df * f[i] and d <= crit.df_bw * z[i] * f[i] + 1e-4 * f[i])
                sz = bool(abs(prev[1][j] - z[i]) <= crit.dzeta * z[i])
                ss = bool(mac(prev[2][:, j], sh[:, i]) >= crit.mac_min)
            rows["order"].append(op.order)
            rows["frequency_hz"].append(float(f[i]))
            rows["damping_ratio"].append(float(z[i]))
            rows["stable_f"].append(sf)
            rows["stable_zeta"].append(sz)
            rows["stable_shape"].append(ss)
            rows["stable"].append(sf and sz and ss)
            rows["shape"].append(sh[:, i])
        prev = (f, z, sh)
    out = {k: np.asarray(v) for k, v in rows.items() if k != "shape"}
    out["shape"] = rows["shape"]
    return out


def select(diag: dict, crit: StabilityCriteria) -> list[Candidate]:
    """Cluster the stable poles across orders; clusters seen in enough orders."""
    idx = np.nonzero(diag["stable"])[0]
    # highest orders first: their poles are the least biased seeds
    idx = idx[np.argsort(-diag["order"][idx], kind="stable")]
    clusters: list[list[int]] = []
    centres: list[tuple[float, float, np.ndarray]] = []
    for i in idx:
        f, z, sh = diag["frequency_hz"][i], diag["damping_ratio"][i], diag["shape"][i]
        best, best_d = -1, np.inf
        for c, (fc, zc, shc) in enumerate(centres):
            d = abs(f - fc) / (max(zc, 1e-3) * fc)
            if d < best_d and mac(sh, shc) >= 0.8:
                best, best_d = c, d
        if best >= 0 and best_d <= crit.cluster_bw and \
                diag["order"][i] not in diag["order"][clusters[best]]:
            clusters[best].append(i)
        else:
            clusters.append([i])
            centres.append((f, z, sh))
    out = []
    for members in clusters:
        ords = sorted({int(diag["order"][i]) for i in members})
        if len(ords) < crit.min_orders:
            continue
        fm = diag["frequency_hz"][members]
        zm = diag["damping_ratio"][members]
        out.append(Candidate(float(np.median(fm)), float(np.median(zm)),
                             float(np.std(fm)), float(np.std(zm)), ords,
                             diag["shape"][members[0]]))
    out.sort(key=lambda c: c.frequency_hz)
    return out
