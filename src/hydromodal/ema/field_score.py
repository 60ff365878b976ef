"""Scoring an EMA run in field conditions against the twin's truth (issue 19).

Used by ``benchmarks/bench_ema_suite.py --field`` and its tests.  What the truth is:

* **modes**: the true poles of the structure with its fixture mass and damping coupling
  (:func:`hydromodal.plant.field.true_modes`), each mode's frequency and damping
  averaged over the survey's time under the structure's drift, and for an
  amplitude-dependent mode taken at the amplitude the survey tested it at (the
  equivalent-linear values of :func:`~hydromodal.plant.field.equivalent_linear` for the
  rms modal acceleration of the mode during the survey: its response to the survey's
  lines and its ambient response in its band, together, both from the truth); at a
  dwell, the amplitude by harmonic balance of the mode's true equation under the
  dwell's measured force (:func:`_at_dwell`): no sensor reading enters the truth;
* **detectable**: a mode whose resonant response at the survey's force on its best
  sensor stands 10 dB above the ambient and sensor noise there, in the bandwidth of the
  survey time the settings allow (:func:`detectable`);
* **flags**: a sensor fault of kind dead / clipped / flipped / gain / hum injected on a
  sensor expects a flag of the matching kind naming it (a clip level the test never
  reached, :func:`_true_peak`, counts neither way); an amplitude-dependent mode
  whose frequency moves by 1 % or more over the tested amplitudes (the survey's, the
  dwell's and, with a second force level, the low dwell's: the largest change between
  any two) expects an ``amplitude-dependent`` flag on the identified mode matched to it; a drift
  of 0.2 % or more of any mode's frequency over the test expects a ``drift`` flag.  A
  flag is false when nothing of its kind was injected there.
"""

from __future__ import annotations

import math

import numpy as np

from hydromodal.plant import field as fld

#: flag kind expected for each injected sensor fault
SENSOR_KINDS = {"dead": "sensor-dead", "clipped": "sensor-clipped",
                "flipped": "sensor-polarity", "gain": "sensor-sensitivity",
                "hum": "sensor-hum"}
#: faults that must be flagged (the others: flagged or not, never false)
MUST = ("dead", "clipped", "flipped")


def _survey_window(result) -> tuple[float, float]:
    t = 0.0
    for s in result.stages:
        if s["stage"] == "multisine":
            return t, t + s["rig_time_s"]
        t += s["rig_time_s"]
    return 0.0, t


def true_table(structure, result, seed: int) -> list[dict]:
    """Per true mode: frequency, damping at the survey (drift-averaged, at the tested
    amplitude) and its complex shape at the sensors."""
    tm = fld.true_modes(structure)
    lo, hi = _survey_window(result)
    drift = structure.field.drift if structure.field is not None else None
    if drift is not None:
        ts = np.linspace(lo, hi, 21)
        fac = np.array([drift.factors(t, seed) for t in ts]).mean(axis=0)
    else:
        fac = np.ones(2)
    rows = []
    for r, m in enumerate(structure.modes):
        j = int(np.argmin(np.abs(tm.frequency_hz - m.frequency_hz)))
        f, z = float(tm.frequency_hz[j]) * fac[0], float(tm.damping_ratio[j]) * fac[1]
        rows.append({"r": r, "name": m.name, "frequency_hz": f, "damping_ratio": z,
                     "shape": tm.shapes[:, j], "nonlinear": bool(
                         m.cubic_stiffness_per_m2 or m.damping_per_m_s)})
    return rows


def _match(truth: list[dict], modes) -> dict[int, int]:
    """identified index -> true index, nearest first, within 1 % of frequency."""
    pairs = sorted((abs(m.frequency_hz - t["frequency_hz"]) / t["frequency_hz"], i, t["r"])
                   for i, m in enumerate(modes) for t in truth)
    used_i, used_r, out = set(), set(), {}
    for d, i, r in pairs:
        if d <= 0.01 and i not in used_i and r not in used_r:
            used_i.add(i)
            used_r.add(r)
            out[i] = r
    return out


def _true_peak(structure, result, k: int, fs: float) -> float:
    """The largest acceleration sensor ``k`` saw during the test, from the truth: each
    dwell's sine (its force at the structure's FRF), three times the survey's rms and
    three times the ambient's (generous: a clip the test never reached is no fault it
    can see)."""
    peaks = []
    for d in result.dwells:
        if d and "force_n" in d and "frequency_hz" in d:
            peaks.append(abs(structure.accelerance([d["frequency_hz"]])[k, 0])
                         * float(d["force_n"]))
    ms = result.multisine
    if ms is not None:
        h = structure.accelerance(ms.freqs)[k]
        peaks.append(3 * math.sqrt(0.5 * float(np.sum(np.abs(h * ms.force_n) ** 2))))
    if structure.field is not None and structure.field.ambient:
        f = np.linspace(0.5, 20.0, 2000)
        psd = fld.ambient_response_psd(structure, f, fs)[k]
        peaks.append(3 * math.sqrt(float(np.trapezoid(psd, f))))
    return max(peaks, default=0.0)


def _survey_modal_rms(structure, r: int, ms) -> float:
    """rms modal acceleration (unit shape) of mode ``r`` under the survey's lines (the
    linear mode: the estimate's own amplitude where no dwell measured it)."""
    if ms is None:
        return 0.0
    m = structure.modes[r]
    w, wr = 2 * math.pi * np.asarray(ms.freqs), 2 * math.pi * m.frequency_hz
    h = w**2 * abs(m.shape[structure.exciter_point]) / np.abs(
        m.modal_mass_kg * (wr**2 - w**2 + 2j * m.damping_ratio * wr * w))
    return math.sqrt(0.5 * float(np.sum((h * np.asarray(ms.force_n)) ** 2)))


def _ambient_modal_rms(structure, r: int, k: int, fs: float) -> float:
    """rms ambient acceleration at sensor ``k`` in mode ``r``'s band f_r(1 +- 10 zeta)."""
    if structure.field is None or not structure.field.ambient:
        return 0.0
    m = structure.modes[r]
    f = m.frequency_hz * (1 + m.damping_ratio * np.linspace(-10, 10, 801))
    psd = fld.ambient_response_psd(structure, f, fs)[k]
    return math.sqrt(float(np.trapezoid(psd, f)))


def detectable(structure, result) -> np.ndarray:
    """``(R,)`` bool: resonant response 10 dB above ambient + sensor noise.

    The response is the mode's at its resonance line under the survey's force there;
    the noise is the ambient response and sensor noise PSDs in the bandwidth of the
    survey's allowed time (``max_survey_s``: its whole periods less the transient one)
    — what the test may average, whether or not it chose to.
    """
    ms = result.multisine
    phis = structure.shape_matrix()
    period = ms.design.period_s if ms is not None else 100.0
    allowed = max(1, math.floor(result.settings.max_survey_s / period) - 1) * period
    out = []
    for r, m in enumerate(structure.modes):
        fr = m.frequency_hz
        force = float(np.interp(fr, ms.freqs, ms.force_n)) if ms is not None else 0.0
        phix = m.shape[structure.exciter_point]
        resp = np.abs(phis[:, r] * phix) / (2 * m.damping_ratio * m.modal_mass_kg) * force
        amb = fld.ambient_response_psd(structure, np.array([fr]), ms.design.fs)[:, 0] \
            if structure.field is not None and structure.field.ambient else 0.0
        nd = np.array([s.noise_density for s in structure.sensors]) ** 2
        noise = np.sqrt(2 * (amb + nd) / allowed)
        out.append(bool(np.max(resp / np.maximum(noise, 1e-300)) >= 10 ** 0.5))
    return np.array(out)


def _at_dwell(structure, r: int, dwell: dict, w_dw: float, s_amb: float) -> float:
    """True frequency [Hz] of mode ``r`` during ``dwell`` (its measured force amplitude
    ``force_n`` at ``w_dw`` [rad/s]) under an ambient random response of rms displacement
    ``s_amb``: the mode's amplitude by harmonic balance of its true equation under that
    force (:func:`fld.forced_sine_amplitude`), then the sine-on-random describing
    function (:func:`fld.equivalent_linear_sine_random`).  No sensor reading enters: a
    sensor with a wrong sensitivity would carry its error into the truth."""
    m = structure.modes[r]
    f_modal = abs(m.shape[structure.exciter_point]) * float(dwell["force_n"])
    q = fld.forced_sine_amplitude(m, f_modal, w_dw, s_amb)
    return fld.equivalent_linear_sine_random(m, q, s_amb)[0]


def score_field(structure, result, seed: int = 1) -> dict:
    """Found, spurious, interval coverage and flags of one run (see the module text)."""
    truth = true_table(structure, result, seed)
    names = structure.sensor_names
    lin = result.checks.get("linearity") or {}
    fs = result.multisine.design.fs if result.multisine is not None else 5000.0
    # nonlinear modes: the truth at the survey's amplitude -- first from the truth alone
    # (a mode softened by more than the 1 % match window would not be matched at its
    # small-amplitude frequency), then from what the EMA measured of it
    phis = structure.shape_matrix()
    for t in truth:
        if t["nonlinear"]:
            r = t["r"]
            k = int(np.argmax(np.abs(phis[:, r])))
            a = math.hypot(_survey_modal_rms(structure, r, result.multisine),
                           _ambient_modal_rms(structure, r, k, fs) / (abs(phis[k, r]) or 1.0))
            t["frequency_hz"], t["damping_ratio"] = fld.equivalent_linear(
                structure.modes[r], a, "random", "acceleration")
    match = _match(truth, result.modes)
    for i, r in match.items():
        t = truth[r]
        d = result.dwells[i] if i < len(result.dwells) else None
        if not t["nonlinear"] or i not in lin or not d or "force_n" not in d:
            continue  # one amplitude tested: as above
        m = structure.modes[r]
        k = int(np.argmax(np.abs(phis[:, r])))
        phik = abs(phis[k, r]) or 1.0
        # the dwell: a sine at the dwell's own frequency (not at the softened
        # resonance) on top of the ambient's random response, whose rms displacement
        # the survey's truth carries as well (so it cancels in the change)
        w_dw = 2 * math.pi * (d.get("frequency_hz") or result.modes[i].frequency_hz)
        amb = _ambient_modal_rms(structure, r, k, fs) / phik
        s_amb = amb / (2 * math.pi * t["frequency_hz"]) ** 2
        f_d = _at_dwell(structure, r, d, w_dw, s_amb)
        t["shift_pct"] = 100 * (f_d - t["frequency_hz"]) / t["frequency_hz"]
        low = d.get("low") or {}
        if "force_n" in low and "low_response_rms_m_s2" in lin[i]:
            # a second force level was tested too
            f_l = _at_dwell(structure, r, low, w_dw, s_amb)
            # the change over the tested amplitudes: the largest between any two
            fs_ = (t["frequency_hz"], f_d, f_l)
            lo_, hi_ = min(fs_), max(fs_)
            if 100 * (hi_ - lo_) / t["frequency_hz"] > abs(t["shift_pct"]):
                t["shift_pct"] = 100 * (lo_ - hi_) / t["frequency_hz"] if f_d <= f_l \
                    else 100 * (hi_ - lo_) / t["frequency_hz"]
    match = _match(truth, result.modes)
    det = detectable(structure, result)
    rows = []
    for i, r in match.items():
        m, t = result.modes[i], truth[r]
        rows.append({
            "r": r, "df_pct": 100 * (m.frequency_hz / t["frequency_hz"] - 1),
            "dz_pct": 100 * (m.damping_ratio / t["damping_ratio"] - 1),
            "cover_f": abs(m.frequency_hz - t["frequency_hz"]) <= 1.96 * m.frequency_std_hz,
            "cover_z": abs(m.damping_ratio - t["damping_ratio"]) <= 1.96 * m.damping_std,
            "f_sigmas": (m.frequency_hz - t["frequency_hz"]) / max(m.frequency_std_hz,
                                                                   1e-300),
            "z_sigmas": (m.damping_ratio - t["damping_ratio"]) / max(m.damping_std, 1e-300),
        })
    found = sum(1 for r in match.values() if det[r])
    # ---- flags ----
    inj = fld.injected_truth(structure, duration_s=result.simulated_s, seed=seed)
    raised = [(f.kind, f.subject) for f in result.flags]
    flags: dict[str, dict] = {}

    def tally(kind, injected, detected, false):
        d = flags.setdefault(kind, {"injected": 0, "detected": 0, "false": 0})
        d["injected"] += injected
        d["detected"] += detected
        d["false"] += false

    sensor_faults = inj.get("sensors", {})
    for fk, kind in SENSOR_KINDS.items():
        for n in names:
            has = n in sensor_faults and fk in sensor_faults[n]["kinds"]
            got = (kind, n) in raised
            if has and fk == "gain" and abs(math.log(sensor_faults[n]["gain_factor"])) < \
                    math.log(1.25):
                tally(kind, 0, 0, 0)  # within the check's tolerance: neither way
                continue
            if has and fk == "clipped" and _true_peak(structure, result, names.index(n),
                                                      fs) < sensor_faults[n]["clip_m_s2"]:
                tally(kind, 0, 0, 0)  # the test never reached the clip level
                continue
            tally(kind, int(has), int(has and got), int(got and not has and not (
                fk in ("gain", "flipped") and n in sensor_faults)))
    inv = {r: i for i, r in match.items()}
    for t in truth:
        i = inv.get(t["r"])
        got = i is not None and ("amplitude-dependent", f"mode {i + 1}") in raised
        has = abs(t.get("shift_pct", 0.0)) >= 1.0
        tally("amplitude-dependent", int(has), int(has and got),
              int(got and not t["nonlinear"]))
    dr = inj.get("drift", {})
    has = abs(dr.get("frequency_change_percent", 0.0)) >= 0.2
    got = any(k == "drift" for k, _ in raised)
    tally("drift", int(has), int(has and got), int(got and not dr))
    return {"detectable": int(det.sum()), "found": found,
            # per identified mode index: the truth's change between the survey's and the
            # dwell's amplitude (what the linearity check is scored against)
            "shift_pct": {i: truth[r]["shift_pct"] for i, r in match.items()
                          if "shift_pct" in truth[r]},
            "spurious": len(result.modes) - len(match), "rows": rows, "flags": flags,
            "missed": [t["frequency_hz"] for t in truth
                       if det[t["r"]] and t["r"] not in match.values()],
            "injected": inj}
