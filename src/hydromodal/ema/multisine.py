"""Broadband survey: a periodic multisine through the position controller.

The exciter plays one period of a multisine position reference again and again (the
generator's ``"wave"`` signal); once the structure's transient has died, every period
gives the FRF at every excited line at once.  This is the standard periodic-excitation
FRF measurement (Pintelon & Schoukens, *System Identification*, ch. 2-3):

* **odd-bin design** — with ``M`` samples per period the DFT bins are ``k / T``; only
  every other bin is excited (line spacing ``2 / T``), so the bins in between carry
  only noise and transient leakage: the survey sees its own noise floor;
* **shaped to the envelope** — line amplitudes give a flat *acceleration* spectrum where
  acceleration limits the exciter and fall as ``1/ω`` / stay flat where the critical
  speed / the stroke do; Schroeder phases keep the crest factor low; the whole
  waveform is then scaled so that its peak displacement, velocity and acceleration
  (computed over the period, not estimated) stay within ``margin`` of the rig's limits;
* **transient, then average** — periods are discarded until two consecutive periods
  agree to within their noise, so the settle time follows the structure's own decay
  rather than a fixed rule; then ``H1 = Σ Y F* / Σ |F|²`` over the averaged periods,
  with the noise of ``H`` from the unexcited bins (the noise floor each channel shows,
  smoothed over neighbouring bins, divided by the force at the line).

The FFT is numpy's; what is hand-written is the design and the stopping rule, which no
library here offers for a position-controlled exciter.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from hydromodal.config import RigConfig
from hydromodal.control.params import Signal
from hydromodal.ema.survey import rig_limits
from hydromodal.rig.base import extra_rows


@dataclass
class MultisineDesign:
    """One period of a multisine position reference."""

    fs: float  #: tick rate [Hz]
    samples: int  #: samples per period (M)
    bins: np.ndarray  #: excited DFT bins (odd)
    amplitudes_m: np.ndarray  #: displacement amplitude per line [m]
    waveform: np.ndarray  #: one period, normalised to a peak of 1
    peak_m: float  #: peak displacement [m]
    peak_velocity_m_s: float
    peak_acceleration_m_s2: float

    @property
    def period_s(self) -> float:
        return self.samples / self.fs

    @property
    def lines_hz(self) -> np.ndarray:
        return self.bins * self.fs / self.samples

    @property
    def line_spacing_hz(self) -> float:
        return 2.0 * self.fs / self.samples

    @property
    def crest_factor(self) -> float:
        """Peak over rms of the acceleration (what the rig's limit sees)."""
        return self.peak_acceleration_m_s2 / math.sqrt(
            0.5 * float(np.sum((self.amplitudes_m * (2 * math.pi * self.lines_hz) ** 2) ** 2)))


def design_multisine(cfg: RigConfig, f_lo: float, f_hi: float, line_spacing_hz: float,
                     margin: float = 0.7, band_weights=None) -> MultisineDesign:
    """Odd-bin multisine over ``[f_lo, f_hi]`` with lines ``line_spacing_hz`` apart.

    Parameters
    ----------
    band_weights
        Optional callable ``w(f) -> float`` multiplying the line amplitudes (e.g. more
        force where a zoom is needed); the envelope scaling is applied afterwards.
    """
    fs = cfg.controller.rate_hz
    if not (0 < f_lo < f_hi) or not line_spacing_hz > 0:
        raise ValueError("need 0 < f_lo < f_hi and a positive line spacing")
    samples = int(round(2.0 * fs / line_spacing_hz))
    samples += samples % 2
    df_bin = fs / samples
    k_lo = max(1, math.ceil(f_lo / df_bin - 1e-9))
    k_hi = math.floor(f_hi / df_bin + 1e-9)
    bins = np.arange(k_lo + (1 - k_lo % 2), k_hi + 1, 2)
    if bins.size == 0:
        raise ValueError("no line inside the range: make the spacing smaller")
    f = bins * df_bin
    w = 2 * math.pi * f
    x_lim, v_lim, a_lim = rig_limits(cfg)
    # per-line envelope of a single sine, then a flat-acceleration shape inside it
    amp = np.minimum.reduce([np.full_like(w, x_lim), v_lim / w, a_lim / w**2])
    if band_weights is not None:
        amp = amp * np.array([float(band_weights(fi)) for fi in f])
    n = bins.size
    phases = -math.pi * np.arange(n) * (np.arange(n) + 1) / n  # Schroeder
    spec = np.zeros(samples // 2 + 1, complex)
    spec[bins] = amp * np.exp(1j * phases) * samples / 2
    x = np.fft.irfft(spec, samples)
    v = np.fft.irfft(spec * 1j * 2 * math.pi * np.arange(spec.size) * df_bin, samples)
    a = np.fft.irfft(-spec * (2 * math.pi * np.arange(spec.size) * df_bin) ** 2, samples)
    px, pv, pa = (float(np.max(np.abs(s))) for s in (x, v, a))
    scale = margin * min(x_lim / px, v_lim / pv, a_lim / pa)
    peak = float(np.max(np.abs(x)))
    return MultisineDesign(fs, samples, bins, amp * scale, x / peak, px * scale, pv * scale,
                           pa * scale)


@dataclass
class MultisineSurvey:
    """FRFs of a multisine survey on its uniform line grid."""

    freqs: np.ndarray  #: excited lines [Hz]
    h: np.ndarray  #: (S, F) accelerance, H1 over the averaged periods
    noise: np.ndarray  #: (S, F) standard deviation of ``h``
    force_n: np.ndarray  #: force amplitude per line [N]
    coherence: np.ndarray  #: (S, F) from the averaged periods
    noise_floor: np.ndarray  #: (S,) acceleration noise per unexcited bin, [m/s^2]
    periods_discarded: int
    periods_averaged: int
    rig_time_s: float
    design: MultisineDesign
    transient_ratio: list[float] = field(default_factory=list)
    #: (P, F) force and (P, S, F) acceleration coefficients of the averaged periods, in
    #: time order (the drift check compares their halves)
    period_force: np.ndarray | None = None
    period_acc: np.ndarray | None = None
    #: rig time [s] at the middle of each averaged period, from the survey's start
    period_t_s: np.ndarray | None = None
    #: per channel: what the sensor checks look at (:class:`ChannelStats`)
    channels: ChannelStats | None = None
    #: the unexcited bins between the lines [Hz] and their (P, S, N) coefficients in
    #: the averaged periods: the noise as it is, correlated across channels or not
    noise_bins_hz: np.ndarray | None = None
    period_noise: np.ndarray | None = None


@dataclass
class ChannelStats:
    """What each accelerometer channel did over the survey (sensor sanity, before the fit).

    ``peak`` is the largest |sample| [m/s^2]; ``flat_share`` the share of samples within
    0.2 % of that peak, counted in the periods whose own peak reaches it (a clipped
    channel sits there period after period; a multisine response or noise almost never
    does); ``hum`` the largest mains line (50 or 60 Hz and its
    harmonics up to 180 Hz, below Nyquist) over the median of the bins around it;
    ``hum_m_s2`` that line's amplitude; ``rms`` the channel's rms; ``std_zero`` whether
    the channel never moved (a flat zero).
    """

    peak: np.ndarray
    flat_share: np.ndarray
    hum: np.ndarray
    hum_m_s2: np.ndarray
    rms: np.ndarray
    std_zero: np.ndarray


MAINS_HZ = (50.0, 60.0, 100.0, 120.0, 150.0, 180.0)


class ChannelMonitor:
    """Accumulates :class:`ChannelStats` period by period (no samples kept)."""

    def __init__(self, n_sensors: int, df_bin: float, fs: float) -> None:
        self.peak = np.zeros(n_sensors)
        self.block_peak: list[np.ndarray] = []
        self.block_near: list[np.ndarray] = []
        self.sq = np.zeros(n_sensors)
        self.moved = np.zeros(n_sensors, bool)
        self.n = 0
        self.lines = [(fm, int(round(fm / df_bin))) for fm in MAINS_HZ if fm < 0.45 * fs]
        self.amp: dict[float, np.ndarray] = {}
        self.periods = 0

    def add(self, y: np.ndarray, spectrum: np.ndarray, rows: slice | None = None) -> None:
        """One period: samples ``y`` (S, n) and their amplitude DFT (S, n/2 + 1).

        ``rows``: these are only the channels ``rows`` of the period (a period is given
        in groups of channels, the first group starting at 0, so that its samples and
        spectra need not exist for every channel at once)."""
        ns = self.peak.size
        r = slice(0, ns) if rows is None else rows
        if r.start in (None, 0):  # a new period
            self.block_peak.append(np.zeros(ns))
            self.block_near.append(np.zeros(ns))
            self.n += y.shape[1]
            self.periods += 1
        a = np.abs(y)
        bp = np.max(a, axis=1)
        self.peak[r] = np.maximum(self.peak[r], bp)
        self.block_peak[-1][r] = bp
        self.block_near[-1][r] = np.sum(a >= 0.998 * bp[:, None], axis=1) * (bp > 0)
        self.sq[r] += np.sum(y**2, axis=1)
        self.moved[r] |= np.ptp(y, axis=1) > 0
        for fm, k in self.lines:
            if k + 61 < spectrum.shape[1]:
                if fm not in self.amp:
                    self.amp[fm] = np.zeros((ns, 121))
                self.amp[fm][r] += np.abs(spectrum[:, k - 60:k + 61])

    def stats(self) -> ChannelStats:
        ns = self.peak.size
        hum, hum_a = np.zeros(ns), np.zeros(ns)
        for seg in self.amp.values():
            seg = seg / max(self.periods, 1)
            floor = np.median(np.hstack([seg[:, :55], seg[:, 66:]]), axis=1)
            line = np.max(seg[:, 58:63], axis=1)
            r = line / np.maximum(floor, 1e-300)
            better = r > hum
            hum = np.where(better, r, hum)
            hum_a = np.where(better, line, hum_a)
        # samples at the channel's own top level, counted in the periods that reach it: a
        # clipped channel hits the same level period after period, a free response's
        # largest peak is one period's
        if self.block_peak:
            bp, bn = np.array(self.block_peak), np.array(self.block_near)
            near = np.sum(bn * (bp >= 0.998 * self.peak[None, :]), axis=0)
        else:
            near = np.zeros(ns)
        return ChannelStats(self.peak, near / max(self.n, 1), hum, hum_a,
                            np.sqrt(self.sq / max(self.n, 1)), ~self.moved)


#: channels transformed at once: bounds the float64 samples and complex spectra of a
#: period that exist together (a 100 s period at 5 kHz: 4 MB x 2.5 per channel)
FFT_GROUP = 16


def run_multisine(ctl, design: MultisineDesign, n_sensors: int, min_average: int = 3,
                  max_periods: int = 40, max_time_s: float = 1500.0,
                  enough=None) -> MultisineSurvey:
    """Play ``design`` on a running controller (CONTROL, valve and manifold on).

    Periods are discarded while the difference between consecutive periods is still
    falling faster than the noise allows (a decaying transient), then ``min_average``
    or more periods are averaged.

    ``enough`` (optional): called with the survey of the periods averaged so far once
    ``min_average`` are in; averaging goes on (within ``max_periods`` and
    ``max_time_s``) until it returns True -- the EMA's uncertainty target under the
    ambient load the survey meets.

    Memory (issue 24: 500 sensors took 12.3 GB): one period of the force and the
    accelerations is held, float32 (the 24-bit acquisition's own resolution), filled in
    place from the controller's blocks a second at a time; its spectra are taken
    :data:`FFT_GROUP` channels at a time and only the excited and unexcited bins the
    FRF and its noise use are kept per period (the channel monitor takes what it needs
    from each group first).  :func:`period_buffer_bytes` is that buffer's size.
    """
    m, t0 = design.samples, ctl.time_s
    ctl.set_signal(Signal("wave", design.peak_m, design.fs / m, waveform=design.waveform))
    ctl.start_signal()
    # the fade-in (``generator.fade_cycles`` seconds for a wave): the first period used
    # starts after it, on a period boundary of the generator
    fade_s = ctl.cfg.generator.fade_cycles
    ctl.advance(math.ceil((fade_s + 0.05) / design.period_s) * design.period_s)
    bins = design.bins
    odd_noise = np.setdiff1d(np.arange(max(1, bins[0] - 1), bins[-1] + 2, 2), bins)
    keep = np.union1d(bins, odd_noise)  # the bins kept of each period's spectra
    sel = (np.searchsorted(keep, bins), np.searchsorted(keep, odd_noise))
    f_list, y_list, ratio = [], [], []
    steady_from = None
    period = np.empty((1 + n_sensors, m), np.float32)
    filled = 0
    t_mid: list[float] = []
    monitor = ChannelMonitor(n_sensors, design.fs / m, design.fs)
    block_s = ctl.block_ticks * ctl.dt
    per_advance = max(1, math.ceil(design.period_s / block_s - 1e-9))
    group = max(1, min(per_advance, math.ceil(1.0 / block_s)))

    def take_period(left: int) -> None:
        fk = np.fft.rfft(period[0].astype(float)) * (2.0 / m)
        yk = np.empty((n_sensors, keep.size), complex)
        for a in range(0, n_sensors, FFT_GROUP):
            rows = slice(a, min(a + FFT_GROUP, n_sensors))
            y = period[1 + rows.start:1 + rows.stop].astype(float)
            sp = np.fft.rfft(y, axis=1) * (2.0 / m)
            monitor.add(y, sp, rows)
            yk[rows] = sp[:, keep]
        f_list.append(fk[keep])
        y_list.append(yk)
        t_mid.append(ctl.time_s - t0 - (left + 0.5 * m) / design.fs)

    while len(f_list) < max_periods and ctl.time_s - t0 < max_time_s:
        done = 0
        while done < per_advance:
            g = min(group, per_advance - done)
            ctl.start_capture()
            ctl.advance(g * block_s)
            blk = ctl.stop_capture()
            done += g
            if ctl.tripped:
                raise RuntimeError("the rig tripped during the multisine survey: "
                                   f"{ctl.tripped}")
            x = extra_rows(blk)[:1 + n_sensors]  # force, then the accelerometers
            i = 0
            while i < x.shape[1]:
                n = min(m - filled, x.shape[1] - i)
                period[:, filled:filled + n] = x[:, i:i + n]
                filled += n
                i += n
                if filled == m:
                    take_period(x.shape[1] - i)
                    filled = 0
        p = len(f_list)
        if p < 2:
            continue
        # transient test: change between the last two periods at the lines, against
        # the noise seen in the unexcited bins of the same periods (x sqrt(2))
        y1, y0 = y_list[-1], y_list[-2]
        d = np.sum(np.abs(y1[:, sel[0]] - y0[:, sel[0]]) ** 2)
        nz = np.sum(np.abs(y1[:, sel[1]]) ** 2 + np.abs(y0[:, sel[1]]) ** 2) / \
            max(odd_noise.size, 1) * bins.size
        ratio.append(float(d / max(nz, 1e-300)))
        if steady_from is None and ratio[-1] < 2.0:
            steady_from = p - 2
        if steady_from is not None and p - steady_from >= min_average and (
                enough is None or enough(_average(f_list, y_list, steady_from, bins,
                                                  odd_noise, n_sensors, design, ratio,
                                                  ctl.time_s - t0, t_mid, sel))):
            break
    if steady_from is None:
        steady_from = max(0, len(f_list) - min_average)
    ctl.stop_signal()
    ctl.run_until(lambda c: not c.running, 30.0)
    out = _average(f_list, y_list, steady_from, bins, odd_noise, n_sensors, design, ratio,
                   ctl.time_s - t0, t_mid, sel)
    out.channels = monitor.stats()
    return out


def period_buffer_bytes(design: MultisineDesign, n_sensors: int) -> int:
    """Bytes :func:`run_multisine` holds for one period of force and accelerations."""
    return 4 * (1 + n_sensors) * design.samples


def _average(f_list, y_list, steady_from, bins, odd_noise, n_sensors, design, ratio,
             rig_time_s, t_mid, sel=None) -> MultisineSurvey:
    """FRF, noise and coherence over the periods from ``steady_from`` on.

    The FRF is the ratio of the averaged spectra ``mean(Y) / mean(F)`` (the periodic
    excitation's errors-in-variables estimator, Pintelon & Schoukens ch. 2), not
    H1 = ``sum Y F* / sum |F|^2``: on a structure under ambient load the load cell also
    measures the exciter riding on the ambient motion, a force noise correlated with the
    response noise, which biases H1 by their cross-spectrum whatever the number of
    periods; averaging the spectra first divides that bias by the periods averaged.
    """
    # ``sel``: where ``bins`` and ``odd_noise`` sit in the spectra kept of each period
    # (:func:`run_multisine` keeps only those bins); None: whole spectra
    pb, pn = (bins, odd_noise) if sel is None else sel
    fall = np.array(f_list[steady_from:])
    fa = fall[:, pb]  # (P, F)
    fn = fall[:, pn]  # (P, N): force noise in the unexcited bins
    ya = np.array([y[:, pb] for y in y_list[steady_from:]])  # (P, S, F)
    p_avg = fa.shape[0]
    sff = np.sum(np.abs(fa) ** 2, axis=0)
    syf = np.sum(ya * np.conj(fa)[:, None, :], axis=0)
    h = np.mean(ya, axis=0) / np.mean(fa, axis=0)[None, :]
    syy = np.sum(np.abs(ya) ** 2, axis=0)
    coh = np.abs(syf) ** 2 / np.maximum(sff * syy, 1e-300)
    # noise of H from the unexcited (even) bins of the averaged periods: per channel the
    # acceleration noise per bin, averaged over the periods and over +-25 neighbouring
    # bins (hundreds of degrees of freedom, where the period scatter of 3 periods has 4
    # per line), at the line's frequency, divided by the force there and by sqrt(P)
    yn = np.array([y[:, pn] for y in y_list[steady_from:]])  # (P, S, N)
    if odd_noise.size:
        # the output noise less what the force noise explains there (Y - H F at the
        # unexcited bins, H interpolated between the lines): the error of mean(Y)/mean(F)
        hn = np.array([np.interp(odd_noise, bins, h[k].real) + 1j * np.interp(
            odd_noise, bins, h[k].imag) for k in range(n_sensors)])
        yn = yn - hn[None, :, :] * fn[:, None, :]
        pn = np.mean(np.abs(yn) ** 2, axis=0)  # (S, N)
        # +-25 bins, or +-2 where the floor has a peak (an ambient load's response at
        # a mode is as narrow as the mode: the wide mean would hide it)
        pn = np.maximum(_running_mean(pn, 51), _running_mean(pn, 5))
        var_y = np.array([np.interp(bins, odd_noise, pn[k]) for k in range(n_sensors)])
        noise = np.sqrt(var_y / p_avg) / np.abs(fa).mean(axis=0)
        floor = np.sqrt(np.mean(np.abs(yn) ** 2, axis=(0, 2)))
    else:
        hp = ya / fa[:, None, :]
        var = np.sum(np.abs(hp - h) ** 2, axis=0) / max(p_avg - 1, 1) / p_avg
        noise = np.sqrt(var)
        floor = np.zeros(n_sensors)
    return MultisineSurvey(design.lines_hz, h, noise, np.abs(fa).mean(axis=0), coh, floor,
                           steady_from, p_avg, rig_time_s, design, list(ratio), fa, ya,
                           np.array(t_mid[steady_from:]), None,
                           odd_noise * design.fs / design.samples, yn)


def _running_mean(v: np.ndarray, width: int) -> np.ndarray:
    """Centred running mean along the last axis (shorter windows at the ends)."""
    from scipy.ndimage import uniform_filter1d

    return uniform_filter1d(v, size=min(width, v.shape[-1]), axis=-1, mode="nearest")
