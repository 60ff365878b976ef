"""Automatic experimental modal analysis of a (simulated) structure.

1. **Survey** (``survey=``):

   * ``"multisine"`` — one broadband periodic multisine through the position controller
     over the whole range (``ema.multisine``): every line at once, the settle time from
     the structure's own decay (consecutive periods agree), noise from the period scatter;
   * ``"stepped"`` — a stepped sine on a geometric grid (a constant number of points per
     bandwidth at the grid's relative step);
   * ``"auto"`` (default) — the broadband survey first (it costs one transient for the
     whole range), then stepped-sine points only where the identification asks for them.

2. **Identification** — ``analysis.modal.identify``: common-denominator poles over model
   orders, automatic selection from the stabilisation diagram, a joint fit of all modes
   with residual terms weighted by the measured noise, and a residual check that names
   the bands and sensors the fit does not explain.
3. **Refinement** — where a mode's half-power band holds fewer than three points, or the
   fit leaves response unexplained, stepped-sine points are measured there, each settled
   for eight time constants ``1 / (zeta omega)`` of the modes near it, and the
   identification runs again (at most ``max_refinements`` times).  What stays
   unexplained is reported, never dropped.
4. **Tuned-sinusoidal dwells** (optional) — a modal-analysis plan (the ``*.txt`` format)
   of the identified modes run by the sequencer with the amplitude compensator; the
   displacement-to-force phase of each dwell is checked against -90 degrees.

Every stage's rig time is kept (``result.stages``).  The structure's response is kept
below ``max_response_m_s2`` at every sensor when the fit predicts it (zoom points and
dwells): a stepped sine at full exciter amplitude on a lightly damped resonance would
shake the structure far harder than a modal test needs.
"""

from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import dataclass, field

import numpy as np

from hydromodal.analysis.modal import FitMode, ModalFit, identify, mac
from hydromodal.config import RigConfig
from hydromodal.ema.multisine import MultisineSurvey, design_multisine, run_multisine
from hydromodal.ema.survey import (
    Survey,
    coarse_grid,
    envelope_amplitude,
    stepped_sine,
    window_frf,
)
from hydromodal.errors import RigError
from hydromodal.plant.compiled import P_M, plant_params
from hydromodal.plant.structure import Structure
from hydromodal.rig.base import Rig
from hydromodal.rig.simulated import SimulatedRig
from hydromodal.runtime.controller import Controller
from hydromodal.runtime.plan import parse_plan, plan_from_table
from hydromodal.runtime.sequencer import Sequencer

SURVEYS = ("auto", "multisine", "stepped")


@dataclass
class EmaSettings:
    """What an automatic EMA run may do (defaults for a 0-10 Hz civil structure)."""

    survey: str = "auto"
    line_spacing_hz: float = 0.02  #: multisine line spacing (period 2 / spacing)
    stepped_rel_step: float = 0.01  #: stepped-sine coarse grid, relative spacing
    max_refinements: int = 3
    max_response_m_s2: float = 2.0  #: structure response kept below this where predicted
    dwell: bool = True
    dwell_share: float = 0.6  #: dwell amplitude / exciter envelope (before the cap)
    max_refine_s: float = 1800.0  #: rig time the refinement rounds may use in all
    correct_input_delay: bool = True  #: take ``Rig.input_delay_s`` out of the FRF phase

    def validate(self) -> None:
        from hydromodal.errors import InputError

        if self.survey not in SURVEYS:
            raise InputError(f"--survey {self.survey!r}: one of {', '.join(SURVEYS)}")
        if not 0.001 <= self.line_spacing_hz <= 0.5:
            raise InputError(f"--line-spacing {self.line_spacing_hz:g} Hz outside "
                             "[0.001, 0.5] Hz")
        if not 0.001 <= self.stepped_rel_step <= 0.2:
            raise InputError(f"stepped relative step {self.stepped_rel_step:g} outside "
                             "[0.001, 0.2]")
        if not 0.01 <= self.max_response_m_s2 <= 100:
            raise InputError(f"--max-response {self.max_response_m_s2:g} m/s² outside "
                             "[0.01, 100] m/s²")


@dataclass
class EmaResult:
    """Everything an automatic EMA run found and did."""

    structure: str
    sensor_names: list[str]
    f_lo_hz: float
    f_hi_hz: float
    settings: EmaSettings
    survey: Survey
    fit: ModalFit
    modes: list[FitMode]
    dwells: list[dict]  #: per mode: phase, refined frequency, force, accelerance
    dwell_results: list[dict]
    plan_text: str
    events: list[dict]
    trips: list[dict]
    simulated_s: float
    wall_s: float
    multisine: MultisineSurvey | None = None
    lscf: dict = field(default_factory=dict)
    #: poles the fit needed but could not vouch for (confidence "low"): not modes
    candidates: list[FitMode] = field(default_factory=list)

    @property
    def stages(self) -> list[dict]:
        return self.survey.stages

    @property
    def mac_matrix(self) -> np.ndarray:
        s = [m.shape for m in self.modes]
        return np.array([[mac(a, b) for b in s] for a in s]) if s else np.empty((0, 0))

    @property
    def unexplained(self) -> list[dict]:
        return [u.to_json() for u in self.fit.unexplained]


MIN_POINTS = 12  #: fewest survey points the identification is asked to work with


def check_range(st: EmaSettings, f_lo: float, f_hi: float) -> None:
    """Refuse a range too narrow for the survey's grid (before anything moves)."""
    from hydromodal.errors import InputError

    if st.survey in ("auto", "multisine"):
        n = int((f_hi - f_lo) / st.line_spacing_hz)
        what = f"lines {st.line_spacing_hz:g} Hz apart (--line-spacing)"
    else:
        n = int(math.log(f_hi / f_lo) / math.log1p(st.stepped_rel_step))
        what = f"points {st.stepped_rel_step * 100:g} % apart (--step)"
    if n < MIN_POINTS:
        raise InputError(f"--range {f_lo:g}:{f_hi:g} Hz holds only {n} survey {what}; "
                         f"the identification needs at least {MIN_POINTS}: widen the range "
                         "or make the spacing finer")


def _stage(survey: Survey, name: str, ctl, t0: float, n0: int, wall0: float) -> None:
    survey.stages.append({"stage": name, "rig_time_s": ctl.time_s - t0,
                          "points": len(survey.freqs) - n0,
                          "wall_s": time.perf_counter() - wall0})


def split_confident(modes: list[FitMode]) -> tuple[list[FitMode], list[FitMode]]:
    """``(modes, candidates)``: poles graded "low" confidence (stable over few model orders
    or barely significant) are reported as candidates to measure again, not as modes.

    On the 50-structure validation suite with ``--survey auto`` no true mode was graded
    low (261 high, 4 medium); every extra pole of the biased stepped survey was.
    """
    return ([m for m in modes if m.confidence != "low"],
            [m for m in modes if m.confidence == "low"])


def settle_rule(modes: list[FitMode], n_tau: float = 8.0, floor_s: float = 1.0):
    """Settle time at ``f``: ``n_tau`` time constants of the modes near it.

    Each mode contributes ``n_tau tau_r`` weighted by a Lorentzian of its half-power
    bandwidth (1 on the resonance, 1/5 two half-bandwidths away), so points far from
    every mode settle for ``floor_s`` only.  Eight time constants leave e^-8 = 3e-4 of
    the step's transient: below the noise of a point at 70 dB SNR.
    """
    poles = [(m.frequency_hz, max(m.damping_ratio, 1e-4)) for m in modes]

    def settle(f: float) -> float:
        t = floor_s
        for fr, z in poles:
            tau = 1.0 / (z * 2 * math.pi * fr)
            x = (f - fr) / (z * fr)
            t = max(t, n_tau * tau / (1.0 + x * x))
        return t

    return settle


def plan_refinement(fit: ModalFit, freqs: np.ndarray, f_lo: float, f_hi: float,
                    remeasure_near_modes: bool = False) -> list[float]:
    """Frequencies to measure next: modes the data pins down loosely (a 1-sigma damping
    above 2 % of itself or frequency above 0.02 %, from the fit's covariance), and the
    regions the fit leaves unexplained.  A mode the fit pins down needs no more points,
    however few it has in its half-power band.

    ``remeasure_near_modes`` (after a stepped coarse pass): the points already measured
    within four half-bandwidths of a mode are measured again, now settled for the mode's
    decay; the better point replaces the coarse one (:meth:`Survey.kept`).  A coarse
    point near a lightly damped mode keeps a few per cent of its transient.
    """
    targets: list[float] = []
    for m in fit.modes:
        b = m.damping_ratio * m.frequency_hz  # half of the half-power bandwidth
        uncertain = not (m.damping_std <= 0.02 * m.damping_ratio
                         and m.frequency_std_hz <= 2e-4 * m.frequency_hz)
        if uncertain:
            targets += [m.frequency_hz + b * k for k in (-2.0, -1.0, -0.5, 0.0, 0.5, 1.0, 2.0)]
    have = np.asarray(freqs, float)
    mids: list[float] = []
    for u in fit.unexplained:
        # halve the spacing there: midpoints between the points in (and next to) the band
        lo, hi = float(u.f_lo_hz), float(u.f_hi_hz)
        i0 = max(int(np.searchsorted(have, lo)) - 1, 0)
        i1 = min(int(np.searchsorted(have, hi, side="right")) + 1, have.size)
        pts = have[i0:i1]
        if pts.size >= 2:
            mids += list(0.5 * (pts[1:] + pts[:-1]))
        else:
            mids += list(np.linspace(lo * 0.995, hi * 1.005, 7))
    out: list[float] = []
    for t in sorted(targets):
        if not (f_lo <= t <= f_hi):
            continue
        tol = 0.15 * min(m.damping_ratio * m.frequency_hz for m in fit.modes)
        if have.size and np.min(np.abs(have - t)) < tol:
            continue
        if out and abs(out[-1] - t) < tol:
            continue
        out.append(round(float(t), 6))
    out += [round(float(t), 6) for t in mids if f_lo <= t <= f_hi]
    if remeasure_near_modes:
        out += [float(v) for v in have if any(
            abs(v - m.frequency_hz) <= 4 * m.damping_ratio * m.frequency_hz
            for m in fit.modes)]
    return sorted(set(out))


def response_share(fit: ModalFit | None, cfg: RigConfig, f: float, limit_m_s2: float,
                   share: float = 1.0) -> float:
    """Share of the envelope amplitude that keeps the predicted response under the limit."""
    if fit is None or not fit.modes:
        return share
    m_moving = float(plant_params(cfg)[P_M])
    w = 2 * math.pi * f
    force = m_moving * w * w * share * envelope_amplitude(cfg, f)
    resp = float(np.max(np.abs(fit.synthesise(np.array([f]))[:, 0]))) * force
    return share * min(1.0, limit_m_s2 / resp) if resp > 0 else share


def run_ema(cfg: RigConfig, structure: Structure, f_lo: float = 1.0, f_hi: float = 10.0,
            settings: EmaSettings | None = None, recorder=None, survey_recorder=None,
            progress=None, rig: Rig | None = None) -> EmaResult:
    """The whole automatic test: survey, identification, refinement, tuned dwells.

    ``rig`` is the exciter on ``structure`` — any rig whose :attr:`~Rig.extra_fields`
    are ``force`` and one ``acc_<sensor>`` per sensor of the structure, in its order
    (the simulated structure rig, or a DAQmx rig built for the structure: ``ema run
    --rig``); a fresh ``SimulatedRig(cfg, structure=structure)`` when omitted.  Its
    lifecycle is the caller's.
    """
    st = settings or EmaSettings()
    st.validate()
    check_range(st, f_lo, f_hi)
    t_wall = time.perf_counter()
    if rig is None:
        rig = SimulatedRig(cfg, structure=structure)
    want = ("force", *[f"acc_{n}" for n in structure.sensor_names])
    if tuple(rig.extra_fields) != want:
        raise RigError(f"{type(rig).__name__} records {', '.join(rig.extra_fields) or 'no'} "
                       f"extra rows; the EMA of {structure.name!r} needs "
                       f"{', '.join(want)}")
    ctl = Controller(cfg, rig=rig)
    names = structure.sensor_names
    ns = len(names)
    say = progress or (lambda *a: None)
    if survey_recorder is not None:  # every block of the test, from the first on
        ctl.add_listener(survey_recorder.append)
    ctl.advance(0.05)
    ctl.start_motion()
    ctl.advance(0.1)
    survey = Survey(input_delay_s=rig.input_delay_s() if st.correct_input_delay else ())
    ms: MultisineSurvey | None = None
    lscf: dict = {}
    # ---- 1. survey ------------------------------------------------------------------
    t0, n0, w0 = ctl.time_s, 0, time.perf_counter()
    if st.survey in ("auto", "multisine"):
        say("multisine", 0, 1, f_lo)
        design = design_multisine(cfg, f_lo, f_hi, st.line_spacing_hz)
        if survey_recorder is not None:
            survey_recorder.mark("multisine", f_lo, f_hi, design=design)
        ms = run_multisine(ctl, design, ns)
        for j, f in enumerate(ms.freqs):
            survey.add(f, ms.h[:, j], ms.noise[:, j], ms.force_n[j], 1.0 - float(
                np.min(ms.coherence[:, j])), 0.0, "multisine")
        _stage(survey, "multisine", ctl, t0, n0, w0)
        say("multisine", 1, 1, f_hi)
        lscf = lscf_check(ms.freqs, ms.h)
    else:
        grid = coarse_grid(f_lo, f_hi, st.stepped_rel_step)
        if survey_recorder is not None:
            survey_recorder.mark("stepped", f_lo, f_hi)
        stepped_sine(ctl, grid, ns, survey, lambda f: 2.0,
                     progress=lambda i, n, f: say("stepped", i, n, f))
        _stage(survey, "stepped", ctl, t0, n0, w0)
    f, h, noise = survey.arrays()
    fit = identify(f, h, noise=noise, f_lo=f_lo, f_hi=f_hi, sensor_names=names)
    # ---- 2. refinement ----------------------------------------------------------------
    if st.survey != "multisine":
        t_refine = ctl.time_s
        for it in range(st.max_refinements):
            if ctl.time_s - t_refine > st.max_refine_s:
                break
            targets = plan_refinement(fit, f, f_lo, f_hi,
                                      remeasure_near_modes=st.survey == "stepped" and it == 0)
            if not targets:
                break
            t0, n0, w0 = ctl.time_s, len(survey.freqs), time.perf_counter()
            if survey_recorder is not None:
                survey_recorder.mark(f"refine {it + 1}", targets[0], targets[-1])
            settle = settle_rule(fit.modes)
            for tf in targets:
                share = response_share(fit, cfg, tf, st.max_response_m_s2)
                stepped_sine(ctl, [tf], ns, survey, settle, amplitude_share=share,
                             source=f"refine {it + 1}")
                say(f"refine {it + 1}", len(survey.freqs) - n0, len(targets), tf)
            _stage(survey, f"refine {it + 1}", ctl, t0, n0, w0)
            f, h, noise = survey.arrays()
            fit = identify(f, h, noise=noise, f_lo=f_lo, f_hi=f_hi, sensor_names=names)
    if ctl.running:
        ctl.stop_signal()
        ctl.run_until(lambda c: not c.running, 30.0)
    modes, candidates = split_confident(fit.modes)
    # ---- 3. tuned dwells ----------------------------------------------------------------
    dwells: list[dict] = [{} for _ in modes]
    dwell_results: list[dict] = []
    plan_text = ""
    if st.dwell and modes:
        t0, n0, w0 = ctl.time_s, len(survey.freqs), time.perf_counter()
        plan_text, dwell_results = _tuned_dwells(ctl, cfg, fit, modes, dwells, ns, st,
                                                 recorder, say)
        _stage(survey, "dwells", ctl, t0, n0, w0)
    ctl.shutdown()
    if recorder is not None:
        recorder.add_events(ctl.events)
    return EmaResult(structure.name, names, f_lo, f_hi, st, survey, fit, modes, dwells,
                     dwell_results, plan_text, [e.to_json() for e in ctl.events],
                     [e.to_json() for e in ctl.events if e.trip], ctl.time_s,
                     time.perf_counter() - t_wall, ms, lscf, candidates)


def _tuned_dwells(ctl: Controller, cfg: RigConfig, fit: ModalFit, modes: list[FitMode],
                  dwells: list[dict], ns: int, st: EmaSettings, recorder, say):
    """Run the identified modes as a plan of compensated sine dwells."""
    rows = []
    for m in modes:
        share = response_share(fit, cfg, m.frequency_hz, st.max_response_m_s2,
                               st.dwell_share)
        amp = share * envelope_amplitude(cfg, m.frequency_hz)
        rows.append((m.frequency_hz, max(amp * 1e3, 0.01)))
    plan_text = plan_from_table(rows, "hydromodal ema: tuned-sinusoidal dwells on the "
                                      "identified modes")
    slow = max(1.0 / (2 * math.pi * m.frequency_hz * m.damping_ratio) for m in modes)
    dcfg = dataclasses.replace(
        cfg, sequencer=dataclasses.replace(cfg.sequencer, settle_min_s=min(5 * slow, 300.0),
                                           dwell_min_s=10.0),
        compensator=dataclasses.replace(cfg.compensator, ratio_min=0.5,
                                        ratio_max=1.0 / st.dwell_share))
    plan = parse_plan(plan_text, dcfg, "ema-dwell-plan.txt")
    ctl.set_compensator_range(dcfg.compensator.ratio_min, dcfg.compensator.ratio_max)
    fs = cfg.controller.rate_hz

    def on_dwell(mode, data):
        hk, _noise, fa = window_frf(data, ns, fs, mode.frequency_hz)
        m = modes[mode.index - 1]
        k = int(np.argmax(np.abs(m.shape)))
        # displacement = -accel / w^2: its phase to the force, the sign of phi_k phi_mount
        # (this sensor's modal constant) removed
        ph = math.degrees(np.angle(-hk[k] * np.sign(m.modal_constants[k] or 1.0)))
        ph = (ph + 180) % 360 - 180
        dwells[mode.index - 1] = {
            "phase_deg": ph,
            "refined_frequency_hz": mode.frequency_hz * (
                1 + m.damping_ratio * math.radians(ph + 90.0)),
            "force_n": fa, "accelerance": [complex(v) for v in hk]}
        if recorder is not None:
            recorder.append(data)

    seq = Sequencer(ctl, compensate=True, on_dwell=on_dwell, settings=dcfg.sequencer,
                    progress=lambda i, n, ph, info: say(f"dwell {ph}", i, n,
                                                        info.get("frequency_hz", 0.0)),
                    on_mode=(lambda r: recorder.add_mode(r.recorder_row())) if recorder else None)
    results = seq.run(plan)
    return plan_text, [r.to_json() for r in results]


def lscf_check(freqs: np.ndarray, h: np.ndarray, order: int = 40) -> dict:
    """sdypy-EMA's LSCF on the uniform multisine grid: the independent cross-check.

    The poles come from the library at its highest order; those with a physical damping
    ratio (0 < zeta < 0.2) inside the band are kept for the report's comparison.
    sdypy-EMA's own pole picking needs an interactive or tolerance-tuned selection, which
    rejects lightly damped poles (docs/model-notes.md §19); the comparison is ours.
    """
    import warnings

    try:
        import sdypy.EMA as sdy

        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            model = sdy.Model(frf=h, freq=freqs, lower=float(freqs[0]),
                              upper=float(freqs[-1]), pol_order_high=order,
                              frf_type="accelerance")
            model.get_poles(show_progress=False)
        poles = np.asarray(model.all_poles[-1])
    except Exception as exc:  # noqa: BLE001 - a failed cross-check is reported, not fatal
        return {"error": str(exc), "poles": []}
    fn = np.abs(poles) / (2 * math.pi)
    zeta = -poles.real / np.abs(poles)
    ok = (zeta > 0) & (zeta < 0.2) & (fn >= freqs[0]) & (fn <= freqs[-1])
    pairs = sorted({(round(float(a), 6), round(float(b), 6)) for a, b in zip(fn[ok], zeta[ok],
                                                                           strict=True)})
    stab = [(i + 1, np.abs(np.asarray(p)) / (2 * math.pi)) for i, p in
            enumerate(model.all_poles)]
    return {"poles": pairs, "stabilisation": stab, "order": order}


def lscf_nearest(lscf: dict, f: float) -> tuple[float, float]:
    """The cross-check's pole nearest ``f`` (NaN when it has none)."""
    poles = lscf.get("poles") or []
    if not poles:
        return math.nan, math.nan
    j = int(np.argmin([abs(p[0] - f) for p in poles]))
    return poles[j]


def compare_with_truth(result: EmaResult, structure: Structure) -> list[dict]:
    """Each identified mode beside the nearest true mode (the twin knows the truth)."""
    truth = structure.shape_matrix()  # (S, R)
    rows = []
    for m in result.modes:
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
