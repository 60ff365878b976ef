"""Automatic experimental modal analysis of a (simulated) structure.

1. **Survey** — stepped sine over the range, every point inside the exciter's envelope
   (stroke, maximum acceleration, critical speed) at the largest amplitude it allows; at
   each point the FRFs (sensor acceleration / load-cell force) come from sine correlation
   over whole cycles once consecutive windows agree (the quality figure is their relative
   difference).  Peaks of the summed FRF power are then surveyed again on a fine grid.
2. **Identification** — per peak, a common pole (f_r, zeta_r) and per-sensor real modal
   constants with residual terms are fitted to the accelerance by variable projection
   (nonlinear least squares in the two pole parameters, linear in the rest), which
   handles the non-uniform zoom grid; half-power bandwidth is the check.  Mode shapes at
   the sensors and the MAC between modes follow.
3. **Tuned-sinusoidal dwells** — a modal-analysis plan (the ``*.txt`` format) built from
   the identified modes is run by the sequencer with the amplitude compensator; the
   displacement-to-force phase of each dwell is checked against -90 degrees (phase
   resonance) and gives a refined frequency.
"""

from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import dataclass, field

import numpy as np
from scipy import optimize
from scipy import signal as sps

from hydromodal.analysis.frf import fourier_coefficient
from hydromodal.config import RigConfig
from hydromodal.control import layout as L
from hydromodal.control.params import Signal
from hydromodal.plant.structure import Structure
from hydromodal.rig.base import N_RECORD
from hydromodal.rig.structure import StructureRig
from hydromodal.runtime.controller import Controller
from hydromodal.runtime.plan import parse_plan, plan_from_table
from hydromodal.runtime.sequencer import Sequencer


@dataclass
class Survey:
    """FRF points: ``h[k, j]`` sensor k / force at ``freqs[j]``."""

    freqs: list[float] = field(default_factory=list)
    h: list[np.ndarray] = field(default_factory=list)
    force_n: list[float] = field(default_factory=list)
    quality: list[float] = field(default_factory=list)
    settle_s: list[float] = field(default_factory=list)

    def arrays(self) -> tuple[np.ndarray, np.ndarray]:
        order = np.argsort(self.freqs)
        return np.asarray(self.freqs)[order], np.array(self.h).T[:, order]


def envelope_amplitude(cfg: RigConfig, f: float) -> float:
    """Largest exciter amplitude [m] at ``f``: stroke, acceleration, critical speed."""
    w = 2 * math.pi * f
    a_acc = cfg.limits.max_acceleration_m_s2 / w**2
    a_speed = 0.95 * cfg.critical_speed_m_s / (math.sqrt(3) * w)
    return min(0.95 * cfg.usable_half_stroke_m, a_acc, a_speed)


def _window_frf(data: np.ndarray, ns: int, fs: float, f: float) -> tuple[np.ndarray, float]:
    force = fourier_coefficient(data[N_RECORD], fs, f)
    h = np.array([fourier_coefficient(data[N_RECORD + 1 + k], fs, f) / force
                  for k in range(ns)])
    return h, abs(force)


def stepped_sine(ctl: Controller, freqs: np.ndarray, n_sensors: int, survey: Survey,
                 tol: float = 0.003, min_settle_s: float = 1.0, max_settle_s: float = 60.0,
                 progress=None) -> Survey:
    """Step the running sine through ``freqs`` (phase-continuous), one FRF point each."""
    cfg, fs = ctl.cfg, ctl.cfg.controller.rate_hz
    for n, f in enumerate(freqs):
        amp = envelope_amplitude(cfg, f)
        cur_f, cur_a = float(ctl.cp[L.C_GEN_FREQ]), float(ctl.cp[L.C_GEN_AMP])
        if ctl.running and (abs(f - cur_f) > 0.1 * cur_f):
            # a big jump: fade out over whole cycles, start again at the new point
            ctl.stop_signal()
            ctl.run_until(lambda c: not c.running, 20.0)
        elif ctl.running and amp < cur_a:
            # never exceed the envelope: lower the amplitude first, then the frequency
            ctl.set_signal(Signal("sine", amp, cur_f))
            ctl.advance(1.5 / cur_f)
        ctl.set_signal(Signal("sine", amp, float(f)))
        if not ctl.running:
            ctl.start_signal()
            ctl.run_until(lambda c: c.cs[L.S_FADE] == 0.0 and c.cs[L.S_ENV] >= 1.0, 30.0)
        cycles = max(2, math.ceil(0.5 * f))
        win = cycles / f
        prev, t0 = None, ctl.time_s
        while True:
            ctl.start_capture()
            ctl.advance(win + 2 * ctl.block_ticks * ctl.dt)
            h, fa = _window_frf(ctl.stop_capture(), n_sensors, fs, f)
            if ctl.tripped:
                raise RuntimeError(f"the rig tripped during the survey at {f:g} Hz: "
                                   f"{ctl.tripped}")
            elapsed = ctl.time_s - t0
            if prev is not None:
                rel = float(np.max(np.abs(h - prev)) / np.max(np.abs(h)))
                if (rel < tol and elapsed >= min_settle_s) or elapsed >= max_settle_s:
                    break
            prev = h
        survey.freqs.append(float(f))
        survey.h.append(h)
        survey.force_n.append(fa)
        survey.quality.append(rel)
        survey.settle_s.append(elapsed)
        if progress:
            progress(n + 1, len(freqs), f)
    return survey


def find_peaks(freqs: np.ndarray, h: np.ndarray, prominence: float = 0.2) -> list[float]:
    """Frequencies of the peaks of the summed FRF power (a mode indicator)."""
    power = np.sum(np.abs(h) ** 2, axis=0)
    lp = np.log(power)
    idx, _ = sps.find_peaks(lp, prominence=prominence * (np.max(lp) - np.min(lp)))
    return [float(freqs[i]) for i in idx]


@dataclass
class IdentifiedMode:
    """A mode found in the FRFs."""

    frequency_hz: float
    damping_ratio: float
    shape: np.ndarray  #: at the sensors, unit norm, largest entry positive
    modal_constants: np.ndarray  #: fitted phi_k phi_mount / m_r (accelerance units)
    half_power_damping: float
    fit_residual: float
    points: int
    dwell_phase_deg: float = math.nan
    refined_frequency_hz: float = math.nan
    dwell: dict = field(default_factory=dict)


def _model_matrix(w: np.ndarray, wr: float, zeta: float) -> np.ndarray:
    """Columns (complex) of the accelerance of one mode plus residual terms."""
    mode = -(w**2) / (wr**2 - w**2 + 2j * zeta * wr * w)
    return np.column_stack([mode, np.ones_like(w), 1j * np.ones_like(w), -(w**2) + 0j])


def _fit_linear(w, hk, wr, zeta):
    a = _model_matrix(w, wr, zeta)
    ar = np.vstack([a.real, a.imag])
    br = np.concatenate([hk.real, hk.imag])
    coef, *_ = np.linalg.lstsq(ar, br, rcond=None)
    return coef, br - ar @ coef


def identify_mode(freqs: np.ndarray, h: np.ndarray, f0: float, zeta0: float) -> IdentifiedMode:
    """Common-pole fit of one mode to the points within ±5 half-power bandwidths."""
    band = np.abs(freqs - f0) <= max(6 * zeta0 * f0, 3 * np.min(np.diff(freqs)))
    f, hb = freqs[band], h[:, band]
    w = 2 * math.pi * f
    scale = np.max(np.abs(hb))

    def resid(p):
        wr, zeta = 2 * math.pi * p[0], p[1]
        return np.concatenate([_fit_linear(w, hb[k] / scale, wr, zeta)[1]
                               for k in range(hb.shape[0])])

    sol = optimize.least_squares(resid, [f0, zeta0], bounds=([f[0], 1e-4], [f[-1], 0.3]),
                                 x_scale=[zeta0 * f0, zeta0], xtol=1e-12, ftol=1e-12)
    fr, zr = float(sol.x[0]), float(sol.x[1])
    consts = np.array([_fit_linear(w, hb[k] / scale, 2 * math.pi * fr, zr)[0][0]
                       for k in range(hb.shape[0])])
    shape = consts / np.linalg.norm(consts)
    if shape[np.argmax(np.abs(shape))] < 0:
        shape = -shape
    # half-power check on the sensor with the largest response
    k = int(np.argmax(np.max(np.abs(hb), axis=1)))
    zhp = half_power_damping(f, np.abs(hb[k]))
    rms = float(np.sqrt(np.mean(sol.fun**2)))
    return IdentifiedMode(fr, zr, shape, consts * scale, zhp, rms, int(band.sum()))


def half_power_damping(f: np.ndarray, mag: np.ndarray) -> float:
    """(f2 - f1) / (2 f_peak) from the -3 dB crossings (linear interpolation)."""
    i = int(np.argmax(mag))
    level = mag[i] / math.sqrt(2)
    lo = hi = math.nan
    for j in range(i, 0, -1):
        if mag[j - 1] < level <= mag[j]:
            lo = f[j - 1] + (level - mag[j - 1]) / (mag[j] - mag[j - 1]) * (f[j] - f[j - 1])
            break
    for j in range(i, len(f) - 1):
        if mag[j + 1] < level <= mag[j]:
            hi = f[j] + (mag[j] - level) / (mag[j] - mag[j + 1]) * (f[j + 1] - f[j])
            break
    return (hi - lo) / (2 * f[i]) if math.isfinite(lo) and math.isfinite(hi) else math.nan


def lscf_check(freqs: np.ndarray, h: np.ndarray, targets: list[float],
               order: int = 30) -> dict:
    """sdypy-EMA's LSCF on the uniform survey grid, as a global cross-check.

    The poles come from the library; the pick is ours: at the highest order, the pole
    nearest each target with a physical damping ratio (0 < zeta < 0.2).  sdypy-EMA's own
    ``select_closest_poles`` relies on stabilisation tolerances that reject the lightly
    damped poles of this grid (docs/model-notes.md §19).
    """
    import warnings

    import sdypy.EMA as sdy

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        model = sdy.Model(frf=h, freq=freqs, lower=float(freqs[0]), upper=float(freqs[-1]),
                          pol_order_high=order, frf_type="accelerance")
        model.get_poles(show_progress=False)
    poles = np.asarray(model.all_poles[-1])
    fn = np.abs(poles) / (2 * math.pi)
    zeta = -poles.real / np.abs(poles)
    ok = (zeta > 0) & (zeta < 0.2) & (fn >= freqs[0]) & (fn <= freqs[-1])
    picks = []
    for t in targets:
        cand = np.nonzero(ok)[0]
        if cand.size == 0:
            picks.append((math.nan, math.nan))
            continue
        j = cand[np.argmin(np.abs(fn[cand] - t))]
        picks.append((float(fn[j]), float(zeta[j])))
    stab = [(i + 1, np.abs(np.asarray(p)) / (2 * math.pi)) for i, p in
            enumerate(model.all_poles)]
    return {"picks": picks, "stabilisation": stab}


def mac(a: np.ndarray, b: np.ndarray) -> float:
    """Modal assurance criterion of two real shape vectors."""
    return float(np.dot(a, b) ** 2 / (np.dot(a, a) * np.dot(b, b)))


def run_ema(cfg: RigConfig, structure: Structure, f_lo: float = 1.0, f_hi: float = 10.0,
            coarse_step_hz: float = 0.05, recorder=None, progress=None) -> dict:
    """The whole automatic test: survey, identification, tuned dwells."""
    t_wall = time.perf_counter()
    rig = StructureRig(cfg, structure)
    ctl = Controller(cfg, rig=rig)
    ns = len(structure.sensors)
    say = progress or (lambda *a: None)
    ctl.advance(0.05)
    ctl.start_motion()
    ctl.advance(0.1)
    survey = Survey()
    coarse = np.round(np.arange(f_lo, f_hi + 1e-9, coarse_step_hz), 6)
    stepped_sine(ctl, coarse, ns, survey,
                 progress=lambda i, n, f: say("survey", i, n, f))
    fr, h = survey.arrays()
    peaks = find_peaks(fr, h)
    say("peaks", len(peaks), len(peaks), 0.0)
    for p in peaks:
        near = np.abs(fr - p) < 0.15 * p
        zg = half_power_damping(fr[near], np.sqrt(np.sum(np.abs(h[:, near]) ** 2, axis=0)))
        zg = max(zg, 0.004) if math.isfinite(zg) else 0.02
        fine = np.round(np.linspace(p * (1 - 5 * zg), p * (1 + 5 * zg), 25), 6)
        fine = fine[(fine >= f_lo) & (fine <= f_hi)]
        stepped_sine(ctl, fine, ns, survey, progress=lambda i, n, f: say("zoom", i, n, f))
    ctl.stop_signal()
    ctl.run_until(lambda c: not c.running, 10.0)
    n_coarse = len(coarse)
    coarse_h = np.array(survey.h[:n_coarse]).T
    try:
        lscf = lscf_check(coarse, coarse_h, peaks)
    except Exception as exc:  # noqa: BLE001 - a failed cross-check is reported, not fatal
        lscf = {"picks": [(math.nan, math.nan)] * len(peaks), "stabilisation": [],
                "error": str(exc)}
    fr, h = survey.arrays()
    modes: list[IdentifiedMode] = []
    for p in peaks:
        near = np.abs(fr - p) < 0.1 * p
        zg = half_power_damping(fr[near], np.sqrt(np.sum(np.abs(h[:, near]) ** 2, axis=0)))
        modes.append(identify_mode(fr, h, p, zg if math.isfinite(zg) and zg > 0 else 0.01))
    # tuned-sinusoidal dwells on the identified modes
    # dwells at 60 % of the envelope; the compensator may raise that back to the envelope
    # (at a resonance the structure's reaction moves the exciter's loop gain by > 10 %)
    dwell_share = 0.6
    rows = [(m.frequency_hz, dwell_share * envelope_amplitude(cfg, m.frequency_hz) * 1e3)
            for m in modes]
    plan_text = plan_from_table(rows, "hydromodal ema: tuned-sinusoidal dwells on the "
                                      "identified modes")
    slow = max(1.0 / (2 * math.pi * m.frequency_hz * m.damping_ratio) for m in modes)
    dcfg = dataclasses.replace(
        cfg, sequencer=dataclasses.replace(cfg.sequencer, settle_min_s=5 * slow,
                                           dwell_min_s=10.0),
        compensator=dataclasses.replace(cfg.compensator, ratio_min=0.5,
                                        ratio_max=1.0 / dwell_share))
    plan = parse_plan(plan_text, dcfg, "ema-dwell-plan.txt")
    ctl.cfg = dcfg
    ctl.cp[L.C_COMP_MIN] = dcfg.compensator.ratio_min
    ctl.cp[L.C_COMP_MAX] = dcfg.compensator.ratio_max
    by_index = {}

    def on_dwell(mode, data):
        fs = cfg.controller.rate_hz
        hk, fa = _window_frf(data, ns, fs, mode.frequency_hz)
        m = modes[mode.index - 1]
        k = int(np.argmax(np.abs(m.shape)))
        # displacement response = -accel / w^2: its phase relative to the force, with the
        # sign of this sensor's modal constant (phi_k phi_mount) removed
        ph = math.degrees(np.angle(-hk[k] * np.sign(m.modal_constants[k])))
        m.dwell_phase_deg = (ph + 180) % 360 - 180
        m.refined_frequency_hz = mode.frequency_hz * (
            1 + m.damping_ratio * math.radians(m.dwell_phase_deg + 90.0))
        m.dwell = {"force_n": fa, "accelerance": [complex(v) for v in hk]}
        by_index[mode.index] = data
        if recorder is not None:
            recorder.append(data)

    seq = Sequencer(ctl, compensate=True, on_dwell=on_dwell,
                    progress=lambda i, n, ph, info: say(f"dwell {ph}", i, n,
                                                        info.get("frequency_hz", 0.0)),
                    on_mode=(lambda r: recorder.add_mode(r.recorder_row())) if recorder else None)
    results = seq.run(plan)
    ctl.shutdown()
    if recorder is not None:
        recorder.add_events(ctl.events)
    shapes = np.array([m.shape for m in modes])
    mac_matrix = np.array([[mac(a, b) for b in shapes] for a in shapes]) if modes else \
        np.empty((0, 0))
    return {
        "structure": structure.name,
        "survey": survey,
        "peaks_hz": peaks,
        "modes": modes,
        "lscf": lscf,
        "dwell_results": [r.to_json() for r in results],
        "mac_matrix": mac_matrix,
        "plan_text": plan_text,
        "events": [e.to_json() for e in ctl.events],
        "simulated_s": ctl.time_s,
        "wall_s": time.perf_counter() - t_wall,
        "trips": [e.to_json() for e in ctl.events if e.trip],
    }


def compare_with_truth(result: dict, structure: Structure) -> list[dict]:
    """Each identified mode beside the nearest true mode."""
    truth = structure.shape_matrix()  # (S, R)
    rows = []
    for m in result["modes"]:
        r = int(np.argmin([abs(t.frequency_hz - m.frequency_hz) for t in structure.modes]))
        t = structure.modes[r]
        rows.append({
            "true_mode": t.name,
            "true_frequency_hz": t.frequency_hz,
            "frequency_error_pct": (m.frequency_hz - t.frequency_hz) / t.frequency_hz * 100,
            "true_damping_ratio": t.damping_ratio,
            "damping_error_pct": (m.damping_ratio - t.damping_ratio) / t.damping_ratio * 100,
            "mac": mac(m.shape, truth[:, r]),
        })
    return rows
