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
   of the identified modes, each row run by the sequencer on its own settings, settled
   from the identified poles (the mode's own build-up extrapolated from five short
   windows, no compensator); the displacement-to-force phase of each dwell is checked
   against -90 degrees within :data:`PHASE_TOLERANCE_DEG` and flagged with its reason
   when it is not (docs/model-notes.md §26).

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
from hydromodal.ema import checks
from hydromodal.ema.checks import Flag, mode_index
from hydromodal.ema.multisine import MultisineSurvey, design_multisine, run_multisine
from hydromodal.ema.survey import (
    Survey,
    coarse_grid,
    envelope_amplitude,
    stepped_sine,
    window_phasors,
)
from hydromodal.errors import RigError
from hydromodal.plant.compiled import plant_params
from hydromodal.plant.structure import Structure
from hydromodal.rig.base import Rig, extra_rows
from hydromodal.rig.factory import make_twin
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
    #: uncertainty target (2 sigma, relative): the multisine averages until every mode
    #: that can reach it in ``max_survey_s`` does (docs/model-notes.md §30)
    sigma_target_f_pct: float = 0.1
    sigma_target_zeta_pct: float = 10.0
    max_survey_s: float = 600.0  #: rig time the multisine survey may use
    #: the tuned dwells' rig time, at most this share of the test's time before them (the
    #: rest, the survey at its least and its refinement); a mode whose dwell would not
    #: fit is left undwelled and named (docs/model-notes.md §37)
    dwell_budget: float = 0.4
    #: the second force level's dwells (the homogeneity check), at most this share of
    #: the same time; 0: one level, the survey against the dwell (model-notes §43)
    linearity_budget: float = 0.0
    rest_s: float = 20.0  #: ambient measured at rest, the exciter holding still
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
        if not 0.001 <= self.sigma_target_f_pct <= 10:
            raise InputError(f"--sigma-target frequency {self.sigma_target_f_pct:g} % "
                             "outside [0.001, 10] %")
        if not 0.1 <= self.sigma_target_zeta_pct <= 100:
            raise InputError(f"--sigma-target damping {self.sigma_target_zeta_pct:g} % "
                             "outside [0.1, 100] %")
        if not 60 <= self.max_survey_s <= 36000:
            raise InputError(f"--max-survey {self.max_survey_s:g} s outside [60, 36000] s")
        if not 0 <= self.dwell_budget <= 10:
            raise InputError(f"--dwell-budget {self.dwell_budget:g} outside [0, 10] (a "
                             "share of the survey's rig time)")
        if not 0 <= self.linearity_budget <= 10:
            raise InputError(f"--linearity-budget {self.linearity_budget:g} outside "
                             "[0, 10] (a share of the survey's rig time)")
        if not 0 <= self.rest_s <= 600:
            raise InputError(f"--rest {self.rest_s:g} s outside [0, 600] s")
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
    #: what the field checks found (:mod:`hydromodal.ema.checks`)
    flags: list[Flag] = field(default_factory=list)
    #: the figures behind them: ambient, drift, linearity, the uncertainty target
    checks: dict = field(default_factory=dict)
    #: sensors left out of the fit (dead, clipped)
    excluded: list[str] = field(default_factory=list)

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
#: the multisine survey at its least, in periods (a transient one and ``run_multisine``'s
#: minimum average): the refinement and dwell budgets are shares of it, so an ambient
#: load that lengthens the averaging does not lengthen them (docs/model-notes.md §37)
NOMINAL_PERIODS = 4
#: the at-rest record is taken in pieces this long [s] (5 s: 0.2 Hz resolution, below
#: the 1 Hz band edge's share of a 1-10 Hz band)
REST_PIECE_S = 5.0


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
    m_moving = plant_params(cfg).m
    w = 2 * math.pi * f
    force = m_moving * w * w * share * envelope_amplitude(cfg, f)
    resp = float(np.max(np.abs(fit.synthesise(np.array([f]))[:, 0]))) * force
    return share * min(1.0, limit_m_s2 / resp) if resp > 0 else share


@dataclass
class _Run:
    """What the stages of one :func:`run_ema` share: the rig's controller, the settings,
    the survey so far, the sensors kept and the field checks' flags and figures."""

    cfg: RigConfig
    structure: Structure
    st: EmaSettings
    ctl: Controller
    survey: Survey
    f_lo: float
    f_hi: float
    say: object
    survey_recorder: object = None
    keep: list[int] = field(default_factory=list)
    flags: list[Flag] = field(default_factory=list)
    info: dict = field(default_factory=dict)
    ms: MultisineSurvey | None = None
    nominal_s: float = 0.0  #: the multisine at its least (budgets are shares of it)
    extra_s: float = 0.0  #: the averaging an ambient load asked for beyond it
    t_ms0: float = 0.0  #: the multisine's start [s of rig time]
    lscf: dict = field(default_factory=dict)
    #: per mode kept, the ambient's channel-coherent noise factor (multisine only)
    coh: list[float] = field(default_factory=list)

    @property
    def names(self) -> list[str]:
        return self.structure.sensor_names

    @property
    def fs(self) -> float:
        return self.cfg.controller.rate_hz

    def fit_kept(self, f, h, noise) -> ModalFit:
        """Identify on the sensors kept (the modes' per-sensor arrays are theirs until
        the end of the run, when they are given back at every sensor)."""
        return identify(f, h[self.keep], noise=noise[self.keep], f_lo=self.f_lo,
                        f_hi=self.f_hi, sensor_names=[self.names[k] for k in self.keep])

    def identify_all(self, f, h, noise) -> ModalFit:
        """Identify on every channel given (the survey's own checks)."""
        return identify(f, h, noise=noise, f_lo=self.f_lo, f_hi=self.f_hi)


def run_ema(cfg: RigConfig, structure: Structure, f_lo: float = 1.0, f_hi: float = 10.0,
            settings: EmaSettings | None = None, recorder=None, survey_recorder=None,
            progress=None, rig: Rig | None = None, on_controller=None) -> EmaResult:
    """The whole automatic test: survey, identification, refinement, tuned dwells.

    ``rig`` is the exciter on ``structure`` — any rig whose :attr:`~Rig.extra_fields`
    are ``force`` and one ``acc_<sensor>`` per sensor of the structure, in its order
    (the simulated structure rig, or a DAQmx rig built for the structure: ``ema run
    --rig``); a fresh twin ``make_twin(cfg, structure=structure)`` when omitted.  Its
    lifecycle is the caller's.  ``on_controller`` (optional) is called with the test's
    :class:`Controller` before anything moves (the panel's EMA page: its live view, Abort
    and E-stop hooks).
    """
    st = settings or EmaSettings()
    st.validate()
    check_range(st, f_lo, f_hi)
    t_wall = time.perf_counter()
    if rig is None:
        rig = make_twin(cfg, structure=structure)
    want = ("force", *[f"acc_{n}" for n in structure.sensor_names])
    if tuple(rig.extra_fields) != want:
        raise RigError(f"{type(rig).__name__} records {', '.join(rig.extra_fields) or 'no'} "
                       f"extra rows; the EMA of {structure.name!r} needs "
                       f"{', '.join(want)}")
    ctl = Controller(cfg, rig=rig)
    if on_controller is not None:
        on_controller(ctl)
    names = structure.sensor_names
    ns = len(names)
    say = progress or (lambda *a: None)
    if survey_recorder is not None:  # every block of the test, from the first on
        ctl.add_listener(survey_recorder.append)
    ctl.advance(0.05)
    ctl.start_motion()
    ctl.advance(0.1)
    survey = Survey(input_delay_s=rig.input_delay_s() if st.correct_input_delay else ())
    run = _Run(cfg, structure, st, ctl, survey, f_lo, f_hi, say, survey_recorder,
               keep=list(range(ns)))
    # ---- 0. at rest: what the structure does without the exciter (ambient) ---------
    rest_rms = _at_rest(run)
    # ---- 1. survey ------------------------------------------------------------------
    _survey_stage(run, rest_rms)
    f, h, noise = survey.arrays()
    fit = run.fit_kept(f, h, noise)
    fit_survey = fit  # the survey's own fit: the refinement's points come later and
    # at another amplitude (see checks.consistency)
    # ---- 2. refinement ----------------------------------------------------------------
    if st.survey != "multisine":
        fit = _refine(run, fit, f)
    run.info["fit_end_s"] = ctl.time_s  # the fitted data's last point
    if ctl.running:
        ctl.stop_signal()
        ctl.run_until(lambda c: not c.running, 30.0)
    modes, candidates = _modes_of(run, fit, fit_survey)
    # ---- 3. tuned dwells ----------------------------------------------------------------
    dwells: list[dict] = [{} for _ in modes]
    dwell_results: list[dict] = []
    plan_text = ""
    if st.dwell and modes:
        t0, n0, w0 = ctl.time_s, len(survey.freqs), time.perf_counter()
        plan_text, dwell_results = _tuned_dwells(ctl, cfg, fit, modes, dwells, ns, st,
                                                 recorder, say, run.ms, run.keep,
                                                 survey.delay_correction, run.extra_s)
        _stage(survey, "dwells", ctl, t0, n0, w0)
        run.flags += checks.dwell_clip_flags(names, dwells, {
            fl.subject for fl in run.flags if fl.kind == "sensor-clipped"})
    # ---- 4. field checks that need the fit: drift, linearity; honest sigmas --------
    if run.ms is not None and modes:
        modes = _field_checks(run, fit, modes, dwells, test_s=ctl.time_s)
    if run.info.get("consistency"):  # moved by the refinement: as the survey measured it
        modes = checks.given_as_surveyed(modes, run.info["consistency"],
                                         run.info.get("coherent_noise_factor"))
    ctl.shutdown()
    keep = run.keep
    if len(keep) < ns:  # per-sensor arrays at every sensor again (0 where left out)
        modes = [_widen_to(m, keep, ns) for m in modes]
        candidates = [_widen_to(m, keep, ns) for m in candidates]
    if recorder is not None:
        recorder.add_events(ctl.events)
    return EmaResult(structure.name, names, f_lo, f_hi, st, survey, fit, modes, dwells,
                     dwell_results, plan_text, [e.to_json() for e in ctl.events],
                     [e.to_json() for e in ctl.events if e.trip], ctl.time_s,
                     time.perf_counter() - t_wall, run.ms, run.lscf, candidates, run.flags,
                     run.info, [n for k, n in enumerate(names) if k not in keep])


def _at_rest(run: _Run) -> np.ndarray:
    """(S,) rms acceleration in the band with the exciter at rest (zeros when the
    settings ask for no rest record)."""
    ctl, st, ns = run.ctl, run.st, len(run.names)
    if st.rest_s <= 0:
        return np.zeros(ns)
    t0, w0 = ctl.time_s, time.perf_counter()
    run.say("at rest", 0, 1, run.f_lo)
    # in pieces of at most REST_PIECE_S, the band power averaged over them (500
    # sensors for 20 s at 5 kHz would hold 0.4 GB of record and its spectrum)
    n_pieces = max(1, math.ceil(st.rest_s / REST_PIECE_S))
    power = np.zeros(ns)
    for _ in range(n_pieces):
        ctl.start_capture()
        ctl.advance(st.rest_s / n_pieces)
        blk = ctl.stop_capture()
        power += checks.band_rms(extra_rows(blk)[1:1 + ns], run.fs, run.f_lo,
                                 run.f_hi) ** 2
        del blk
    _stage(run.survey, "at rest", ctl, t0, 0, w0)
    return np.sqrt(power / n_pieces)


def _survey_stage(run: _Run, rest_rms: np.ndarray) -> None:
    """The broadband survey (multisine, with the sensor and ambient checks that choose
    the sensors kept) or the stepped one, into ``run.survey``."""
    ctl, st, survey, say = run.ctl, run.st, run.survey, run.say
    f_lo, f_hi, names, ns = run.f_lo, run.f_hi, run.names, len(run.names)
    t0, n0, w0 = ctl.time_s, len(survey.freqs), time.perf_counter()
    if st.survey not in ("auto", "multisine"):
        grid = coarse_grid(f_lo, f_hi, st.stepped_rel_step)
        if run.survey_recorder is not None:
            run.survey_recorder.mark("stepped", f_lo, f_hi)
        stepped_sine(ctl, grid, ns, survey, lambda f: 2.0,
                     progress=lambda i, n, f: say("stepped", i, n, f))
        _stage(survey, "stepped", ctl, t0, n0, w0)
        return
    say("multisine", 0, 1, f_lo)
    design = design_multisine(run.cfg, f_lo, f_hi, st.line_spacing_hz)
    if run.survey_recorder is not None:
        run.survey_recorder.mark("multisine", f_lo, f_hi, design=design)
    target = _SigmaTarget(st, design.period_s, run.identify_all)
    run.t_ms0 = ctl.time_s
    ms = run.ms = run_multisine(ctl, design, ns, max_time_s=st.max_survey_s, enough=target)
    run.info["survey_mid_s"] = run.t_ms0 + float(np.mean(ms.period_t_s))
    # the survey at its least: a transient period and the minimum averaged
    run.nominal_s = min(ms.rig_time_s, NOMINAL_PERIODS * design.period_s)
    run.extra_s = ms.rig_time_s - run.nominal_s  # the averaging the ambient asked for
    for j, f in enumerate(ms.freqs):
        survey.add(f, ms.h[:, j], ms.noise[:, j], ms.force_n[j], 1.0 - float(
            np.min(ms.coherence[:, j])), 0.0, "multisine")
    _stage(survey, "multisine", ctl, t0, n0, w0)
    say("multisine", 1, 1, f_hi)
    # sensors first: a dead or clipped channel is left out of every fit
    sensors = run.structure.sensors
    run.flags += checks.sensor_flags(names, [s.range_m_s2 for s in sensors], ms.channels,
                                     checks.line_snr(ms),
                                     [s.noise_density * math.sqrt(run.fs / 2)
                                      for s in sensors])
    bad = {fl.subject for fl in run.flags if fl.kind in checks.EXCLUDING}
    run.keep = [k for k in range(ns) if names[k] not in bad]
    if not run.keep:
        raise RigError("every accelerometer channel is dead or clipped: "
                       + "; ".join(fl.message for fl in run.flags))
    amb, run.info["ambient"] = checks.ambient_flags(names, rest_rms, ms, run.keep)
    run.flags += amb
    run.info["sigma_target"] = target.summary(ms)
    run.flags += target.flags
    run.lscf = lscf_check(ms.freqs, ms.h[run.keep])


def _refine(run: _Run, fit: ModalFit, f: np.ndarray) -> ModalFit:
    """Stepped sines where the fit asks for them (near the modes, the unexplained
    regions), round after round within the refinement's budget; the fit on it all."""
    ctl, st, survey, say = run.ctl, run.st, run.survey, run.say
    t_refine = ctl.time_s
    # after a broadband survey the zoom may cost at most half what it cost: under
    # an ambient load no stepped point reaches the clean world's sigma, and the
    # rounds would go on asking for more (a 0.35 ambient ratio: 57 min of zoom)
    # -- of what the survey costs at its least (the averaging an ambient load asks
    # for is not a reason to zoom longer: field and clean tests stay comparable)
    budget = st.max_refine_s if run.ms is None else min(st.max_refine_s,
                                                         0.5 * run.nominal_s)
    ns = len(run.names)
    for it in range(st.max_refinements):
        if ctl.time_s - t_refine > budget:
            break
        targets = plan_refinement(fit, f, run.f_lo, run.f_hi,
                                  remeasure_near_modes=st.survey == "stepped" and it == 0)
        if not targets:
            break
        t0, n0, w0 = ctl.time_s, len(survey.freqs), time.perf_counter()
        if run.survey_recorder is not None:
            run.survey_recorder.mark(f"refine {it + 1}", targets[0], targets[-1])
        settle = settle_rule(fit.modes)
        for tf in targets:
            # a point is measured only when it fits the budget whole (its settle at
            # a lightly damped mode can be minutes)
            cost = min(settle(tf), 180.0) + 3 * max(2, math.ceil(0.5 * tf)) / tf
            if ctl.time_s - t_refine + cost > budget:
                break
            share = response_share(fit, run.cfg, tf, st.max_response_m_s2)
            # and it may not run past it: a point that does not converge (an
            # ambient load) ends at the budget, its scatter in its noise
            stepped_sine(ctl, [tf], ns, survey, settle, amplitude_share=share,
                         source=f"refine {it + 1}", max_settle_s=min(
                             180.0, budget - (ctl.time_s - t_refine)))
            say(f"refine {it + 1}", len(survey.freqs) - n0, len(targets), tf)
        if len(survey.freqs) == n0:  # the budget left held no point: done
            break
        _stage(survey, f"refine {it + 1}", ctl, t0, n0, w0)
        f, h, noise = survey.arrays()
        fit = run.fit_kept(f, h, noise)
    return fit


def _modes_of(run: _Run, fit: ModalFit, fit_survey: ModalFit
              ) -> tuple[list[FitMode], list[FitMode]]:
    """``(modes, candidates)`` of the fit, after the survey's consistency and the
    location checks (model-notes §40), with the flags that need the modes."""
    modes, candidates = split_confident(fit.modes)
    info, ms = run.info, run.ms
    coh = None if ms is None else [checks.coherent_noise_factor(
        ms, run.keep, m.frequency_hz, m.damping_ratio) for m in modes]
    if fit is not fit_survey and modes:
        # the fit's own sigmas, not the ambient's coherent factor: a move within the
        # ambient's scatter only gives the survey's own estimate, with its larger sigma
        # (with the factor: 1 spurious mode and 3 coverage losses on 8 field seeds)
        info["consistency"] = checks.consistency(modes, fit_survey.modes)
    if ms is not None:  # before the dwells: none is spent on a mode not kept
        # judged as they will be given (the dwells and the field checks use the joint
        # fit's poles; the survey's values replace them at the end, run_ema)
        kept, loose = checks.undetermined(checks.given_as_surveyed(
            modes, info.get("consistency", {})), coh)
        modes, candidates = [modes[i] for i in kept], candidates + loose
        run.coh = [coh[i] for i in kept]
        info["undetermined_hz"] = [m.frequency_hz for m in loose]
        if "consistency" in info:  # its keys are the modes' indices
            info["consistency"] = {n: info["consistency"][i] for n, i in enumerate(kept)
                                   if i in info["consistency"]}
    run.flags += checks.unreachable_flag(ms, run.keep, run.names, len(modes),
                                         run.st.max_survey_s)
    run.flags += checks.shape_flags(modes, run.structure, run.keep)
    run.flags += checks.driving_point_flags(modes, run.structure, run.keep)
    return modes, candidates


def _field_checks(run: _Run, fit: ModalFit, modes: list[FitMode], dwells: list[dict],
                  test_s: float) -> list[FitMode]:
    """Drift and linearity flags, and the modes with sigmas that carry the ambient load
    and the drift (:func:`checks.widen`)."""
    ms, keep, info = run.ms, run.keep, run.info
    # an ambient load's noise is the same on every channel: every sigma of a fit
    # over the channels is too small by this factor (the drift and linearity tests
    # compare such sigmas too); computed for these modes by _modes_of
    coh = info["coherent_noise_factor"] = run.coh
    dr, info["drift"] = checks.drift_flags(
        ms, modes, run.identify_all, test_s, keep, coh,
        fit_span_s=info.get("fit_end_s", run.t_ms0) - run.t_ms0)
    run.flags += dr
    fl, info["linearity"] = checks.linearity_flags(
        fit, modes, [_kept_dwell(d, keep) for d in dwells], ms.freqs, ms.force_n,
        info["drift"], info["survey_mid_s"], coh)
    run.flags += fl
    return checks.widen(modes, info["drift"], coh)


def _widen_to(m: FitMode, keep: list[int], ns: int) -> FitMode:
    """``m`` with its per-sensor arrays at every one of ``ns`` sensors (0 where not
    kept)."""
    def full(v, dtype):
        out = np.zeros(ns, dtype)
        out[keep] = v
        return out

    return dataclasses.replace(m, shape=full(m.shape, float),
                               residues=full(m.residues, complex),
                               modal_constants=full(m.modal_constants, float))


def _kept_dwell(d: dict, keep: list[int]) -> dict:
    """A dwell's FRF and noise at the kept sensors only (what the fit was made on)."""
    if not d or "accelerance" not in d:
        return d
    out = dict(d)
    out["accelerance"] = np.asarray(d["accelerance"])[keep]
    if d.get("noise") is not None:
        out["noise"] = np.asarray(d["noise"])[keep]
    if isinstance(d.get("low"), dict):  # the second force level's dwell, the same way
        out["low"] = _kept_dwell(d["low"], keep)
    return out


#: the survey's ambient-to-exciter response ratio (:func:`checks.ambient_ratio`) from
#: which unconfirmed poles keep the multisine averaging (docs/model-notes.md §30)
AMBIENT_AVERAGE_RATIO = 0.1


class _SigmaTarget:
    """The multisine's stopping rule under ambient load: average until every mode that
    can reach the 2-sigma target within the survey's rig time does.

    After each period (once the minimum is averaged) the periods so far are identified;
    a mode's sigma falls as ``1 / sqrt(P)``, so the periods it needs are
    ``P (2 sigma / target)^2``.  Modes that cannot reach the target within
    ``max_survey_s`` are averaged as long as it allows (the closest the budget gets
    them) and named in :attr:`flags` with the rig time (or the force, at the time
    allowed) they would need.  A mode whose need grew by more than a third since the
    last period holds nothing up: its sigma does not fall as the noise's would (a drift
    or a nonlinearity, which averaging cannot remove).
    """

    def __init__(self, st: EmaSettings, period_s: float, identify_fn) -> None:
        self.st, self.period_s, self.identify_fn = st, period_s, identify_fn
        self.flags: list[Flag] = []
        self.need: dict = {}
        self.futile: set[float] = set()
        self.low = self.confident = 0

    def _needs(self, ms: MultisineSurvey) -> list[tuple[FitMode, float]]:
        fit = self.identify_fn(ms.freqs, ms.h, ms.noise)
        out = []
        self.low = sum(m.confidence == "low" for m in fit.modes)
        self.confident = len(fit.modes) - self.low
        for m in fit.modes:
            if m.confidence == "low":
                continue
            rf = 2 * m.frequency_std_hz / m.frequency_hz / (self.st.sigma_target_f_pct / 100)
            rz = 2 * m.damping_std / m.damping_ratio / (self.st.sigma_target_zeta_pct / 100)
            out.append((m, ms.periods_averaged * max(rf, rz, 0.0) ** 2))
        return out

    def __call__(self, ms: MultisineSurvey) -> bool:
        left = (self.st.max_survey_s - ms.rig_time_s) / self.period_s
        go_on = False
        last, self.need = self.need, {}
        for m, p_need in self._needs(ms):
            f = round(m.frequency_hz, 6)
            prev = [v for k, v in last.items()
                    if abs(k - f) <= 3 * max(m.damping_ratio, 1e-3) * f]
            if prev and p_need > 1.33 * prev[0]:
                self.futile.add(f)
            if any(abs(k - f) <= 3 * max(m.damping_ratio, 1e-3) * f for k in self.futile):
                self.need[f] = p_need
                continue
            self.need[f] = p_need
            # a mode the budget cannot bring to the target is still brought as close
            # as the budget allows (it is flagged with what it would need)
            if p_need > ms.periods_averaged and left >= 1:
                go_on = True
        # under an ambient load a mode still unconfirmed (or none found at all) may
        # come out of the noise with more periods: average on within the budget
        if left >= 1 and (self.low or not self.confident) and float(
                np.max(checks.ambient_ratio(ms)[2])) >= AMBIENT_AVERAGE_RATIO:
            go_on = True
        return not go_on

    def summary(self, ms: MultisineSurvey) -> dict:
        """What the survey reached; flags for the modes that could not."""
        p = ms.periods_averaged
        for f, p_need in sorted(self.need.items()):
            if p_need > p * 1.05 and f in self.futile:
                self.flags.append(Flag(
                    "sigma-target", f"{f:.4g} Hz",
                    f"the mode at {f:.4g} Hz misses the uncertainty target after {p} "
                    "periods and more averaging did not help: its estimate moves more "
                    "than the noise explains (see the drift and linearity checks)",
                    p_need * self.period_s))
            elif p_need > p * 1.05:
                t_need = p_need * self.period_s
                self.flags.append(Flag(
                    "sigma-target", f"{f:.4g} Hz",
                    f"the mode at {f:.4g} Hz misses the uncertainty target "
                    f"(2σ {self.st.sigma_target_f_pct:g} % in f, "
                    f"{self.st.sigma_target_zeta_pct:g} % in ζ) after {p} periods: it "
                    f"needs ≈{t_need:.0f} s of averaging (allowed {self.st.max_survey_s:g} "
                    f"s), or {math.sqrt(p_need / p):.1f}x the force in the time used",
                    t_need))
        return {"periods_averaged": p, "period_s": self.period_s,
                "target_2sigma_f_pct": self.st.sigma_target_f_pct,
                "target_2sigma_zeta_pct": self.st.sigma_target_zeta_pct,
                "periods_needed": {str(k): v for k, v in self.need.items()}}


#: a dwell's displacement-to-force phase may lie this far from -90 degrees and still
#: pass the phase-resonance check (docs/model-notes.md §26)
PHASE_TOLERANCE_DEG = 10.0
#: the dwell is made long enough for this 1-sigma phase from the survey's noise [deg]
DWELL_PHASE_SIGMA_DEG = 0.5
#: each of the dwell's windows lasts at least this share of the mode's time
#: constant 1 / (zeta omega) (the transient's window-to-window ratio is then <= e^-1/4)
WINDOW_TAU_SHARE = 0.25
#: windows per dwell: the settled phasor is extrapolated from this many (two decaying
#: components: the dwelled mode's own and its strongest neighbour's)
DWELL_WINDOWS = 5


def mode_contribution(fit: ModalFit, r: int, f: float) -> np.ndarray:
    """``(S,)`` accelerance of the fit's pole ``r`` alone at ``f`` [Hz]."""
    from hydromodal.analysis.modal import lsfd

    w = np.array([2 * math.pi * f])
    cols = lsfd.mode_columns(w, fit.poles[r:r + 1])  # (1, 2)
    return (fit.coef[:, 2 * r:2 * r + 2] @ cols.T)[:, 0]


def window_leakage(f_other: float, f: float, cycles: int) -> float:
    """How much of a sinusoid at ``f_other`` a phasor fitted at ``f`` over ``cycles``
    whole cycles picks up: the Dirichlet kernel's envelope ``1 / (pi N |f'/f - 1|)``,
    at most 1."""
    x = math.pi * max(cycles, 1) * abs(f_other / f - 1.0)
    return 1.0 if x <= 1.0 else 1.0 / x


def neighbour_settle(fit: ModalFit, m: FitMode, f: float, cycles: int = 1) -> float:
    """Settle time [s] at ``f`` for the other modes' transients (the dwelled mode's own is
    extrapolated, :func:`settled_phasor`): each mode ``q`` starts with a free vibration
    about as large as its forced response at ``f`` -- in acceleration ``(f_q / f)^2``
    times it -- and decays with ``tau_q = 1 / (zeta_q omega_q)``; it is waited for until
    that is below the phase-sigma target's share of the response at the reference
    sensor: ``tau_q ln(a_q / tan sigma)``, the longest over the other modes, ``a_q``
    scaled by the windows' leakage (:func:`window_leakage`, ``cycles`` a window).

    Only the fit's modes ring: poles in the band, and out-of-band poles that are modes
    just outside it (:attr:`ModalFit.outside_modes`).  The other out-of-band poles are
    residual terms (the mass and stiffness lines of the modes beyond the range, fitted
    as pseudo-poles), not free vibrations; a lightly damped one at 0.3 Hz asked for
    an hour of settling before each dwell (model-notes §43)."""
    k = int(np.argmax(np.abs(m.shape)))
    outside = [o["frequency_hz"] for o in fit.outside_modes]
    r = mode_index(fit, m)
    total = abs(fit.synthesise(np.array([f]))[k, 0])
    eps = math.tan(math.radians(DWELL_PHASE_SIGMA_DEG))
    t = 0.0
    for q, p in enumerate(fit.poles):
        if q == r:
            continue
        fq, zq = abs(p) / (2 * math.pi), -p.real / abs(p)
        if not 0 < zq < 0.5:
            continue
        if not fit.f_lo_hz <= fq <= fit.f_hi_hz and not any(
                abs(fq - fo) <= 1e-6 * fo for fo in outside):
            continue
        a = abs(mode_contribution(fit, q, f)[k]) * (fq / f) ** 2 / max(total, 1e-300) \
            * window_leakage(fq, f, cycles)
        if a > eps:
            t = max(t, math.log(a / eps) / (zq * 2 * math.pi * fq))
    return t


#: the longest a dwell averages for its phase-sigma target [s]: under an ambient load the
#: target would ask for many minutes per mode; the dwell's checks carry its larger sigma
DWELL_NOISE_MAX_S = 60.0


def dwell_windows(m: FitMode, f: float, noise_s: float = 0.0) -> int:
    """Whole cycles per window of a dwell on ``m`` at ``f``: :data:`WINDOW_TAU_SHARE` of
    the mode's time constant (the settled value is extrapolated from
    :data:`DWELL_WINDOWS` windows), at least two cycles, and at least the share of
    ``noise_s`` (what the phase-sigma target needs) one window must carry."""
    tau = 1.0 / (2 * math.pi * m.frequency_hz * max(m.damping_ratio, 1e-4))
    return max(2, math.ceil(f * max(WINDOW_TAU_SHARE * tau, noise_s / DWELL_WINDOWS)))


def settled_phasor(windows: list[np.ndarray], noise: np.ndarray
                   ) -> tuple[np.ndarray, np.ndarray, complex]:
    """The settled phasors from consecutive windows' phasors ``c_0 ... c_N``.

    After the fade-in, force and responses are each a steady sinusoid plus free decays
    of the coupled exciter-structure system; on windows of whole cycles each decay's
    phasor falls geometrically with one ratio for every channel (force included: the
    FRF, a ratio, is not geometric, so the phasors are extrapolated before they are
    divided).  The differences ``d_n = c_(n+1) - c_n`` then obey a linear recursion
    whose roots are the ratios (Prony): with five windows, two components
    (``d_(n+2) = a_1 d_(n+1) + a_2 d_n``, least squares over the channels, each weighted
    by its noise), with three one (Aitken).  The differences still to come are summed,
    ``c = c_N + sum_i A_i q_i^N / (1 - q_i)``.  When the differences are within the noise
    the last window stands; a ratio ``|q| >= 0.95`` (nothing geometric to extrapolate)
    falls back to one component, then to the last window.  Returns ``(c, sigma, q)``
    with ``q`` the slowest ratio; sigma grows with the extrapolation's gain.
    """
    c = np.array(windows)  # (N+1, C)
    wt = 1.0 / np.maximum(noise, 1e-300)
    d = np.diff(c, axis=0)  # (N, C)
    last = c[-1]
    if np.all(np.abs(d[0] * wt) <= 3.0 * math.sqrt(2.0)):
        return last, noise, 0j
    for order in (2, 1):
        n = d.shape[0]
        if n < 2 * order:
            continue
        dn = d[n - 2 * order:]  # the last 2K differences
        rows = [np.column_stack([dn[i + order - 1 - j] * wt for j in range(order)])
                for i in range(order)]
        a_mat = np.vstack(rows)
        rhs = np.concatenate([dn[i + order] * wt for i in range(order)])
        coef = np.linalg.lstsq(a_mat, rhs, rcond=None)[0]
        q = np.roots(np.concatenate([[1.0], -coef]))
        if np.any(np.abs(q) >= 0.95) or np.any(np.abs(np.diff(q)) < 1e-9):
            continue
        # amplitudes of each component in the first of those differences
        vand = q[None, :] ** np.arange(order)[:, None]  # (K, K)
        amp = np.linalg.solve(vand, dn[:order])  # (K, C)
        k_last = dn.shape[0]  # differences from index k_last on are still to come
        tail = np.sum(amp * (q ** k_last / (1 - q))[:, None], axis=0)
        gain = 1.0 + float(np.sum(np.abs(q ** k_last / (1 - q)) * 2.0))
        slow = complex(q[np.argmax(np.abs(q))])
        return last + tail, noise * gain, slow
    return last, noise, 0j


def dwell_check(data: np.ndarray, ns: int, fs: float, f: float, fit: ModalFit, m: FitMode,
                cycles: int, keep: list[int] | None = None, delay=1.0) -> dict:
    """Phase-resonance check of one dwell at ``f`` on mode ``m`` (``cycles`` per window).

    The settled FRF (:func:`settled_phasor` over the last three windows) at the sensor
    of largest modal constant gives the displacement-to-force phase (``-H``: the
    displacement is ``-a / w^2``; the sign of that sensor's modal constant removed, so a
    mode at phase resonance reads -90 degrees).  Neighbouring modes and the residual
    terms add to that sensor's response with their own phases; the fit knows them, and
    ``mode_phase_deg`` is the phase with their fitted contribution removed.

    Status: ``ok`` when the phase is within :data:`PHASE_TOLERANCE_DEG` of -90;
    ``off-resonance`` when it is not but the mode alone is (the neighbours shift it);
    ``phase-mismatch`` when even the mode alone is not.  The refined frequency (the
    single-mode relation ``tan(phi + 90) = (w_n^2 - w^2) / (2 zeta w_n w)`` solved for
    ``w_n`` with the mode alone) is published only when the status is not
    ``phase-mismatch`` and it agrees with the identified frequency within three
    combined sigma; otherwise ``refined_frequency_hz`` is None and the reason is given.
    """
    n_cyc = int(round(fs / f * cycles))
    n_have = data.shape[1]
    nw = min(DWELL_WINDOWS, n_have // max(n_cyc, 1))
    if nw >= 3:
        wins, noises = zip(*[window_phasors(
            data[:, n_have - (nw - i) * n_cyc:n_have - (nw - 1 - i) * n_cyc], ns, fs, f)
            for i in range(nw)], strict=True)
        c, sc, q = settled_phasor(list(wins), noises[-1])
    else:  # too short to split: one window
        c, sc = window_phasors(data[:, -n_cyc:] if n_have >= n_cyc else data, ns, fs, f)
        q = 0j
    fa = float(abs(c[0]))
    h_all = c[1:] / c[0] * delay  # the survey's input-delay correction (1: none)
    sig_all = np.sqrt(sc[1:] ** 2 + (np.abs(h_all) * sc[0]) ** 2) / max(fa, 1e-300)
    # the fit knows the sensors it was made on (dead or clipped ones left out)
    keep = list(range(ns)) if keep is None else keep
    h, sig = h_all[keep], sig_all[keep]
    r = mode_index(fit, m)
    h_mode = mode_contribution(fit, r, f)
    h_model = fit.synthesise(np.array([f]))[:, 0]
    h_alone = h - (h_model - h_mode)  # the measured response less the others' fitted part
    k = int(np.argmax(np.abs(m.shape)))
    sgn = np.sign(m.modal_constants[k] or 1.0)

    def phase(v: complex) -> float:
        return (math.degrees(np.angle(-v * sgn)) + 180.0) % 360.0 - 180.0

    ph, ph_alone = phase(h[k]), phase(h_alone[k])
    sig_ph = math.degrees(float(sig[k]) / max(abs(h[k]), 1e-300))
    others = float(abs(h_model[k] - h_mode[k]) / max(abs(h[k]), 1e-300))
    dev, dev_alone = ph + 90.0, ph_alone + 90.0
    tol = PHASE_TOLERANCE_DEG
    name = fit.sensor_names[k] if k < len(fit.sensor_names) else str(k)
    if abs(dev) <= tol:
        status, reason = "ok", ""
    elif abs(dev_alone) <= tol:
        status = "off-resonance"
        reason = (f"phase {ph:.1f}° at {name} is {abs(dev):.1f}° from -90° (tolerance "
                  f"{tol:g}°): the other modes and residual terms make up {others:.0%} of "
                  f"the response there; the mode alone is at {ph_alone:.1f}°")
    else:
        status = "phase-mismatch"
        reason = (f"phase {ph:.1f}° at {name} is {abs(dev):.1f}° from -90° (tolerance "
                  f"{tol:g}°), and {ph_alone:.1f}° with the other modes' fitted part "
                  "removed: the dwell does not confirm the identified mode here (an "
                  "amplitude-dependent or drifting mode, or a fit that is off)")
    z = m.damping_ratio
    t = z * math.tan(math.radians(max(min(dev_alone, 89.0), -89.0)))
    f_ref = f * (t + math.sqrt(1.0 + t * t))
    sig_ref = f * z * math.radians(sig_ph) * (1.0 + t * t)
    comb = math.sqrt(m.frequency_std_hz ** 2 + sig_ref ** 2)
    published = None
    note = ""
    if status == "phase-mismatch":
        note = "not published: the phase check failed"
    elif abs(f_ref - m.frequency_hz) > 3.0 * comb:
        note = (f"not published: {f_ref:.5f} Hz differs from the identified "
                f"{m.frequency_hz:.5f} Hz by more than 3 sigma ({3 * comb:.2g} Hz)")
    else:
        published = f_ref
    return {"phase_deg": ph, "mode_phase_deg": ph_alone, "phase_std_deg": sig_ph,
            "others_share": others, "status": status, "reason": reason,
            "refined_frequency_hz": published, "refined_note": note,
            "window_cycles": cycles, "transient_ratio": abs(q),
            "force_n": fa, "accelerance": [complex(v) for v in h_all],
            "noise": sig_all, "frequency_hz": f}


def _noise_time(ms: MultisineSurvey | None, cfg: RigConfig, m: FitMode, k: int,
                amp_m: float) -> float:
    """Dwell time [s] for :data:`DWELL_PHASE_SIGMA_DEG` from the multisine's noise at the
    mode: its relative sigma there, scaled by the force ratio and the square root of the
    averaging times (0 without a multisine survey)."""
    if ms is None or not ms.freqs.size:
        return 0.0
    j = int(np.argmin(np.abs(ms.freqs - m.frequency_hz)))
    rel = float(ms.noise[k, j] / max(abs(ms.h[k, j]), 1e-300))
    w = 2 * math.pi * m.frequency_hz
    f_dwell = plant_params(cfg).m * w * w * amp_m
    t_ms = ms.periods_averaged * ms.design.period_s
    ratio = rel * float(ms.force_n[j]) / max(f_dwell, 1e-300) / math.radians(
        DWELL_PHASE_SIGMA_DEG)
    return float(t_ms * ratio * ratio)


#: the second force level of the homogeneity check, a share of the first dwell's
LOW_LEVEL = 1.0 / 3.0


def _tuned_dwells(ctl: Controller, cfg: RigConfig, fit: ModalFit, modes: list[FitMode],
                  dwells: list[dict], ns: int, st: EmaSettings, recorder, say,
                  ms: MultisineSurvey | None = None, keep: list[int] | None = None,
                  delay=lambda f: 1.0, extra_s: float = 0.0):
    """Run the identified modes as a plan of sine dwells, one short dwell per mode.

    Each mode is run by the sequencer on its own settings: no amplitude compensator
    (its steps would start the mode's transient again; the dwell measures accelerance
    and phase, for which the plan's amplitude need not be met), the fade-in and two
    cycles, the settle the other modes need (:func:`neighbour_settle`, and the previous
    dwell's mode ringing on; the modes are dwelled on from the highest down, whose
    ringing is the shortest), then :data:`DWELL_WINDOWS` windows of whole cycles
    (:func:`dwell_windows`) from which the settled response is extrapolated
    (:func:`settled_phasor`).  The phase-resonance check is :func:`dwell_check`
    (docs/model-notes.md §26).

    With ``st.linearity_budget`` > 0 every dwelled mode is dwelled a second time, after
    all first dwells, at :data:`LOW_LEVEL` of the force (the homogeneity check at two
    force levels), within that share of the survey's rig time: its pole at both
    amplitudes is what :func:`checks.linearity_flags` compares.  It is stored as
    ``dwells[i]["low"]``, its data recorded (model-notes §43).
    """
    rows = []
    for m in modes:
        share = response_share(fit, cfg, m.frequency_hz, st.max_response_m_s2,
                               st.dwell_share)
        amp = share * envelope_amplitude(cfg, m.frequency_hz)
        rows.append((m.frequency_hz, max(amp * 1e3, 0.01)))
    plan_text = plan_from_table(rows, "hydromodal ema: tuned-sinusoidal dwells on the "
                                      "identified modes")
    plan = parse_plan(plan_text, cfg, "ema-dwell-plan.txt")
    fs = cfg.controller.rate_hz
    m_moving = plant_params(cfg).m

    def response(f: float, amp: float) -> np.ndarray:
        w = 2 * math.pi * f
        return np.abs(fit.synthesise(np.array([f]))[:, 0]) * m_moving * w * w * amp

    results = []
    prev = None  # (mode, its response at every sensor, when its dwell ended)
    # a share of the test so far, the survey's ambient-driven averaging not counted
    budget = st.dwell_budget * (ctl.time_s - extra_s)
    t_start = ctl.time_s
    fade_s = cfg.generator.fade_cycles
    second = []  # (dwell, mode, its reference sensor) to dwell at the second level

    def ringing(dwell, m, k: int, cyc: int) -> float:
        """Settle [s] for the previous dwell's mode, still ringing at sensor ``k`` (0:
        none, or the same mode, whose transient the windows extrapolate)."""
        if prev is None or prev[0] is m:
            return 0.0
        pm, resp_prev, t_end = prev
        eps = math.tan(math.radians(DWELL_PHASE_SIGMA_DEG))
        a = resp_prev[k] / max(response(dwell.frequency_hz, dwell.amplitude_m)[k],
                               1e-300) * window_leakage(pm.frequency_hz, dwell.frequency_hz,
                                                        cyc)
        tau_p = 1.0 / (2 * math.pi * pm.frequency_hz * max(pm.damping_ratio, 1e-4))
        return tau_p * math.log(a / eps) - (ctl.time_s - t_end) if a > eps else 0.0

    def run_one(dwell, m, cyc, settle, store) -> None:
        # the sequencer's own LVDT-noise averaging (for the plan's amplitude tolerance)
        # is not what these dwells measure: a loose tolerance, one second at most
        seq_cfg = dataclasses.replace(cfg.sequencer, settle_cycles=2, settle_min_s=settle,
                                      dwell_cycles=DWELL_WINDOWS * cyc, dwell_min_s=0.0,
                                      tolerance_pct=3.0, max_averaging_s=1.0)

        def on_dwell(md, data):
            acc = extra_rows(data)[1:1 + ns]
            share = checks.flat_top_share(acc)
            d = {**dwell_check(data, ns, fs, md.frequency_hz, fit, m, cyc, keep,
                               delay(md.frequency_hz)),
                 "time_s": ctl.time_s, "flat_top_share": share.tolist(),
                 "peak_m_s2": np.max(np.abs(acc), axis=1).tolist()}
            clipped = share >= checks.DWELL_CLIP_SHARE
            if clipped.any() and d.get("noise") is not None:  # no weight in the checks
                d["noise"] = np.where(clipped, np.inf, np.asarray(d["noise"], float))
            store(md, d)
            if recorder is not None:
                recorder.append(data)

        seq = Sequencer(ctl, compensate=False, on_dwell=on_dwell, settings=seq_cfg,
                        progress=lambda i, n, ph, info: say(f"dwell {ph}", i, len(modes),
                                                            info.get("frequency_hz", 0.0)),
                        on_mode=(lambda r: recorder.add_mode(r.recorder_row()))
                        if recorder and store is store_main else None)
        # after a trip the sequencer marks the remaining modes not-run
        out = seq.run(dataclasses.replace(plan, dwells=[dwell]))
        if store is store_main:
            results.extend(out)

    def store_main(md, d) -> None:
        dwells[md.index - 1] = d

    def store_low(md, d) -> None:
        if dwells[md.index - 1]:
            dwells[md.index - 1]["low"] = {**d, "level": LOW_LEVEL}

    # highest mode first: a dwelled mode rings on after its fade-out with its own time
    # constant, and the higher the mode the shorter that is
    for dwell, m in sorted(zip(plan.dwells, modes, strict=True),
                          key=lambda p: -p[0].frequency_hz):
        k = int(np.argmax(np.abs(m.shape)))  # of the fit's (kept) sensors
        kk = k if keep is None else keep[k]
        cyc = dwell_windows(m, dwell.frequency_hz, min(_noise_time(
            ms, cfg, m, kk, dwell.amplitude_m), DWELL_NOISE_MAX_S))
        settle = max(neighbour_settle(fit, m, dwell.frequency_hz, cyc),
                     ringing(dwell, m, k, cyc))
        settle = min(max(settle, 0.0), 300.0)
        cost = settle + (2 * fade_s + 2 + DWELL_WINDOWS * cyc) / dwell.frequency_hz
        if ctl.time_s - t_start + cost > budget:
            dwells[dwell.index - 1] = {
                "status": "skipped", "predicted_s": cost,
                "reason": f"not dwelled: its dwell would take ≈{cost:.0f} s, beyond the "
                          f"dwell budget ({st.dwell_budget:g} x the survey's "
                          f"{t_start - extra_s:.0f} s, {budget - (ctl.time_s - t_start):.0f}"
                          " s left; --dwell-budget)"}
            continue
        run_one(dwell, m, cyc, settle, store_main)
        prev = (m, response(dwell.frequency_hz, dwell.amplitude_m), ctl.time_s)
        if st.linearity_budget > 0 and "accelerance" in dwells[dwell.index - 1]:
            second.append((dwell, m, kk))
    # the second force level, after every first one, on its own budget: the same
    # frequency, the mode's own transient extrapolated as at the first level
    t_low, budget_low = ctl.time_s, st.linearity_budget * (t_start - extra_s)
    for dwell, m, kk in second:
        if ctl.tripped:
            break
        low = dataclasses.replace(dwell, amplitude_m=dwell.amplitude_m * LOW_LEVEL)
        cyc = dwell_windows(m, low.frequency_hz, min(_noise_time(
            ms, cfg, m, kk, low.amplitude_m), DWELL_NOISE_MAX_S))
        k = kk if keep is None else keep.index(kk)
        settle = max(neighbour_settle(fit, m, low.frequency_hz, cyc),
                     ringing(low, m, k, cyc))
        settle = min(max(settle, 0.0), 300.0)
        cost = settle + (2 * fade_s + 2 + DWELL_WINDOWS * cyc) / low.frequency_hz
        if ctl.time_s - t_low + cost > budget_low:
            dwells[dwell.index - 1]["low"] = {
                "status": "skipped", "predicted_s": cost, "level": LOW_LEVEL,
                "reason": f"no second force level: it would take ≈{cost:.0f} s, beyond "
                          f"the linearity budget ({st.linearity_budget:g} x the survey's "
                          f"{t_start - extra_s:.0f} s; --linearity-budget)"}
            continue
        run_one(low, m, cyc, settle, store_low)
        prev = (m, response(low.frequency_hz, low.amplitude_m), ctl.time_s)
    results.sort(key=lambda r: r.index)
    return plan_text, [r.to_json() for r in results]


def lscf_check(freqs: np.ndarray, h: np.ndarray, order: int = 40) -> dict:
    """sdypy-EMA's LSCF on the uniform multisine grid: the independent cross-check.

    sdypy-EMA models the FRF on the grid ``k df`` from 0 (it pads the band below the
    first line with zeros at that spacing and maps the points to ``z = exp(j w dt)`` by
    their index).  The odd-bin multisine lines sit at ``(k + 1/2) df`` instead, so the
    library was given a grid shifted by half a line: a pole biased by up to +0.9 % at
    the bottom of a 1-10 Hz range (issue 19).  The lines are therefore handed over on
    the grid ``k df`` it models (each frequency lowered by the offset ``f_0 - k_0 df``),
    and the offset is added back to the damped frequency of every pole it returns: a
    shift of the frequency axis moves a pole ``lambda`` to ``lambda - j w_0`` and leaves
    its decay rate alone (docs/model-notes.md §26).

    The poles come from the library at its highest order; those with a physical damping
    ratio (0 < zeta < 0.2) inside the band are kept for the report's comparison.
    sdypy-EMA's own pole picking needs an interactive or tolerance-tuned selection, which
    rejects lightly damped poles (docs/model-notes.md §19); the comparison is ours.
    """
    import warnings

    freqs = np.asarray(freqs, float)
    df = float(np.median(np.diff(freqs))) if freqs.size > 1 else 1.0
    offset = float(freqs[0] - math.floor(freqs[0] / df + 1e-6) * df)
    if offset > 0.5 * df:  # the nearer grid point is above
        offset -= df
    grid = freqs - offset
    try:
        import sdypy.EMA as sdy

        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            model = sdy.Model(frf=h, freq=grid, lower=float(grid[0]),
                              upper=float(grid[-1]), pol_order_high=order,
                              frf_type="accelerance")
            model.get_poles(show_progress=False)
        all_poles = [np.asarray(p) for p in model.all_poles]
    except Exception as exc:  # noqa: BLE001 - a failed cross-check is reported, not fatal
        return {"error": str(exc), "poles": []}

    def unshift(p: np.ndarray) -> np.ndarray:
        # poles of either sign of imaginary part: move each away from 0 by w_0
        return p + 1j * 2 * math.pi * offset * np.sign(p.imag)

    poles = unshift(all_poles[-1])
    fn = np.abs(poles) / (2 * math.pi)
    zeta = -poles.real / np.abs(poles)
    ok = (zeta > 0) & (zeta < 0.2) & (fn >= freqs[0]) & (fn <= freqs[-1])
    pairs = sorted({(round(float(a), 6), round(float(b), 6)) for a, b in zip(fn[ok], zeta[ok],
                                                                           strict=True)})
    stab = [(i + 1, np.abs(unshift(p)) / (2 * math.pi)) for i, p in enumerate(all_poles)]
    return {"poles": pairs, "stabilisation": stab, "order": order,
            "grid_offset_hz": offset}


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
