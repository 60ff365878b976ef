import math

import numpy as np
import pytest

from hydromodal.config import RigConfig
from hydromodal.control.generator import generate, reset_generator, smoothstep5
from hydromodal.control.params import Signal, controller_params, controller_state
from hydromodal.errors import InputError

FS = 5000.0


def _run(cp, n, cs=None, amp=None):
    if cs is None:
        cs = controller_state()
        reset_generator(cs.gen, cp.gen.offset)  # as the tick does on entering CONTROL
    out = []
    for _ in range(n):
        a = cp.gen.amp if amp is None else amp
        out.append(generate(cs.gen, cp.gen, cp.dt, cs.t, a)[0])
        cs.t += cp.dt
    return np.array(out), cs


def _runtime(sig, **gen):
    cfg = RigConfig()
    for k, v in gen.items():
        setattr(cfg.generator, k, v)
    cp = controller_params(cfg, sig, runtime=True)
    cp.gen.run = True
    return cp


def test_smoothstep_ends():
    assert smoothstep5(0.0) == 0.0 and smoothstep5(1.0) == 1.0
    assert smoothstep5(0.5) == pytest.approx(0.5)


def test_abrupt_sine_amplitude_offset_frequency():
    cp = controller_params(RigConfig(), Signal("sine", 0.01, 2.0, offset_m=0.002))
    r, _ = _run(cp, 5000)
    t = np.arange(5000) / FS
    np.testing.assert_allclose(r, 0.002 + 0.01 * np.sin(2 * math.pi * 2 * t), atol=1e-12)


def test_fade_in_and_out_are_smooth_and_whole_cycles():
    f, a = 4.0, 0.01
    cp = _runtime(Signal("sine", a, f), fade_cycles=2.0)
    cs = controller_state()
    r1, cs = _run(cp, int(FS * 2.1), cs)
    cp.gen.run = False
    r2, cs = _run(cp, int(FS * 1.0), cs)
    r = np.concatenate([r1, r2])
    v = np.diff(r) * FS
    acc = np.diff(v) * FS
    full_acc = a * (2 * math.pi * f) ** 2
    # no step in reference, velocity or acceleration at start and stop
    assert abs(r[0]) < 1e-12 and abs(v[0]) < 1e-6 and abs(acc[0]) < 0.01 * full_acc
    assert np.max(np.abs(np.diff(acc))) < 0.01 * full_acc
    # full amplitude after the fade, zero after the stop, which lasted whole cycles
    assert np.max(np.abs(r1[-int(FS / f):])) == pytest.approx(a, rel=1e-4)
    assert not cs.gen.running
    nz = np.nonzero(np.abs(r) > 0)[0]
    run_s = (nz[-1] + 1) / FS
    assert run_s * f == pytest.approx(round(run_s * f), abs=0.01)


def test_amplitude_change_ramps_over_one_cycle():
    f = 5.0
    cp = _runtime(Signal("sine", 0.01, f), fade_cycles=0.0)
    r1, cs = _run(cp, int(FS), None, 0.01)
    r2, cs = _run(cp, int(FS), cs, 0.011)
    v = np.diff(np.concatenate([r1, r2])) * FS
    assert np.max(np.abs(np.diff(v))) * FS < 1.2 * 0.011 * (2 * math.pi * f) ** 2
    assert np.max(np.abs(r2[-1000:])) == pytest.approx(0.011, rel=1e-3)


def test_offset_change_is_ramped():
    cp = _runtime(Signal("hold", offset_m=0.0))
    cs = controller_state()
    reset_generator(cs.gen, 0.0)
    cp.gen.offset = 0.01  # 10 mm at 10 mm/s: one second
    r, _ = _run(cp, int(FS * 1.5), cs)
    assert r[int(FS * 0.5)] == pytest.approx(0.005, rel=1e-3)
    assert r[-1] == pytest.approx(0.01)
    assert np.max(np.diff(r)) * FS < 0.01 * 1.9  # peak speed of a quintic: 1.875 x mean


def test_frequency_change_keeps_phase_continuous():
    cp = controller_params(RigConfig(), Signal("sine", 0.01, 2.0))
    r1, cs = _run(cp, 1234)
    cp.gen.freq = 5.0
    r2, _ = _run(cp, 10, cs)
    assert abs(r2[0] - r1[-1]) < 0.01 * 2 * math.pi * 5.0 / FS * 1.01


def test_step_at_its_start_time():
    cp = controller_params(RigConfig(), Signal("step", 0.005, start_s=0.01))
    r, _ = _run(cp, 100)
    assert np.all(r[:50] == 0.0)
    assert np.all(r[50:] == 0.005)


def test_reference_never_leaves_usable_stroke():
    cfg = RigConfig()
    cp = controller_params(cfg, Signal("sine", 0.05, 2.0))
    r, _ = _run(cp, 5000, None, 0.2)  # a bypassed 200 mm amplitude
    assert np.max(np.abs(r)) == pytest.approx(cfg.usable_half_stroke_m)


@pytest.mark.parametrize(
    "sig",
    [
        Signal("sine", 0.1, 1.0, offset_m=0.01),
        Signal("step", 0.2),
        Signal("sine", 0.0, 1.0),
        Signal("sine", 0.01, 0.0),
        Signal("sine", 0.01, 25.0),
        Signal("sine", 0.01, float("nan")),
        Signal("ramp", 0.01),
    ],
)
def test_signals_beyond_limits_refused(sig):
    with pytest.raises(InputError):
        sig.validate(RigConfig())


def _wave_cp(fade_s=0.5, period_samples=500, amp=0.01):
    cfg = RigConfig()
    cfg.generator.fade_cycles = fade_s
    w = np.sin(2 * np.pi * np.arange(period_samples) / period_samples) ** 3
    sig = Signal("wave", amp, FS / period_samples, waveform=w)
    cp = controller_params(cfg, sig, runtime=True)
    cp.gen.run = True
    return cp, w


def test_wave_plays_its_table_after_the_fade():
    from hydromodal.control.generator import generate_wave

    cp, w = _wave_cp()
    cs = controller_state()
    reset_generator(cs.gen, 0.0)
    ref = np.array([generate_wave(cs.gen, cp.gen, cp.dt, 0.01, w) for _ in range(5000)])
    # fade of 0.5 s = 2500 samples (smoothstep), then the table itself, period 500 samples
    assert abs(ref[0]) < 1e-12 and np.max(np.abs(np.diff(ref[:2600]))) < 0.01 * 0.02
    tail = ref[3000:3500]
    assert np.allclose(tail, 0.01 * w, atol=1e-12)
    assert cs.gen.cycles >= 3


def test_wave_stop_fades_out_at_once():
    from hydromodal.control.generator import generate_wave

    cp, w = _wave_cp(fade_s=0.2)
    cs = controller_state()
    reset_generator(cs.gen, 0.0)
    for _ in range(3000):
        generate_wave(cs.gen, cp.gen, cp.dt, 0.01, w)
    cp.gen.run = False
    ref = np.array([generate_wave(cs.gen, cp.gen, cp.dt, 0.01, w) for _ in range(1100)])
    assert not cs.gen.running and abs(ref[-1]) < 1e-12  # done within 0.2 s + 1 tick
    assert np.max(np.abs(ref[1001:])) == 0.0


def test_wave_signal_validated_against_the_stroke():
    cfg = RigConfig()
    with pytest.raises(InputError, match="needs one period"):
        Signal("wave", 0.01, 0.1).validate(cfg)
    with pytest.raises(InputError, match="usable"):
        Signal("wave", 1.0, 0.1, waveform=np.array([0.0, 1.0, -0.5])).validate(cfg)
    Signal("wave", 0.01, 0.1, waveform=np.array([0.0, 1.0, -0.5])).validate(cfg)
