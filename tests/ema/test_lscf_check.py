"""The report's LSCF cross-check (sdypy-EMA) on the odd-bin multisine grid (issue 19)."""

import numpy as np
import pytest

from hydromodal.config import load_config
from hydromodal.ema.multisine import design_multisine, run_multisine
from hydromodal.ema.run import lscf_check, lscf_nearest
from hydromodal.plant.structure import Sensor, Structure, StructureMode
from hydromodal.rig.simulated import SimulatedRig
from hydromodal.runtime.controller import Controller


def _low_modes() -> Structure:
    """Two modes below 2 Hz, where the half-line offset of the grid biased the check."""
    sh = [{"X": 0.8, "A": 1.0, "B": 0.6}, {"X": 0.7, "A": 0.5, "B": -1.0},
          {"X": 0.9, "A": -0.4, "B": 1.0}]
    modes = tuple(StructureMode(f"m{i}", f, z, m, s) for i, (f, z, m, s) in enumerate(
        [(1.15, 0.008, 25000.0, sh[0]), (1.7, 0.01, 30000.0, sh[1]),
         (2.6, 0.012, 20000.0, sh[2])]))
    return Structure("low", "X", modes, (Sensor("A", 1e-5, 50.0), Sensor("B", 1e-5, 50.0)))


def test_lscf_cross_check_agrees_with_the_truth_below_2_hz_on_a_multisine_survey():
    cfg = load_config("450kg")
    st = _low_modes()
    ctl = Controller(cfg, rig=SimulatedRig(cfg, structure=st))
    ctl.advance(0.05)
    ctl.start_motion()
    ctl.advance(0.1)
    d = design_multisine(cfg, 1.0, 10.0, 0.02)
    s = run_multisine(ctl, d, 2)
    # the lines are odd DFT bins: (k + 1/2) x the line spacing
    assert (s.freqs[0] / 0.02) % 1 == pytest.approx(0.5)
    check = lscf_check(s.freqs, s.h)
    assert "error" not in check
    for m in st.modes:
        f, z = lscf_nearest(check, m.frequency_hz)
        # the biased check was +0.5 % (1.7 Hz) to +0.8 % (1.15 Hz) off
        assert f == pytest.approx(m.frequency_hz, rel=2e-4), m.name
        assert z == pytest.approx(m.damping_ratio, rel=0.03), m.name
    assert check["grid_offset_hz"] == pytest.approx(0.01)


def test_lscf_check_on_a_grid_of_whole_multiples_needs_no_offset():
    st = _low_modes()
    f = np.arange(50, 500) * 0.02
    check = lscf_check(f, st.accelerance(f))
    got, _ = lscf_nearest(check, 1.15)
    assert got == pytest.approx(1.15, rel=1e-5)
    assert check["grid_offset_hz"] == pytest.approx(0.0, abs=1e-12)
