"""What the automatic EMA checks before and after the fit in field conditions.

A real structure is driven by wind, traffic and people as well as by the exciter, its
modes move with amplitude and drift with temperature, and its sensors fail.  Each check
here looks at what the test measured (never at the twin's truth) and returns
:class:`Flag` objects that the report, ``--json`` and ``ema.h5`` carry
(docs/model-notes.md §30):

* **sensors, before the fit** (:func:`sensor_flags`): a dead channel (it never moved,
  or it shows neither coherence with the force nor a level of its own), a clipped one
  (flat tops at its peak, or its declared range reached), mains hum;
* **sensors, after the fit** (:func:`shape_flags`): against the structure file's model
  shapes (the pre-test model), a sensor whose sign is opposite in every well-paired mode
  (polarity) or whose scale is off (sensitivity); the driving point's modal constants
  must be positive (:func:`driving_point_flags`);
* **ambient** (:func:`ambient_flags`): the response measured at rest and in the
  survey's unexcited bins against the exciter's response;
* **time variance** (:func:`drift_flags`): the survey's averaged periods split in two
  halves, identified apart; a frequency or damping change beyond its uncertainty is
  a drift, extrapolated to the whole test;
* **linearity** (:func:`dwell_pole`, :func:`linearity_flags`): each tuned dwell is a
  second, much larger response of its mode; the mode's pole at the dwell amplitude is
  solved from the dwell's FRF (the other modes and residual terms of the fit taken
  out) and compared with the survey's; with a second force level
  (``--linearity-budget``) the two dwells' poles are compared too (model-notes §43);
* **uncertainty** (:func:`widen`): what drift and amplitude dependence do to an
  estimate is added to its standard deviation, so the interval means what it says.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from hydromodal.analysis.modal import FitMode, ModalFit, lsfd

#: every kind of flag the EMA raises
FLAG_KINDS = ("sensor-dead", "sensor-clipped", "sensor-hum", "sensor-polarity",
              "sensor-sensitivity", "ambient", "sigma-target", "drift",
              "amplitude-dependent")
#: flags that take a sensor out of the fit
EXCLUDING = ("sensor-dead", "sensor-clipped")


@dataclass
class Flag:
    """One finding: ``kind`` of :data:`FLAG_KINDS`, about ``subject`` (a sensor name or
    ``"mode N"``), in words, with the figure it rests on."""

    kind: str
    subject: str
    message: str
    value: float = math.nan

    def to_json(self) -> dict:
        return {"kind": self.kind, "subject": self.subject, "message": self.message,
                "value": None if not math.isfinite(self.value) else float(self.value)}


# ---- sensors --------------------------------------------------------------------------
#: a channel is clipped when this share of its samples sits within 0.2 % of its peak in
#: the periods that reach it (a free response: 1e-5 to 1e-4; a clipped one up to tens of
#: per cent)
CLIP_SHARE = 1e-3
#: mains hum: the line's amplitude over the median of the bins around it, and over the
#: median channel's such ratio (the exciter's own distortion reaches 50 Hz on every
#: channel alike; hum picked up by a cable is one channel's)
HUM_RATIO = 30.0


#: a channel's samples within this share of its peak count as its flat top in a dwell
FLAT_TOP_REL = 1e-4
#: a sine reaches within 1e-4 of its peak 0.45 % of the time (noise: less); a clipped one
#: stays at its clip level for tens of per cent of the time
DWELL_CLIP_SHARE = 0.05


def flat_top_share(acc: np.ndarray) -> np.ndarray:
    """``(S,)`` share of each row's samples within :data:`FLAT_TOP_REL` of its peak
    magnitude (a sine dwell's test for clipping: an ADC or a sensor at its range holds
    one value)."""
    a = np.abs(np.asarray(acc, float))
    peak = a.max(axis=1, keepdims=True)
    return np.mean(a >= peak * (1 - FLAT_TOP_REL), axis=1) * (peak[:, 0] > 0)


def dwell_clip_flags(names: list[str], dwells: list[dict], already: set[str]
                     ) -> list[Flag]:
    """Sensors that clipped during a tuned dwell (the survey's lines are far smaller than
    a dwell's sine, so a range reached only there shows only there)."""
    worst: dict[str, tuple[float, int, float]] = {}
    for i, d in enumerate(dwells):
        for k, share in enumerate(d.get("flat_top_share") or []):
            n = names[k]
            if share >= DWELL_CLIP_SHARE and n not in already and share > worst.get(
                    n, (0.0,))[0]:
                worst[n] = (float(share), i, float(d["peak_m_s2"][k]))
    return [Flag("sensor-clipped", n, f"sensor {n}: clipped during the dwell on mode "
                 f"{i + 1}, {100 * sh:.0f} % of its samples at its peak {pk:.3g} m/s²: its "
                 "dwell values are left out of the dwell checks; check its range", sh)
            for n, (sh, i, pk) in worst.items()]


def line_snr(survey) -> np.ndarray:
    """(S,) mean power at the excited lines over the mean power in the unexcited bins."""
    if survey.period_acc is None or survey.period_noise is None or \
            survey.period_noise.size == 0:
        return np.full(survey.h.shape[0], np.inf)
    sig = np.mean(np.abs(survey.period_acc) ** 2, axis=(0, 2))
    noi = np.mean(np.abs(survey.period_noise) ** 2, axis=(0, 2))
    return sig / np.maximum(noi, 1e-300)


def sensor_flags(names: list[str], ranges_m_s2: list[float], stats,
                 snr: np.ndarray | None = None, noise_rms: list[float] | None = None,
                 ) -> list[Flag]:
    """Dead, clipped and hum-laden channels from the survey's :class:`ChannelStats`.

    A channel is dead when it never moved, when its rms is within 3x of its own
    electrical noise (``noise_rms``: the declared noise density over the recorded band;
    a live accelerometer on a structure shows the ambient response above it) and its
    excited lines do not stand 2x above its unexcited bins (a live sensor near a node,
    or a noisy one, still carries the exciter's lines: 2 of 42 field structures had
    such a sensor called dead), or when
    its excited lines stand less than 1.5x above its unexcited bins (``snr``,
    :func:`line_snr`) and its rms is below a tenth of the median channel's (it shows
    neither the exciter nor the ambient response the others see).  (The coherence of
    three averaged periods is no test: pure noise reaches 0.8 on 5 % of the lines.)
    """
    out: list[Flag] = []
    rms = np.asarray(stats.rms, float)
    med = float(np.median(rms)) if rms.size else 0.0
    snr = np.full(len(names), np.inf) if snr is None else np.asarray(snr)
    for k, name in enumerate(names):
        own = noise_rms[k] if noise_rms is not None else 0.0
        if stats.std_zero[k]:
            out.append(Flag("sensor-dead", name, f"sensor {name}: the channel never moved "
                            "(a flat line): a broken cable or a dead sensor", 0.0))
        elif own > 0 and rms[k] <= 3 * own and not (math.isfinite(snr[k])
                                                    and snr[k] >= 2.0):
            out.append(Flag("sensor-dead", name, f"sensor {name}: an rms of {rms[k]:.2g} "
                            f"m/s², its own electrical noise ({own:.2g}): it measures "
                            "nothing of the structure (signal lost, cable broken?)",
                            float(rms[k] / own)))
        elif snr[k] < 1.5 and rms[k] < 0.1 * med:
            out.append(Flag("sensor-dead", name, f"sensor {name}: its excited lines stand "
                            f"only {snr[k]:.2f}x above its noise bins and its rms "
                            f"{rms[k]:.2g} m/s² is below a tenth of the median channel's "
                            f"({med:.2g}): dead or disconnected",
                            float(rms[k] / max(med, 1e-300))))
        if stats.flat_share[k] > CLIP_SHARE or stats.peak[k] >= 0.99 * ranges_m_s2[k]:
            out.append(Flag("sensor-clipped", name, f"sensor {name}: clipped "
                            f"({100 * stats.flat_share[k]:.2g} % of the samples at its peak "
                            f"{stats.peak[k]:.3g} m/s², declared range "
                            f"{ranges_m_s2[k]:g} m/s²)", float(stats.peak[k])))
        if stats.hum[k] > HUM_RATIO and stats.hum[k] > 5 * float(np.median(stats.hum)):
            out.append(Flag("sensor-hum", name, f"sensor {name}: mains hum, a line "
                            f"{stats.hum[k]:.0f}x its neighbouring bins "
                            f"({stats.hum_m_s2[k]:.2g} m/s²)", float(stats.hum[k])))
    return out


#: the least modal phase collinearity of a "medium" mode whose shape may accuse a sensor
SHAPE_MPC_MIN = 0.9
#: the model shape's least share of its largest at a sensor whose sign is judged (its
#: amplitude only where it is at least 30 %)
SIGN_SHARE = 0.1


def shape_flags(modes: list[FitMode], structure, keep: list[int]) -> list[Flag]:
    """Polarity and sensitivity suspects from the model shapes of the structure file.

    ``modes`` are the fit's, over the sensors ``keep`` (indices into the file's).

    Each identified mode is paired with the model mode nearest in frequency (within
    15 %, one to one: a bad sensor spoils a MAC, not a frequency).  Its scale to the
    model is the median, over the sensors where the model shape is at least 30 % of
    its largest, of the ratio identified / model -- robust to a bad sensor or two among
    three or more.  A sensor whose ratio to that scale is negative in every paired mode
    where it is large -- or in every one where the model is at least
    :data:`SIGN_SHARE` of its largest -- is polarity-suspect; one whose ratio is off by
    more than 25 % (median over the modes where it is large) is sensitivity-suspect.
    Needs two such modes for a sensor (one mode cannot tell a sensor's fault from the
    mode's own shape).  The amplitude is judged on the "high" modes; the sign on those
    and on the "medium" ones whose shape is real (MPC at least :data:`SHAPE_MPC_MIN`),
    paired after them, where the sensor's median ratio is at least 0.1.
    """
    names = [structure.sensor_names[k] for k in keep]
    model = structure.shape_matrix()[keep]  # (S, R)
    mf = np.array([m.frequency_hz for m in structure.modes])
    used: set[int] = set()
    ratios: list[list[float]] = [[] for _ in names]
    signs: list[list[float]] = [[] for _ in names]  # where the model is >= 10 % of its max
    # "high" modes pair first; a "medium" one only with a real, clean shape (MPC at
    # least SHAPE_MPC_MIN): a flipped sensor large in one high mode only is otherwise
    # never accused (model-notes §43); a barely determined shape accuses no sensor
    for m in sorted(modes, key=lambda m: m.confidence != "high"):
        if m.confidence == "low" or (m.confidence == "medium" and m.mpc < SHAPE_MPC_MIN):
            continue
        d = np.abs(mf - m.frequency_hz) / m.frequency_hz
        r = int(np.argmin(d))
        if d[r] > 0.15 or r in used:
            continue
        used.add(r)
        phi, shape = model[:, r], m.shape
        big = np.abs(phi) >= 0.3 * np.max(np.abs(phi))
        if big.sum() < 3:
            continue
        scale = float(np.median(shape[big] / phi[big]))
        if scale == 0:
            continue
        if m.confidence == "high":  # the amplitude (dead, sensitivity): high modes only
            for k in np.flatnonzero(big):
                ratios[k].append(float(shape[k] / phi[k] / scale))
        for k in np.flatnonzero(np.abs(phi) >= SIGN_SHARE * np.max(np.abs(phi))):
            signs[k].append(float(shape[k] / phi[k] / scale))
    out = []
    for k, name in enumerate(names):
        r, g = np.array(ratios[k]), np.array(signs[k])
        # the sign is judged where the model is >= SIGN_SHARE of its largest, the
        # amplitude where it is >= 30 %; each needs two paired modes
        if r.size >= 2 and np.median(np.abs(r)) < 0.1:
            out.append(Flag("sensor-dead", name, f"sensor {name}: {np.median(np.abs(r)):.2f}"
                            f"x the model shape in {r.size} paired modes: it does not see "
                            "the modes (dead, disconnected, or not where the file says)",
                            float(np.median(np.abs(r)))))
        elif (g.size >= 2 and np.all(g < 0) and np.median(np.abs(g)) >= 0.1) or (
                r.size >= 2 and np.all(r < 0)):
            # (a sign needs an amplitude: a channel reading about 0 has random signs)
            g = g if g.size >= 2 and np.all(g < 0) else r
            out.append(Flag("sensor-polarity", name, f"sensor {name}: opposite in sign to "
                            f"the model shape in all {g.size} paired modes (ratio "
                            f"{np.median(g):+.2f}): mounted upside down or wired reversed?",
                            float(np.median(g))))
        elif r.size >= 2 and abs(np.median(np.abs(r)) - 1.0) > 0.25:
            out.append(Flag("sensor-sensitivity", name, f"sensor {name}: its amplitude is "
                            f"{np.median(np.abs(r)):.2f}x the model shape's in {r.size} "
                            "paired modes: check the sensitivity typed for it",
                            float(np.median(np.abs(r)))))
    return out


def driving_point_flags(modes: list[FitMode], structure, keep: list[int]) -> list[Flag]:
    """The driving point's modal constants ``phi_d^2 / m`` must be positive."""
    d = structure.driving_point_sensor
    if d is None or not modes or structure.sensor_names.index(d) not in keep:
        return []
    k = keep.index(structure.sensor_names.index(d))  # the modes are the fit's (kept)
    c = np.array([m.modal_constants[k] for m in modes])
    strong = np.abs(c) >= 0.05 * np.max(np.abs(c))
    neg = int(np.sum(c[strong] < 0))
    if neg == 0:
        return []
    what = "all" if neg == int(strong.sum()) else f"{neg} of {int(strong.sum())}"
    return [Flag("sensor-polarity", d, f"driving-point sensor {d}: negative modal "
                 f"constants in {what} modes (a driving point has only positive ones): "
                 "its polarity or the load cell's is reversed", float(neg))]


# ---- ambient --------------------------------------------------------------------------
def band_rms(y: np.ndarray, fs: float, f_lo: float, f_hi: float) -> np.ndarray:
    """rms per row of ``y`` (S, n) inside ``[f_lo, f_hi]`` (a rectangular FFT band),
    16 rows at a time (the spectra of 500 channels at once would be gigabytes)."""
    n = y.shape[1]
    f = np.fft.rfftfreq(n, 1.0 / fs)
    band = (f >= f_lo) & (f <= f_hi)
    out = np.empty(y.shape[0])
    for a in range(0, y.shape[0], 16):
        g = np.asarray(y[a:a + 16], float)
        sp = np.fft.rfft(g - g.mean(axis=1, keepdims=True), axis=1)[:, band]
        out[a:a + 16] = np.sqrt(2.0 * np.sum(np.abs(sp) ** 2, axis=1)) / n
    return out


def ambient_ratio(survey) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(ambient, exciter, ratio)`` per sensor of a multisine survey: the rms of ``H F``
    over the lines, the unexcited bins' level per bin times the square root of half the
    line count (the same bandwidth) [m/s^2], and their ratio."""
    h, force = survey.h, survey.force_n
    exc = np.sqrt(0.5 * np.sum(np.abs(h * force[None, :]) ** 2, axis=1))
    amb = np.asarray(survey.noise_floor) * math.sqrt(0.5 * h.shape[1])
    return amb, exc, amb / np.maximum(exc, 1e-300)


#: the FRF lines' power over the ambient's, after averaging, that a survey needs for the
#: identification to stand on it (10 dB, the issue's detectability level)
SURVEY_SNR = 10.0


def unreachable_flag(survey, keep: list[int], names: list[str], n_modes: int,
                     max_survey_s: float) -> list[Flag]:
    """The plain statement of a survey the ambient load drowned.

    When the identification vouched for no mode, the survey's lines are compared with
    its unexcited bins (:func:`line_snr`, one period's power ratio; averaging ``P``
    periods multiplies it by ``P``) at the best kept sensor: below :data:`SURVEY_SNR`
    the exciter's force cannot carry an identification, and the flag says how long (or
    how much more force, at the time used) it would need.
    """
    if n_modes or not keep or survey is None:
        return []
    snr = line_snr(survey)
    k = max(keep, key=lambda i: snr[i])
    p = max(survey.periods_averaged, 1)
    got = float(snr[k]) * p
    if not math.isfinite(got) or got >= SURVEY_SNR:
        return []
    p_need = SURVEY_SNR / max(float(snr[k]), 1e-30)
    t_need = p_need * survey.design.period_s
    return [Flag("sigma-target", "survey",
                 f"no mode identified: after {p} periods ({p * survey.design.period_s:.0f}"
                 f" s) the excited lines stand {10 * math.log10(max(got, 1e-30)):.1f} dB "
                 f"above the ambient response at the best sensor ({names[k]}); "
                 f"{10 * math.log10(SURVEY_SNR):.0f} dB would need ≈{t_need:.0f} s of "
                 f"averaging (allowed {max_survey_s:g} s) or "
                 f"{math.sqrt(SURVEY_SNR / got):.1f}x the force in the time used",
                 t_need)]


def ambient_flags(names: list[str], rest_rms: np.ndarray, survey, keep: list[int]
                  ) -> tuple[list[Flag], dict]:
    """Ambient response at rest and in the unexcited bins against the exciter's.

    The exciter's response per sensor is the rms of ``H F`` over the lines; the ambient
    one in the survey is the unexcited bins' level per bin times the square root of the
    line count (the same bandwidth).  Flagged (for information) where the ambient
    reaches 10 % of the exciter's response.
    """
    amb, exc, ratio = ambient_ratio(survey)
    info = {"at_rest_rms_m_s2": {n: float(v) for n, v in zip(names, rest_rms, strict=True)},
            "survey_ambient_rms_m_s2": {n: float(v) for n, v in zip(names, amb, strict=True)},
            "exciter_rms_m_s2": {n: float(v) for n, v in zip(names, exc, strict=True)},
            "ratio": {n: float(v) for n, v in zip(names, ratio, strict=True)}}
    if not keep:
        return [], info
    worst = max(keep, key=lambda k: ratio[k])
    if ratio[worst] < 0.1:
        return [], info
    return [Flag("ambient", names[worst], f"ambient response {100 * ratio[worst]:.0f} % of "
                 f"the exciter's at sensor {names[worst]} ({amb[worst]:.2g} against "
                 f"{exc[worst]:.2g} m/s² rms; {rest_rms[worst]:.2g} m/s² at rest): "
                 "averaging set by the uncertainty target", float(ratio[worst]))], info


# ---- drift ------------------------------------------------------------------------------
def _match(modes: list[FitMode], f: float, zeta: float) -> FitMode | None:
    best = None
    for m in modes:
        if abs(m.frequency_hz - f) <= 3 * max(zeta, 1e-3) * f and (
                best is None or abs(m.frequency_hz - f) < abs(best.frequency_hz - f)):
            best = m
    return best


def drift_flags(survey, modes: list[FitMode], identify_fn, test_s: float, keep: list[int],
                coherent: list[float] | None = None, fit_span_s: float | None = None
                ) -> tuple[list[Flag], dict]:
    """Frequency and damping of each mode in the first and the second half of the
    averaged periods; a change beyond 3 sigma is a drift, extrapolated at its rate to
    ``test_s`` (the whole test) and flagged when that exceeds 0.1 %.

    Temperature and occupancy move every mode the same way, so the modes' relative
    rates are also pooled (inverse-variance mean): a common drift beyond 3 sigma of the
    pool is flagged ("all modes") even where no mode alone shows it, and it widens each
    mode whose own rate agrees with it.

    Needs two or more averaged periods.  Returns the flags and, per mode index, the
    estimated drift (``df_hz``, ``dzeta``) over ``fit_span_s`` — the time the fitted
    data took, the survey and its refinement (default: the survey's periods) — used by
    :func:`widen`.
    """
    p = 0 if survey.period_acc is None else survey.period_acc.shape[0]
    if p < 2 or not modes:
        return [], {}
    halves = [slice(0, p // 2), slice(p - p // 2, p)]
    fits = []
    for sl in halves:
        fa, ya = survey.period_force[sl], survey.period_acc[sl][:, keep]
        h = np.sum(ya * np.conj(fa)[:, None, :], axis=0) / np.sum(np.abs(fa) ** 2, axis=0)
        scale = math.sqrt(p / fa.shape[0])
        fits.append(identify_fn(survey.freqs, h, survey.noise[keep] * scale))
    dt = float(np.mean(survey.period_t_s[halves[1]]) - np.mean(survey.period_t_s[halves[0]]))
    span = float(survey.period_t_s[-1] - survey.period_t_s[0]) + survey.design.period_s
    if fit_span_s is not None:
        span = max(span, fit_span_s)
    flags, info = [], {}
    for i, m in enumerate(modes):
        c = coherent[i] if coherent else 1.0  # the halves' sigma, channel-coherent noise
        a = _match(fits[0].modes, m.frequency_hz, m.damping_ratio)
        b = _match(fits[1].modes, m.frequency_hz, m.damping_ratio)
        if a is None or b is None or dt <= 0:
            continue
        df = b.frequency_hz - a.frequency_hz
        sdf = c * math.hypot(a.frequency_std_hz, b.frequency_std_hz)
        dz = b.damping_ratio - a.damping_ratio
        sdz = c * math.hypot(a.damping_std, b.damping_std)
        info[i] = {"df_hz": df * span / dt if abs(df) > 2 * sdf else 0.0,
                   "dzeta": dz * span / dt if abs(dz) > 2 * sdz else 0.0,
                   "df_sigma_hz": sdf, "rate_pct_per_h": 100 * df / dt * 3600 /
                   m.frequency_hz, "rate_hz_per_s": df / dt, "rate_sigma_hz_per_s": sdf / dt}
        whole = 100 * df / dt * test_s / m.frequency_hz
        if abs(df) > 3 * sdf and abs(whole) >= 0.1:
            flags.append(Flag("drift", f"mode {i + 1}", f"mode {i + 1} "
                              f"({m.frequency_hz:.4g} Hz): its frequency moved "
                              f"{100 * df / m.frequency_hz:+.3f} % between the survey's "
                              f"halves ({dt:.0f} s apart; {df / sdf:+.1f} sigma): "
                              f"{whole:+.2f} % over the {test_s / 60:.0f} min test",
                              whole))
    _pooled_drift(modes, info, flags, dt, span, test_s)
    return flags, info


def _pooled_drift(modes: list[FitMode], info: dict, flags: list[Flag], dt: float,
                  span: float, test_s: float) -> None:
    """The modes' common relative drift rate (see :func:`drift_flags`), in place."""
    rows = [(i, d["rate_hz_per_s"] / modes[i].frequency_hz,
             d["rate_sigma_hz_per_s"] / modes[i].frequency_hz) for i, d in info.items()
            if d["rate_sigma_hz_per_s"] > 0]
    if len(rows) < 2:
        return
    w = np.array([1.0 / s_ ** 2 for _, _, s_ in rows])
    r = np.array([r_ for _, r_, _ in rows])
    rate = float(np.sum(w * r) / np.sum(w))
    sig = float(1.0 / math.sqrt(np.sum(w)))
    info["pooled"] = {"rate_pct_per_h": 100 * rate * 3600, "sigma_pct_per_h":
                      100 * sig * 3600}
    if abs(rate) <= 2 * sig:
        return
    for i, r_i, s_i in rows:
        if abs(r_i - rate) <= 3 * math.hypot(s_i, sig) and info[i]["df_hz"] == 0.0:
            info[i]["df_hz"] = rate * modes[i].frequency_hz * span
    whole = 100 * rate * test_s
    if abs(rate) > 3 * sig and abs(whole) >= 0.1 and not any(
            f.kind == "drift" for f in flags):
        flags.append(Flag("drift", "all modes", f"the modes' frequencies moved together "
                          f"{100 * rate * dt:+.3f} % between the survey's halves ({dt:.0f} "
                          f"s apart; {rate / sig:+.1f} sigma, pooled over {len(rows)} "
                          f"modes): {whole:+.2f} % over the {test_s / 60:.0f} min test",
                          whole))


# ---- linearity --------------------------------------------------------------------------
def mode_index(fit: ModalFit, m: FitMode) -> int:
    """Index of ``m``'s pole in ``fit.poles`` (and its columns in ``fit.coef``)."""
    return int(np.argmin(np.abs(np.abs(fit.poles) / (2 * math.pi) - m.frequency_hz)))


def dwell_pole(fit: ModalFit, m: FitMode, f_hz: float, h: np.ndarray, noise: np.ndarray
               ) -> dict | None:
    """The mode's pole at a dwell's amplitude, from the dwell's FRF ``h`` (S,) at ``f_hz``.

    The fit's other poles and residual terms are taken out of ``h``; what is left is the
    mode alone, ``(jw)^2 [A / (jw - l) + conj(A) / (jw - conj(l))]`` with the survey's
    residues ``A`` (a mode's shape and modal mass do not change with amplitude to first
    order); ``l`` is solved by weighted least squares over the sensors.  Its 1-sigma
    from the dwell's noise through the Jacobian.  None when the dwell does not pin the
    pole (a residual at several sigma: the neighbours or a transient spoil it).
    ``mode_accelerance`` is the mode alone at the sensors, ``h`` less the others.
    """
    from scipy import optimize

    w = 2 * math.pi * f_hz
    r = mode_index(fit, m)
    coef = fit.coef.copy()
    a = coef[:, 2 * r] + 1j * coef[:, 2 * r + 1]
    coef[:, 2 * r:2 * r + 2] = 0.0
    others = lsfd.synthesise(np.array([w]), fit.poles, coef, fit.w_ref)[:, 0]
    y = np.asarray(h, complex) - others
    sig = np.maximum(np.asarray(noise, float), 1e-12 * np.max(np.abs(y)))
    jw = 1j * w

    def model(x):
        lam = complex(x[0], x[1])
        return jw**2 * (a / (jw - lam) + np.conj(a) / (jw - np.conj(lam)))

    def res(x):
        d = (y - model(x)) / sig
        return np.r_[d.real, d.imag]

    lam0 = fit.poles[r]
    sol = optimize.least_squares(res, [lam0.real, lam0.imag], x_scale=[abs(lam0.real),
                                                                       abs(lam0.imag)])
    lam = complex(*sol.x)
    if lam.real >= 0:
        return None
    j = sol.jac
    try:
        cov = np.linalg.inv(j.T @ j) * 0.5  # complex noise: each part sigma / sqrt(2)
    except np.linalg.LinAlgError:
        return None
    wn = abs(lam)
    f, zeta = wn / (2 * math.pi), -lam.real / wn
    # gradients of (f, zeta) with respect to (Re l, Im l)
    gf = np.array([lam.real, lam.imag]) / (wn * 2 * math.pi)
    gz = np.array([-1.0 / wn + lam.real**2 / wn**3, lam.real * lam.imag / wn**3])
    chi2 = float(np.sum(sol.fun**2)) / max(2 * y.size - 2, 1)
    return {"frequency_hz": f, "damping_ratio": zeta,
            "frequency_std_hz": math.sqrt(max(gf @ cov @ gf, 0.0) * max(chi2, 1.0)),
            "damping_std": math.sqrt(max(gz @ cov @ gz, 0.0) * max(chi2, 1.0)),
            "chi2_reduced": chi2,
            # the mode's own response at the dwell (the others' fitted part taken out)
            "mode_accelerance": y}


def strongest_sensor(fit: ModalFit, m: FitMode) -> int:
    """Row of the fit (kept sensors) where mode ``m``'s residue is largest."""
    r = mode_index(fit, m)
    return int(np.argmax(np.abs(fit.coef[:, 2 * r] + 1j * fit.coef[:, 2 * r + 1])))


def mode_response_rms(fit: ModalFit, m: FitMode, freqs: np.ndarray, force: np.ndarray,
                      k: int) -> float:
    """rms acceleration [m/s^2] of mode ``m`` alone at sensor ``k`` under a force of
    amplitudes ``force`` at ``freqs`` (sum over lines of ``|H_m F|^2 / 2``)."""
    r = mode_index(fit, m)
    coef = np.zeros_like(fit.coef)
    coef[:, 2 * r:2 * r + 2] = fit.coef[:, 2 * r:2 * r + 2]
    hm = lsfd.synthesise(2 * np.pi * np.asarray(freqs, float), fit.poles, coef, fit.w_ref)
    return float(math.sqrt(0.5 * np.sum(np.abs(hm[k] * np.asarray(force)) ** 2)))


def linearity_flags(fit: ModalFit, modes: list[FitMode], dwells: list[dict],
                    survey_freqs: np.ndarray, survey_force: np.ndarray,
                    drift: dict | None = None, survey_mid_s: float = math.nan,
                    coherent: list[float] | None = None, min_shift: float = 0.005,
                    min_damping_change: float = 0.25) -> tuple[list[Flag], dict]:
    """Each mode's survey pole against its pole at the dwell's amplitude.

    A dwell comes later than the survey: where the survey's halves show a drift
    (``drift``, :func:`drift_flags`), the survey's frequency is carried forward at that
    rate to the dwell's time (``dwell["time_s"]`` against ``survey_mid_s``) before the
    comparison, the rate's uncertainty with it -- a drifting linear structure is not
    amplitude-dependent.

    Flagged "amplitude-dependent" where the frequency changes by more than 3 sigma of
    the difference and by more than ``min_shift`` of itself, or the damping by more than
    3 sigma and ``min_damping_change`` of itself (smaller changes matter to no test
    engineer, and the dwell solution's model error and an ambient load's scatter reach
    them).  The
    slope is per rms response of the mode at its strongest sensor.  Returns the flags
    and per mode index what :func:`widen` and the report need.

    Where the mode was dwelled at a second, lower force level (``dwell["low"]``, the
    homogeneity check: model-notes §43), its pole there is solved the same way and the
    two dwell poles are compared by the same rule: both at one frequency with the same
    residues, so the residues' error largely cancels (a drift the survey's halves show is
    carried over the time between them, as for the survey), and each pole has a sigma
    of 0.01-0.2 % where the survey's under an ambient load has 0.3-2 %.  The slope is
    then the two levels'.
    """
    flags, info = [], {}
    for i, (m, d) in enumerate(zip(modes, dwells, strict=True)):
        if not d or "accelerance" not in d or d.get("noise") is None:
            continue
        sol = dwell_pole(fit, m, d["frequency_hz"], np.asarray(d["accelerance"]),
                         np.asarray(d["noise"]))
        if sol is None:
            continue
        k = strongest_sensor(fit, m)
        a_s = mode_response_rms(fit, m, survey_freqs, survey_force, k)
        # the mode's own rms response at its strongest sensor, as the survey's a_s is
        # (a close neighbour's share of the sensor's response is not this mode's)
        a_d = abs(sol["mode_accelerance"][k]) * d["force_n"] / math.sqrt(2)
        c = coherent[i] if coherent else 1.0  # channel-coherent noise (ambient)
        f_ref, s_ref = m.frequency_hz, c * m.frequency_std_hz
        dr = (drift or {}).get(i)
        if dr and math.isfinite(survey_mid_s) and "time_s" in d:
            lag = d["time_s"] - survey_mid_s
            f_ref += dr["rate_hz_per_s"] * lag
            s_ref = math.hypot(s_ref, dr["rate_sigma_hz_per_s"] * lag)
        df = sol["frequency_hz"] - f_ref
        sdf = math.hypot(c * sol["frequency_std_hz"], s_ref)
        dz = sol["damping_ratio"] - m.damping_ratio
        sdz = c * math.hypot(sol["damping_std"], m.damping_std)
        da = a_d - a_s
        info[i] = {"survey_response_rms_m_s2": a_s, "dwell_response_rms_m_s2": a_d,
                   "dwell_frequency_hz": sol["frequency_hz"],
                   "dwell_frequency_std_hz": sol["frequency_std_hz"],
                   "dwell_damping_ratio": sol["damping_ratio"],
                   "dwell_damping_std": sol["damping_std"],
                   # the change against the survey (drift removed) and its 1-sigma
                   "df_hz": df, "df_sigma_hz": sdf, "dzeta": dz, "dzeta_sigma": sdz,
                   "frequency_slope_pct_per_m_s2": 100 * df / m.frequency_hz / da
                   if da else math.nan,
                   "damping_slope_pct_per_m_s2": 100 * dz / m.damping_ratio / da
                   if da else math.nan}
        f_sig = abs(df) > 3 * sdf and abs(df) > min_shift * m.frequency_hz
        z_sig = abs(dz) > 3 * sdz and abs(dz) > min_damping_change * m.damping_ratio
        # the smallest change of frequency the check could flag [% of f]: what "no
        # amplitude flag" is worth (model-notes §47)
        info[i]["frequency_resolution_pct"] = 100 * max(3 * sdf, min_shift * m.frequency_hz
                                                        ) / m.frequency_hz
        levels = ""
        low = d.get("low") or {}
        sol_l = dwell_pole(fit, m, low["frequency_hz"], np.asarray(low["accelerance"]),
                           np.asarray(low["noise"])) if low.get("accelerance") is not None and \
            low.get("noise") is not None else None
        if sol_l is not None:
            a_l = abs(sol_l["mode_accelerance"][k]) * low["force_n"] / math.sqrt(2)
            df2 = sol["frequency_hz"] - sol_l["frequency_hz"]
            sdf2 = c * math.hypot(sol["frequency_std_hz"], sol_l["frequency_std_hz"])
            if dr and "time_s" in d and "time_s" in low:  # the low dwell comes later
                lag2 = low["time_s"] - d["time_s"]
                df2 += dr["rate_hz_per_s"] * lag2
                sdf2 = math.hypot(sdf2, dr["rate_sigma_hz_per_s"] * lag2)
            dz2 = sol["damping_ratio"] - sol_l["damping_ratio"]
            sdz2 = c * math.hypot(sol["damping_std"], sol_l["damping_std"])
            da2 = a_d - a_l
            info[i].update({
                "low_response_rms_m_s2": a_l, "low_frequency_hz": sol_l["frequency_hz"],
                "low_frequency_std_hz": sol_l["frequency_std_hz"],
                "low_damping_ratio": sol_l["damping_ratio"],
                "low_damping_std": sol_l["damping_std"],
                "levels_df_hz": df2, "levels_df_sigma_hz": sdf2,
                "levels_dzeta": dz2, "levels_dzeta_sigma": sdz2})
            f2 = abs(df2) > 3 * sdf2 and abs(df2) > min_shift * m.frequency_hz
            info[i]["frequency_resolution_pct"] = min(
                info[i]["frequency_resolution_pct"],
                100 * max(3 * sdf2, min_shift * m.frequency_hz) / m.frequency_hz)
            z2 = abs(dz2) > 3 * sdz2 and abs(dz2) > min_damping_change * m.damping_ratio
            if (f2 or z2) and da2:
                # the two levels are the cleaner measurement: their change and slope
                info[i]["frequency_slope_pct_per_m_s2"] = 100 * df2 / m.frequency_hz / da2
                info[i]["damping_slope_pct_per_m_s2"] = 100 * dz2 / m.damping_ratio / da2
                levels = (f"; at the second force level ({a_l:.3g} m/s²) "
                          f"{sol_l['frequency_hz']:.4g} Hz, damping "
                          f"{100 * sol_l['damping_ratio']:.3g} %: "
                          f"{100 * df2 / sol_l['frequency_hz']:+.2f} % and "
                          f"{100 * dz2 / sol_l['damping_ratio']:+.0f} % between the levels")
                if not (f_sig or z_sig):
                    df = df2 * m.frequency_hz / sol_l["frequency_hz"]
                f_sig, z_sig = f_sig or f2, z_sig or z2
        if f_sig or z_sig:
            flags.append(Flag("amplitude-dependent", f"mode {i + 1}", f"mode {i + 1} "
                              f"({m.frequency_hz:.4g} Hz at {a_s:.3g} m/s² rms): "
                              f"{sol['frequency_hz']:.4g} Hz "
                              f"({100 * (sol['frequency_hz'] - f_ref) / m.frequency_hz:+.2f} %"
                              f"{', drift removed' if f_ref != m.frequency_hz else ''}), damping "
                              f"{100 * sol['damping_ratio']:.3g} % "
                              f"({100 * dz / m.damping_ratio:+.0f} %) "
                              f"at the dwell's {a_d:.3g} m/s²{levels}: "
                              f"{info[i]['frequency_slope_pct_per_m_s2']:+.3g} %/(m/s²); "
                              "the table gives the survey's amplitude", 100 * df /
                              m.frequency_hz))
    return flags, info


# ---- uncertainty ------------------------------------------------------------------------
def coherent_noise_factor(survey, keep: list[int], f_hz: float, zeta: float) -> float:
    """How much a pole's sigma is too small because the noise is the same on every channel.

    The fit weighs its channels as independent.  Sensor noise is; the response to an
    unmeasured ambient force is not: near a mode it is the mode's own shape times one
    random number per line, and S channels then carry the information of one.  From
    the unexcited bins within ``3 zeta f`` of the mode (at least five) the channels'
    noise is whitened to a correlation matrix ``R``; the effective number of
    independent channels is ``S^2 / ||R||_F^2`` (``||R||_F^2`` less its expectation
    ``S (S - 1) / n`` for independent noise in ``n`` samples), and the factor is
    ``sqrt(S / n_eff)``: 1 for independent noise, ``sqrt(S)`` for fully coherent.
    """
    y = getattr(survey, "period_noise", None)
    if y is None or y.size == 0 or len(keep) < 2:
        return 1.0
    fb = survey.noise_bins_hz
    d = np.abs(fb - f_hz)
    sel = d <= max(3 * zeta * f_hz, float(np.sort(d)[min(4, d.size - 1)]))
    yy = y[:, keep][:, :, sel]  # (P, S, N)
    x = np.moveaxis(yy, 1, -1).reshape(-1, len(keep))  # (P N, S)
    n, s = x.shape
    p = np.sqrt(np.mean(np.abs(x) ** 2, axis=0))
    if n < 3 or not np.all(p > 0):
        return 1.0
    xw = x / p
    r = (xw.conj().T @ xw) / n
    fro2 = float(np.sum(np.abs(r) ** 2)) - s * (s - 1) / n
    return math.sqrt(max(fro2, s) / s)


def widen(modes: list[FitMode], drift: dict, coherent: list[float] | None = None
          ) -> list[FitMode]:
    """Standard deviations that mean what they say.

    * ``coherent`` (per mode, :func:`coherent_noise_factor`): the fit's sigma times the
      factor by which channel-coherent noise (an ambient load) made it too small;
    * a drift of ``d`` over the fitted data's time puts the truth anywhere in a range
      ``d`` wide, the estimate anywhere in it too: ``|d| / 2`` is added in quadrature
      (so the 95 % interval spans the range whichever end the estimate leans to; the
      uniform spread's ``|d| / sqrt(12)`` covered too little on the random structures).

    Amplitude dependence is not added: the result is given at the survey's amplitude,
    where it was measured, and flagged.
    """
    import dataclasses

    out = []
    for i, m in enumerate(modes):
        c = coherent[i] if coherent else 1.0
        d = drift.get(i) or {"df_hz": 0.0, "dzeta": 0.0}
        out.append(dataclasses.replace(
            m, frequency_std_hz=math.hypot(c * m.frequency_std_hz, d["df_hz"] / 2),
            damping_std=math.hypot(c * m.damping_std, d["dzeta"] / 2)))
    return out


def consistency(modes: list[FitMode], survey_modes: list[FitMode]) -> dict:
    """Each mode against the survey's own fit, before the refinement's points joined.

    The stepped points come minutes after the survey and at a larger amplitude (a
    single sine at the envelope's share against one line of the multisine): a drift or
    an amplitude-dependent mode moves the joint estimate away from the survey's, by an
    amount no noise sigma carries.  Each mode is paired with one survey mode (nearest
    pairs first; only survey modes that are modes -- not graded "low", damped as a
    structure is -- so that a tone or a candidate never stands in for a mode).  Where
    the two differ by more than twice their combined sigma (the fits' own: a move
    within an ambient load's scatter only swaps in the survey's own estimate, with its
    larger sigma), the mode is "moved": :func:`given_as_surveyed` then gives it as the
    survey measured it.
    Returns, per mode index, the differences and the survey's values.
    """
    from hydromodal.analysis.modal.identify import TONE_ZETA

    usable = [a for a in survey_modes
              if a.confidence != "low" and a.damping_ratio >= TONE_ZETA]
    pairs = sorted((abs(m.frequency_hz - a.frequency_hz), i, j)
                   for i, m in enumerate(modes) for j, a in enumerate(usable)
                   if _match([a], m.frequency_hz, m.damping_ratio) is not None)
    partner: dict[int, FitMode] = {}
    for _, i, j in pairs:
        if i not in partner and all(b is not usable[j] for b in partner.values()):
            partner[i] = usable[j]
    info = {}
    for i, m in enumerate(modes):
        a = partner.get(i)
        if a is None:
            continue
        df, dz = m.frequency_hz - a.frequency_hz, m.damping_ratio - a.damping_ratio
        sf = math.hypot(m.frequency_std_hz, a.frequency_std_hz)
        sz = math.hypot(m.damping_std, a.damping_std)
        info[i] = {"df_hz": df, "df_sigmas": df / max(sf, 1e-300), "dzeta": dz,
                   "dzeta_sigmas": dz / max(sz, 1e-300),
                   "widened": bool(abs(df) > 2 * sf or abs(dz) > 2 * sz),
                   "survey_frequency_hz": a.frequency_hz,
                   "survey_damping_ratio": a.damping_ratio,
                   "survey_frequency_std_hz": a.frequency_std_hz,
                   "survey_damping_std": a.damping_std}
    return info


def given_as_surveyed(modes: list[FitMode], info: dict,
                      coherent: list[float] | None = None) -> list[FitMode]:
    """The modes :func:`consistency` found moved, as the survey measured them.

    The table states the survey's time and amplitude, and the joint estimate mixes two
    amplitudes (a softening mode's joint pole fell 1.6 % below its survey pole, outside
    the truth's 1 % window): the survey's frequency and damping, with the larger of the
    two sigmas (the survey's times ``coherent``; the mode's own as it is, already
    widened for the ambient and the drift where it was).  The shape stays the joint
    fit's.
    """
    import dataclasses

    out = []
    for i, m in enumerate(modes):
        d = info.get(i)
        if not d or not d["widened"]:
            out.append(m)
            continue
        c = coherent[i] if coherent else 1.0
        out.append(dataclasses.replace(
            m, frequency_hz=d["survey_frequency_hz"],
            damping_ratio=d["survey_damping_ratio"],
            frequency_std_hz=max(m.frequency_std_hz, c * d["survey_frequency_std_hz"]),
            damping_std=max(m.damping_std, c * d["survey_damping_std"])))
    return out


def undetermined(modes: list[FitMode], coherent: list[float] | None = None,
                 min_orders: int = 4) -> tuple[list[int], list[FitMode]]:
    """``(kept, demoted)``: the indices of the modes that stay modes, and the others
    graded "low" -- candidates to measure again.

    * a mode whose frequency sigma, once it carries the ambient load (``coherent``, per
      mode, :func:`coherent_noise_factor`), exceeds half its half-power half-width
      (``zeta f / 2``, the identification's own rule for a mode the data do not locate);
    * a pole without the diagram's support that :func:`given_as_surveyed` moved into a
      confident mode's band (:func:`~hydromodal.analysis.modal.identify.shadows`, the
      rule the identification applies to its own poles).
    """
    import dataclasses

    from hydromodal.analysis.modal.identify import shadows

    graded = shadows(modes, min_orders)
    kept, out = [], []
    for i, m in enumerate(graded):
        c = coherent[i] if coherent else 1.0
        if m.confidence != "low" and \
                c * m.frequency_std_hz <= 0.5 * m.damping_ratio * m.frequency_hz:
            kept.append(i)
        else:
            out.append(dataclasses.replace(m, confidence="low"))
    return kept, out


# ---- what the report, --json and ema.h5 carry ------------------------------------------
def field_json(result) -> dict:
    """The field checks of an :class:`~hydromodal.ema.run.EmaResult` as JSON."""
    from hydromodal.jsonsafe import json_safe

    checks_ = {k: ({str(i): v for i, v in d.items()} if isinstance(d, dict) else d)
               for k, d in result.checks.items()}
    return json_safe({"flags": [f.to_json() for f in result.flags],
                      "excluded_sensors": list(result.excluded), "checks": checks_})


def field_text(result) -> list[str]:
    """One line per flag (none: a line saying what was checked)."""
    lin = result.checks.get("linearity") is not None and bool(result.dwells) and any(
        result.dwells)
    out = [] if lin else ["linearity not checked: it compares the survey with the tuned "
                          "dwells (run without --no-dwell)"]
    moved = [f"mode {i + 1} ({d['df_sigmas']:+.1f}σ in f, {d['dzeta_sigmas']:+.1f}σ in ζ)"
             for i, d in (result.checks.get("consistency") or {}).items() if d["widened"]]
    levels = [f"mode {i + 1} ({100 * d['levels_df_hz'] / d['low_frequency_hz']:+.2f} % "
              f"± {100 * d['levels_df_sigma_hz'] / d['low_frequency_hz']:.2f} %)"
              for i, d in (result.checks.get("linearity") or {}).items()
              if "levels_df_hz" in d]
    if levels:
        out.append("frequency change from the second force level (a third of the force) to "
                   "the first: " + ", ".join(levels))
    if moved:
        out.append("given as the survey measured them, where the refinement's stepped "
                   "points (later, at a larger amplitude) moved the joint estimate: "
                   + ", ".join(moved))
    if not result.flags:
        what = ["sensors", "ambient", "drift"] + (["linearity"] if lin else [])
        return [f"field checks ({', '.join(what)}): nothing to flag", *out]
    out += [f"[{f.kind}] {f.message}" for f in result.flags]
    if result.excluded:
        out.append(f"left out of the fit: {', '.join(result.excluded)}")
    return out
