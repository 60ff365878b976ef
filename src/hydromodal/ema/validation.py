"""Scoring identified modes against a known structure (the twin's truth).

Used by the validation suite (``benchmarks/bench_ema_suite.py``,
``benchmarks/bench_modal_id.py``) and its tests.  A detectable true mode
(:func:`hydromodal.ema.generator.detectable`) counts as found when an identified mode
lies within 1 % of its frequency; identified modes are matched once, nearest first;
an identified mode matched to no true mode is spurious.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from hydromodal.analysis.modal import mac
from hydromodal.plant.structure import Structure


@dataclass
class Score:
    detectable: int
    found: int
    spurious: int
    rows: list[dict] = field(default_factory=list)  #: per matched mode: df_pct, dz_pct, mac
    missed: list[tuple[float, float]] = field(default_factory=list)  #: (f, zeta) of misses

    @property
    def bad(self) -> list[dict]:
        """Matched modes outside the suite's limits (0.2 % f, 5 % zeta, MAC 0.98)."""
        return [r for r in self.rows if abs(r["df_pct"]) > 0.2 or abs(r["dz_pct"]) > 5
                or r["mac"] < 0.98]


def score(structure: Structure, modes, detectable: np.ndarray | None = None) -> Score:
    """Match ``modes`` (objects with frequency_hz, damping_ratio, shape) to the truth."""
    from hydromodal.ema.generator import detectable as _det

    det = _det(structure) if detectable is None else detectable
    tf = np.array([m.frequency_hz for m in structure.modes])
    tsh = structure.shape_matrix()
    pairs = sorted((abs(m.frequency_hz - tf[r]) / tf[r], i, r)
                   for i, m in enumerate(modes) for r in range(tf.size))
    used_i: set[int] = set()
    used_r: set[int] = set()
    rows = []
    for d, i, r in pairs:
        if d > 0.01 or i in used_i or r in used_r:
            continue
        used_i.add(i)
        used_r.add(r)
        m, t = modes[i], structure.modes[r]
        rows.append({"r": r, "true_frequency_hz": t.frequency_hz,
                     "df_pct": 100 * (m.frequency_hz / t.frequency_hz - 1),
                     "dz_pct": 100 * (m.damping_ratio / t.damping_ratio - 1),
                     "mac": mac(m.shape, tsh[:, r])})
    missed = [(structure.modes[r].frequency_hz, structure.modes[r].damping_ratio)
              for r in range(tf.size) if det[r] and r not in used_r]
    found = sum(1 for r in used_r if det[r])
    return Score(int(det.sum()), found, len(modes) - len(used_i), rows, missed)
