"""Small modal structures and noisy FRFs for the identification tests."""

from __future__ import annotations

import numpy as np

from hydromodal.ema import generator as gen
from hydromodal.plant.structure import Sensor, Structure, StructureMode


def structure(modes: list[tuple[float, float, float, list[float]]],
              noise: float = 3e-5) -> Structure:
    """Modes as ``(f_hz, zeta, mass_kg, [mount, s1, s2, ...])``."""
    n_s = len(modes[0][3]) - 1
    names = [f"S{k + 1}" for k in range(n_s)]
    ms = tuple(StructureMode(f"m{i}", f, z, m, {"X": sh[0], **dict(zip(names, sh[1:],
                                                                      strict=True))})
               for i, (f, z, m, sh) in enumerate(modes))
    return Structure("test", "X", ms, tuple(Sensor(n, noise, 100.0) for n in names))


def survey(st: Structure, f: np.ndarray, seed: int = 0, scale: float = 1.0):
    """Noisy FRFs and their std (``scale`` times the synthetic stepped-sine noise)."""
    rng = np.random.default_rng(seed)
    sig = scale * gen.noise_std(st, f)
    h = st.accelerance(f)
    h = h + sig * (rng.standard_normal(h.shape) + 1j * rng.standard_normal(h.shape)) / np.sqrt(2)
    return h, sig


def match(fit, st: Structure):
    """For each true mode the nearest identified mode (or None beyond 1 %)."""
    out = []
    for t in st.modes:
        best = min(fit.modes, key=lambda m: abs(m.frequency_hz - t.frequency_hz), default=None)
        ok = best is not None and abs(best.frequency_hz / t.frequency_hz - 1) < 0.01
        out.append(best if ok else None)
    return out


#: the uniform line grid of the multi-input tests (1-10 Hz, 5 mHz)
MIMO_GRID = np.round(np.arange(1.0, 10.0 + 1e-9, 0.005), 6)


def footbridge_two() -> Structure:
    """The footbridge with a second exciter point ``XB`` on edge B opposite the mount
    (an unmeasured point: same value as at ``X`` for bending, opposite for torsion)."""
    import dataclasses

    from hydromodal.plant.structure import load_structure

    st = load_structure()
    modes = []
    for m in st.modes:
        sign = 1.0 if m.shape["B1"] * m.shape["A1"] >= 0 else -1.0
        modes.append(dataclasses.replace(m, shape={**m.shape, "XB": sign * m.shape["X"]}))
    return dataclasses.replace(st, modes=tuple(modes), unmeasured_points=("XB",))
