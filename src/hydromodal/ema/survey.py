"""Stepped-sine survey points and the survey container shared by every survey method.

A stepped-sine point: the running sine moves to ``f`` phase-continuously (or fades out
and in again for a big jump, or lowers its amplitude first so it never leaves the
envelope), waits for the settle time, then measures windows of whole cycles until two
consecutive windows agree to within ``tol`` or to within their noise.  The settle time is
given per point by the caller — the identified decay ``tau = 1 / (zeta omega)`` of the
nearest mode — instead of one rule for the whole range; after it, windows go on until
two consecutive ones agree within ``tol`` or within their noise.  What is left of the
transient then is estimated from the point's own decay (two successive window-to-window
changes give its ratio ``q``; the changes still to come sum to ``d q / (1 - q)``) and
counted in the point's uncertainty.  (Waiting until that remainder itself is below
``tol`` was tried: 3.7x the rig time on the footbridge for no better fit.)

The FRF of a point is sensor acceleration / load-cell force by sine correlation over the
window (``analysis.frf.fourier_coefficient``); its noise is the standard deviation of
that coefficient from the window's own residual (the samples left after removing the
fitted sinusoid and mean): ``E|n_c|^2 = 4 var_res / N`` (complex, as the
identification expects), combined with the estimated remainder of the transient (which
the residual cannot see).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from hydromodal.config import RigConfig
from hydromodal.control.params import Signal
from hydromodal.rig.base import Block, extra_rows


@dataclass
class Survey:
    """FRF points of all survey stages: ``h[j]`` is (S,) at ``freqs[j]``."""

    freqs: list[float] = field(default_factory=list)
    h: list[np.ndarray] = field(default_factory=list)
    noise: list[np.ndarray] = field(default_factory=list)
    force_n: list[float] = field(default_factory=list)
    quality: list[float] = field(default_factory=list)
    settle_s: list[float] = field(default_factory=list)
    source: list[str] = field(default_factory=list)
    stages: list[dict] = field(default_factory=list)
    #: the rig's input delay of each extra row [s] (force, then each sensor:
    #: ``Rig.input_delay_s``, e.g. an NI 9234's 38.4 / fs + 3 us); :meth:`add` takes its
    #: phase out of every point: H = Y / F with Y late by d_k and F by d_0
    input_delay_s: tuple[float, ...] = ()

    def delay_correction(self, f: float) -> np.ndarray | float:
        """What an FRF (S,) at ``f`` is multiplied by to take the acquisition's input
        delays out of its phase (each sensor's delay less the force channel's; 1 when
        the rig has none)."""
        if not any(self.input_delay_s):
            return 1.0
        d = np.asarray(self.input_delay_s, float)
        return np.exp(2j * math.pi * f * (d[1:] - d[0]))

    def add(self, f: float, h: np.ndarray, noise: np.ndarray, force: float, quality: float,
            settle: float, source: str) -> None:
        self.freqs.append(float(f))
        self.h.append(np.asarray(h, complex) * self.delay_correction(f))
        self.noise.append(np.asarray(noise, float))
        self.force_n.append(float(force))
        self.quality.append(float(quality))
        self.settle_s.append(float(settle))
        self.source.append(source)

    def kept(self) -> np.ndarray:
        """Indices of the points :meth:`arrays` returns, in frequency order.

        A frequency measured twice (a zoom on a multisine line) keeps the point with the
        lower noise.
        """
        f = np.asarray(self.freqs)
        order = np.lexsort((np.array([float(np.max(n)) for n in self.noise]), f))
        keep = [order[0]] if order.size else []
        for j in order[1:]:
            if abs(f[j] - f[keep[-1]]) > 1e-9 * max(1.0, f[j]):
                keep.append(j)
        return np.array(keep, int)

    def arrays(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(freqs (F,), H (S, F), noise (S, F))`` sorted by frequency (see :meth:`kept`)."""
        keep = self.kept()
        f = np.asarray(self.freqs)
        return f[keep], np.array(self.h)[keep].T, np.array(self.noise)[keep].T

    def rig_time_s(self) -> float:
        return float(sum(s["rig_time_s"] for s in self.stages))


def rig_limits(cfg: RigConfig) -> tuple[float, float, float]:
    """(displacement, velocity, acceleration) peaks the survey may use [SI].

    The same envelope the stepped sine and the plans use (Table 2.3): 95 % of the usable
    half stroke, the critical speed over sqrt(3) (eq. 2.19's margin), the maximum
    acceleration of ``limits``.
    """
    return (0.95 * cfg.usable_half_stroke_m, 0.95 * cfg.critical_speed_m_s / math.sqrt(3),
            cfg.limits.max_acceleration_m_s2)


def envelope_amplitude(cfg: RigConfig, f: float) -> float:
    """Largest exciter amplitude [m] of a sine at ``f`` inside :func:`rig_limits`."""
    x_lim, v_lim, a_lim = rig_limits(cfg)
    w = 2 * math.pi * f
    return min(x_lim, v_lim / w, a_lim / w**2)


def window_phasors(seg: Block, ns: int, fs: float, f: float
                   ) -> tuple[np.ndarray, np.ndarray]:
    """Complex amplitude phasors ``(1 + S,)`` of force and accelerations over one window
    (``y = Re(c e^{j w t})``, least squares with a mean) and their standard deviations
    from the window's residual (complex: ``E|n|^2 = 4 var / N``)."""
    n = seg.shape[1]
    t = np.arange(n) / fs
    basis = np.column_stack([np.cos(2 * math.pi * f * t), np.sin(2 * math.pi * f * t),
                             np.ones(n)])
    ys = extra_rows(seg)[:1 + ns].T
    coef, *_ = np.linalg.lstsq(basis, ys, rcond=None)
    res = ys - basis @ coef
    var = np.sum(res**2, axis=0) / max(n - 3, 1)
    return coef[0] - 1j * coef[1], np.sqrt(4.0 * var / n)


def window_frf(data: np.ndarray, ns: int, fs: float, f: float
               ) -> tuple[np.ndarray, np.ndarray, float]:
    """FRF (S,), its noise (S,) and the force amplitude of one window of whole cycles."""
    c, sig_c = window_phasors(data, ns, fs, f)
    force = c[0]
    h = c[1:] / force
    noise = np.sqrt(sig_c[1:] ** 2 + (np.abs(h) * sig_c[0]) ** 2) / abs(force)
    return h, noise, float(abs(force))


def stepped_sine(ctl, freqs, n_sensors: int, survey: Survey, settle_s: Callable[[float], float],
                 tol: float = 0.003, max_settle_s: float = 180.0, amplitude_share: float = 1.0,
                 progress=None, source: str = "stepped") -> None:
    """Step the running sine through ``freqs`` (phase-continuous), one FRF point each."""
    cfg, fs = ctl.cfg, ctl.cfg.controller.rate_hz
    for n, f in enumerate(freqs):
        amp = amplitude_share * envelope_amplitude(cfg, f)
        cur_f, cur_a = ctl.signal_frequency_hz, ctl.signal_amplitude_m
        if ctl.running and (abs(f - cur_f) > 0.1 * cur_f):
            ctl.stop_signal()  # a big jump: fade out over whole cycles, start again
            ctl.run_until(lambda c: not c.running, 30.0)
        elif ctl.running and amp < cur_a:
            ctl.set_signal(Signal("sine", amp, cur_f))  # amplitude first, then frequency
            ctl.advance(1.5 / cur_f)
        ctl.set_signal(Signal("sine", amp, float(f)))
        if not ctl.running:
            ctl.start_signal()
            ctl.run_until(lambda c: c.signal_at_full_amplitude, 30.0)
        t0 = ctl.time_s
        wait = min(settle_s(f), max_settle_s)
        if wait > 0:
            ctl.advance(wait)
        cycles = max(2, math.ceil(0.5 * f))
        win = cycles / f
        prev, d_prev, rel, tail = None, None, math.inf, None
        while True:
            ctl.start_capture()
            ctl.advance(win + 2 * ctl.block_ticks * ctl.dt)
            data = ctl.stop_capture()
            if ctl.tripped:
                raise RuntimeError(f"the rig tripped during the survey at {f:g} Hz: "
                                   f"{ctl.tripped}")
            h, noise, fa = window_frf(data, n_sensors, fs, f)
            elapsed = ctl.time_s - t0
            if prev is not None:
                d = np.abs(h - prev)
                rel = float(np.max(d) / np.max(np.abs(h)))
                # the transient decays geometrically from window to window: its ratio q
                # from two successive changes, and what is still left of it, the sum of
                # the changes to come (d q / (1 - q)) -- the point's settling error
                if d_prev is not None:
                    q = np.clip(d / np.maximum(d_prev, 1e-300), 0.0, 0.95)
                    tail = d * q / (1.0 - q)
                else:
                    tail = d
                within_noise = bool(np.all(d < 3.0 * math.sqrt(2.0) * noise))
                if rel < tol or within_noise or elapsed >= max_settle_s:
                    break
                d_prev = d
            prev = h
        # what is left of the transient is part of the point's uncertainty
        if tail is not None:
            noise = np.sqrt(noise**2 + tail**2)
        survey.add(f, h, noise, fa, rel, elapsed, source)
        if progress:
            progress(n + 1, len(freqs), f)


def coarse_grid(f_lo: float, f_hi: float, rel_step: float) -> np.ndarray:
    """Geometric grid: a constant relative spacing (constant points per bandwidth)."""
    n = max(2, math.ceil(math.log(f_hi / f_lo) / math.log1p(rel_step)) + 1)
    return np.round(np.geomspace(f_lo, f_hi, n), 6)
