import math

import pytest

from hydromodal.config import RigConfig
from hydromodal.control.compensator import compensate, reset_compensator
from hydromodal.control.params import Signal, controller_params, controller_state

FS = 5000.0


def _feed(cs, cp, f, amp, n_cycles, offset=0.0, phase_lag=0.3):
    ph = 0.0
    dph = 2 * math.pi * f / FS
    for _ in range(int(n_cycles * FS / f) + 2):
        y = offset + amp * math.sin(ph - phase_lag)
        nxt = ph + dph
        wrapped = nxt >= 2 * math.pi
        compensate(cs.comp, cp.comp, cp.gen.amp, y, ph, wrapped, True)
        ph = nxt - 2 * math.pi if wrapped else nxt


def _setup(amp_target=0.01, on=True):
    cfg = RigConfig()
    cp = controller_params(cfg, Signal("sine", amp_target, 3.5), runtime=True)
    cp.comp.on = on
    cs = controller_state()
    reset_compensator(cs.comp, cp.comp)
    return cs, cp


def test_off_estimates_nothing():
    cs, cp = _setup(on=False)
    _feed(cs, cp, 3.5, 0.0098, 6)
    assert math.isnan(cs.comp.h_res) and cs.comp.rc == 1.0 and cs.comp.updates == 0


def test_per_cycle_fit_is_exact_with_non_integer_samples_per_cycle():
    cs, cp = _setup()
    _feed(cs, cp, 3.5, 0.0098, 6, offset=0.0004)
    assert cs.comp.h_res == pytest.approx(0.0098, rel=1e-6)
    assert cs.comp.h_static == pytest.approx(0.0004, abs=1e-8)


def test_update_is_eq_2_23_and_clamped():
    cs, cp = _setup()
    _feed(cs, cp, 3.5, 0.0098, 5)  # settle 2 cycles, average 2, update
    assert cs.comp.updates == 1
    assert cs.comp.rc == pytest.approx(0.01 / 0.0098, rel=1e-6)
    cs, cp = _setup()
    _feed(cs, cp, 3.5, 0.008, 5)  # would need 1.25: clamped to 1.1
    assert cs.comp.rc == pytest.approx(1.1)


def test_unsteady_signal_freezes_updates():
    """Cycle amplitudes alternating by ±2 % (spread beyond the 0.2 % tolerance)."""
    cs, cp = _setup()
    ph, k = 0.0, 0
    for _ in range(int(12 * FS / 3.5)):
        amp = 0.0098 * (1.02 if k % 2 else 0.98)
        nxt = ph + 2 * math.pi * 3.5 / FS
        wrapped = nxt >= 2 * math.pi
        compensate(cs.comp, cp.comp, cp.gen.amp, amp * math.sin(ph), ph, wrapped, True)
        if wrapped:
            k += 1
        ph = nxt - 2 * math.pi if wrapped else nxt
    assert cs.comp.updates == 0
    assert cs.comp.rc == 1.0
    assert not cs.comp.converged


def test_converged_flag():
    cs, cp = _setup()
    _feed(cs, cp, 3.5, 0.01, 5)
    assert cs.comp.converged
    assert cs.comp.rc == 1.0
