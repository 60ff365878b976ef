"""The automatic multi-input EMA: several exciters in lockstep, one FRF matrix, one
poly-reference identification (issue 22, docs/model-notes.md §45).

What :func:`run_mimo_ema` does on a :class:`~hydromodal.runtime.group.ControllerGroup`
(one controller per exciter point of the structure, one clock):

1. **Pre-flight** -- every exciter's gains on its own linear model and every block's
   waveform against its stroke (:meth:`ControllerGroup.preflight`), refused all or none
   before anything moves (:class:`~hydromodal.errors.InputError`).
2. **Multi-input multisine survey** -- the blocks of
   :func:`~hydromodal.ema.mimo_multisine.design_mimo_multisine` (Hadamard phase blocks by
   default, or random-phase realisations), one after the other: every exciter's waveform
   of the block starts in one tick, periods are discarded until two consecutive ones
   agree within the noise of the unexcited bins (the one-input survey's transient rule,
   :func:`hydromodal.ema.multisine.run_multisine`), then ``periods`` periods are
   averaged; the signals fade out and the next block starts.  Each exciter's force is its
   own load cell (``<exciter>.force``), the responses the accelerometers (``acc_<sensor>``).
3. **H1 MIMO** per line (:func:`hydromodal.analysis.frf_mimo.h1_mimo`) on the blocks'
   period-averaged spectra (``B = K`` blocks: with the Hadamard design ``H = Ȳ X̄⁻¹``, the
   periodic survey's errors-in-variables estimate), its sigma from the unexcited bins'
   output noise ``sigma_y² / P (G_xx⁻¹)_ii`` (§45), the input condition number per line,
   and the multiple and partial coherence from every averaged period as a block
   (``B = K P > N``).
4. **Poly-reference identification** over the band
   (:func:`hydromodal.analysis.modal.polyref.identify_polyref`): poles, participation
   factors, shapes at every sensor; the CMIF (:func:`hydromodal.analysis.modal.mif.cmif`).
5. **Checks** -- reciprocity between every two exciters whose points carry a sensor, and
   the driving-point phase of each such exciter (:mod:`hydromodal.analysis.mimo_checks`).
6. **Appropriated dwells** (:func:`_appropriated_dwells`, ``ema/appropriated.py``,
   docs/model-notes.md §46): per kept mode a multi-exciter sine dwell with the force
   ratios of the identification, each exciter's amplitude compensator on; its MIF,
   sensor phases and achieved ratio in ``result.dwells``.

A trip of any exciter stops every one in the tick it happens in (the group trip,
docs/model-notes.md §41); the survey then ends with :class:`MimoTripped`, the samples
recorded so far being in the ``survey_recorder`` (``ema.h5``'s ``/raw``).
"""

from __future__ import annotations

import math
import re
import time
from dataclasses import dataclass, field

import numpy as np

from hydromodal.analysis.frf_mimo import MimoFrf, h1_mimo
from hydromodal.analysis.mimo_checks import (
    DrivingPointCheck,
    ReciprocityCheck,
    driving_point_phase,
    reciprocity,
)
from hydromodal.analysis.modal import mac
from hydromodal.analysis.modal.mif import cmif
from hydromodal.analysis.modal.polyref import (
    PolyFit,
    PolyMode,
    identify_polyref,
    repeated_roots,
)
from hydromodal.config import RigConfig
from hydromodal.control.params import Signal
from hydromodal.ema.mimo_multisine import KINDS, MimoMultisineDesign, design_mimo_multisine
from hydromodal.errors import InputError, RigError
from hydromodal.plant.structure import Structure
from hydromodal.rig.base import RigGroup
from hydromodal.rig.factory import make_twin_group
from hydromodal.runtime.group import ControllerGroup

#: a sensor is at an exciter's point when its coordinates are within this distance [m]
#: of the exciter's and it measures in the exciter's direction (model-notes §45)
SAME_POINT_M = 1e-3
#: a member of a repeated root whose residue matrix is below this share of the root's
#: strongest member's is not a mode: the principal basis of a rank-one residue (its
#: second singular value: rounding, or model error under a tiny sigma; model-notes §45)
MIN_MEMBER_SHARE = 1e-3


@dataclass
class MimoSettings:
    """What a multi-input EMA run may do."""

    line_spacing_hz: float = 0.02  #: multisine line spacing (period 2 / spacing)
    design: str = "hadamard"  #: "hadamard" (orthogonal blocks) or "random" (realisations)
    realisations: int = 0  #: random design: realisations (0: 2 N)
    periods: int = 3  #: steady periods averaged per block
    max_transient_periods: int = 6  #: periods a block may discard as its transient
    seed: int = 0  #: the random design's phases
    margin: float = 0.7  #: share of the rig's limits the largest waveform reaches
    rest_s: float = 0.0  #: rest before the survey (the group holding still) [s]
    #: the appropriated dwells keep the predicted response under this at every sensor
    max_response_m_s2: float = 2.0
    #: the slow side's period [s]: one lockstep block (the trips are the compiled tick's,
    #: in the tick they happen in, whatever the block; model-notes §45)
    block_s: float = 0.05

    def validate(self) -> None:
        if self.design not in KINDS:
            raise InputError(f"--mimo-design {self.design!r}: one of {', '.join(KINDS)}")
        if not 0.001 <= self.line_spacing_hz <= 0.5:
            raise InputError(f"--line-spacing {self.line_spacing_hz:g} Hz outside "
                             "[0.001, 0.5] Hz")
        if not 2 <= self.periods <= 50:
            raise InputError(f"--mimo-periods {self.periods} outside [2, 50] (periods "
                             "averaged per block; 2 at least for the coherence)")
        if not 1 <= self.max_transient_periods <= 50:
            raise InputError(f"max_transient_periods {self.max_transient_periods} outside "
                             "[1, 50]")
        if not 0 <= self.realisations <= 64:
            raise InputError(f"realisations {self.realisations} outside [0, 64]")
        if not 0.05 <= self.margin <= 1.0:
            raise InputError(f"margin {self.margin:g} outside [0.05, 1]")
        if not 0.01 <= self.max_response_m_s2 <= 100:
            raise InputError(f"--max-response {self.max_response_m_s2:g} m/s² outside "
                             "[0.01, 100]")
        if not 0 <= self.rest_s <= 600:
            raise InputError(f"--rest {self.rest_s:g} s outside [0, 600] s")
        if not 0.001 <= self.block_s <= 0.2:
            raise InputError(f"block_s {self.block_s:g} s outside [0.001, 0.2] s (below "
                             "the heartbeat's timeout)")


class MimoTripped(RuntimeError):
    """A trip of an exciter during the multi-input test: every exciter stopped in the
    same tick; what was recorded so far is on disk (the survey recorder)."""

    def __init__(self, message: str, events: list[dict], survey: MimoSurvey | None,
                 result: MimoResult | None = None):
        super().__init__(message)
        self.events = events
        self.survey = survey
        #: the identification and the dwells before the trip, when it came in the dwells
        self.result = result


@dataclass
class MimoSurvey:
    """The spectra of a multi-input multisine survey and the FRF matrix from them."""

    design: MimoMultisineDesign
    freqs: np.ndarray  #: (F,) excited lines [Hz]
    #: per block: (P, N, F) force and (P, S, F) acceleration coefficients of its averaged
    #: periods (time order)
    period_force: list[np.ndarray] = field(default_factory=list)
    period_acc: list[np.ndarray] = field(default_factory=list)
    #: per block: (P, S, Q) acceleration and (P, N, Q) force at the unexcited bins
    noise_acc: list[np.ndarray] = field(default_factory=list)
    noise_force: list[np.ndarray] = field(default_factory=list)
    noise_bins_hz: np.ndarray | None = None
    periods_discarded: list[int] = field(default_factory=list)
    transient_ratio: list[list[float]] = field(default_factory=list)
    rig_time_s: float = 0.0
    frf: MimoFrf | None = None  #: H (S, N, F), sigma, condition, coherences
    noise_floor: np.ndarray | None = None  #: (S,) acceleration noise per bin [m/s^2]

    @property
    def blocks(self) -> int:
        return len(self.period_force)

    @property
    def force_n(self) -> np.ndarray:
        """(N, F) force amplitude per exciter and line, averaged over every period."""
        return np.mean(np.abs(np.concatenate(self.period_force)), axis=0)


@dataclass
class MimoMode:
    """A mode of the multi-input test: the poly-reference mode and what the run adds."""

    index: int  #: 1-based
    mode: PolyMode
    cmif_ratio: float  #: sigma_2 / sigma_1 of the CMIF at the mode's line (0 with N = 1)

    @property
    def frequency_hz(self) -> float:
        return self.mode.frequency_hz

    @property
    def damping_ratio(self) -> float:
        return self.mode.damping_ratio

    @property
    def shape(self) -> np.ndarray:
        return self.mode.shape

    @property
    def participation(self) -> np.ndarray:
        return self.mode.participation

    def to_json(self) -> dict:
        return {"mode": self.index, **self.mode.to_json(),
                "damping_pct": 100 * self.mode.damping_ratio,
                "cmif_ratio": self.cmif_ratio}


@dataclass
class MimoResult:
    """Everything a multi-input EMA run found and did."""

    structure: str
    sensor_names: list[str]
    exciter_names: list[str]
    f_lo_hz: float
    f_hi_hz: float
    settings: MimoSettings
    survey: MimoSurvey
    fit: PolyFit
    modes: list[MimoMode]
    cmif: np.ndarray  #: (min(S, N), F) singular values of H per line
    driving_sensors: list[int | None]  #: the sensor at each exciter's point (None: none)
    reciprocity: list[ReciprocityCheck]
    driving_point: list[DrivingPointCheck]
    stages: list[dict]
    events: list[dict]
    trips: list[dict]
    simulated_s: float
    wall_s: float
    #: the appropriated dwells (``AppropriatedDwell.to_json()`` each); empty: none ran
    dwells: list = field(default_factory=list)

    @property
    def frf(self) -> MimoFrf:
        return self.survey.frf

    @property
    def mac_matrix(self) -> np.ndarray:
        s = [m.shape for m in self.modes]
        return np.array([[mac(a, b) for b in s] for a in s]) if s else np.empty((0, 0))

    def checks_json(self) -> dict:
        """The reciprocity and driving-point checks, named by exciter and sensor."""
        ex, sn = self.exciter_names, self.sensor_names
        return {
            "driving_sensors": {ex[i]: (None if s is None else sn[s])
                                for i, s in enumerate(self.driving_sensors)},
            "reciprocity": [{**c.to_json(), "exciter_a": ex[c.ref_a],
                             "exciter_b": ex[c.ref_b]} for c in self.reciprocity],
            "driving_point": [{**c.to_json(), "exciter": ex[c.ref]}
                              for c in self.driving_point]}

    def survey_json(self) -> dict:
        """What the survey measured, in brief: blocks, periods, condition, coherence."""
        frf, s = self.frf, self.survey
        mc = frf.multiple_coherence
        return {"design": s.design.kind, "blocks": s.blocks,
                "exciters": self.exciter_names, "lines": int(s.freqs.size),
                "line_spacing_hz": float(s.design.lines_hz[1] - s.design.lines_hz[0])
                if s.freqs.size > 1 else None,
                "period_s": s.design.period_s, "periods_averaged": self.settings.periods,
                "periods_discarded": list(s.periods_discarded),
                "condition_median": float(np.median(frf.condition)),
                "condition_max": float(np.max(frf.condition)),
                "multiple_coherence_min": float(np.nanmin(mc)) if np.isfinite(mc).any()
                else None,
                "multiple_coherence_median": float(np.nanmedian(mc))
                if np.isfinite(mc).any() else None,
                "rig_time_s": s.rig_time_s}


def driving_sensors(structure: Structure) -> list[int | None]:
    """The sensor at each exciter's point, in :attr:`Structure.exciter_points` order.

    The first exciter's is the structure's ``driving_point_sensor`` when it names one;
    otherwise (and for every further exciter) a sensor whose coordinates lie within
    :data:`SAME_POINT_M` of the exciter's and whose direction is the exciter's (the
    structure file's geometry: an accelerometer on the mount).  None where there is none.
    """
    names = structure.sensor_names
    out: list[int | None] = []
    for k, e in enumerate(structure.exciters):
        if k == 0 and structure.driving_point_sensor is not None:
            out.append(names.index(structure.driving_point_sensor))
            continue
        hit = None
        if e.coordinates is not None:
            for j, s in enumerate(structure.sensors):
                if (s.coordinates is not None and s.direction == e.direction
                        and math.dist(s.coordinates, e.coordinates) <= SAME_POINT_M):
                    hit = j
                    break
        out.append(hit)
    return out


def check_mimo_structure(structure: Structure, where: str = "--structure") -> None:
    """Refuse a structure the multi-input test cannot run: fewer than 2 or more than 8
    exciter points (the designs' range)."""
    n = len(structure.exciter_points)
    if not 2 <= n <= 8:
        raise InputError(f"{where}: {n} exciter point(s) ({', '.join(structure.exciter_points)}"
                         "): the multi-input test needs 2 to 8")


def check_mimo_range(st: MimoSettings, f_lo: float, f_hi: float) -> None:
    """Refuse a range with too few lines for the identification (as the one-input
    survey's :func:`hydromodal.ema.run.check_range`)."""
    from hydromodal.ema.run import MIN_POINTS

    n = int((f_hi - f_lo) / st.line_spacing_hz)
    if n < MIN_POINTS:
        raise InputError(f"--range {f_lo:g}:{f_hi:g} Hz holds only {n} survey lines "
                         f"{st.line_spacing_hz:g} Hz apart (--line-spacing); the "
                         f"identification needs at least {MIN_POINTS}: widen the range or "
                         "make the spacing finer")


def _block_signals(design: MimoMultisineDesign, names: tuple[str, ...]
                   ) -> list[dict[str, Signal]]:
    """Per block, one ``wave`` signal per exciter (peak amplitude, 1 / period, the
    waveform normalised to a peak of 1)."""
    waves = design.waveforms()  # (B, N, M)
    out = []
    for b in range(design.n_blocks):
        sig = {}
        for i, n in enumerate(names):
            w = waves[b, i]
            peak = float(np.max(np.abs(w)))
            sig[n] = Signal("wave", peak, design.fs / design.samples, waveform=w / peak)
        out.append(sig)
    return out


def _trip_message(grp: ControllerGroup, where: str) -> str:
    origin = grp.trip_origin
    who = (f"exciter {origin[0]!r} tripped ({origin[1]})" if origin else
           "an exciter tripped")
    return (f"{who} during the multi-input survey ({where}): every exciter stopped in the "
            "same tick")


def _play_block(grp: ControllerGroup, design: MimoMultisineDesign, signals: dict,
                st: MimoSettings, forces: tuple[str, ...], accs: tuple[str, ...],
                keep: np.ndarray, sel: tuple[np.ndarray, np.ndarray], where: str,
                survey: MimoSurvey, say) -> None:
    """One block: start every exciter's waveform in one tick, discard the transient,
    average ``st.periods`` periods, fade out.  Appends the block's spectra to
    ``survey``."""
    m = design.samples
    grp.set_signals(signals)
    grp.start_signals()
    fade_s = max(c.cfg.generator.fade_cycles for c in grp.controllers)
    grp.advance(math.ceil((fade_s + 0.05) / design.period_s) * design.period_s)
    nx, ns = len(forces), len(accs)
    period = np.empty((nx + ns, m))
    filled = 0
    fx, fy = [], []  # per period: (N, keep) force and (S, keep) acceleration spectra
    ratio: list[float] = []
    steady_from = None
    block_s = grp.block_ticks * grp.dt
    chunk = max(1, min(math.ceil(design.period_s / block_s - 1e-9), math.ceil(1.0 / block_s)))
    max_p = st.periods + st.max_transient_periods
    rows = (*forces, *accs)
    while True:
        blk = grp.record(chunk * block_s)
        if grp.any_tripped:
            raise MimoTripped(_trip_message(grp, where), [e.to_json() for e in grp.events],
                              survey)
        x = np.vstack([blk[r] for r in rows])
        i = 0
        while i < x.shape[1]:
            n = min(m - filled, x.shape[1] - i)
            period[:, filled:filled + n] = x[:, i:i + n]
            filled += n
            i += n
            if filled == m:
                sp = np.fft.rfft(period, axis=1)[:, keep] * (2.0 / m)
                fx.append(sp[:nx])
                fy.append(sp[nx:])
                filled = 0
                p = len(fx)
                say(where, p, max_p, 0.0)
                if p >= 2 and steady_from is None:
                    # the transient test of the one-input survey: the change between the
                    # last two periods at the lines against the unexcited bins' noise
                    y1, y0 = fy[-1], fy[-2]
                    d = np.sum(np.abs(y1[:, sel[0]] - y0[:, sel[0]]) ** 2)
                    nz = np.sum(np.abs(y1[:, sel[1]]) ** 2 + np.abs(y0[:, sel[1]]) ** 2) \
                        / max(sel[1].size, 1) * sel[0].size
                    ratio.append(float(d / max(nz, 1e-300)))
                    if ratio[-1] < 2.0:
                        steady_from = p - 2
        p = len(fx)
        if steady_from is not None and p - steady_from >= st.periods:
            break
        if p >= max_p:
            steady_from = p - st.periods
            break
    grp.stop_signals()
    grp.run_until(lambda g: not g.running, 60.0)
    if grp.any_tripped:
        raise MimoTripped(_trip_message(grp, where), [e.to_json() for e in grp.events],
                          survey)
    use = slice(steady_from, steady_from + st.periods)
    fa, ya = np.array(fx[use]), np.array(fy[use])
    survey.period_force.append(fa[:, :, sel[0]])
    survey.period_acc.append(ya[:, :, sel[0]])
    survey.noise_force.append(fa[:, :, sel[1]])
    survey.noise_acc.append(ya[:, :, sel[1]])
    survey.periods_discarded.append(int(steady_from))
    survey.transient_ratio.append(ratio)


def mimo_frf(survey: MimoSurvey, periods: int) -> tuple[MimoFrf, np.ndarray]:
    """The FRF matrix of a survey's blocks and the sensors' noise floor.

    ``H`` and the condition number from the blocks' period-averaged spectra (``B = K``
    blocks); sigma from the output noise at the unexcited bins (the response there less
    what the forces at those bins explain through ``H`` interpolated between the lines;
    per sensor, averaged over the periods and over +-25 bins, or +-2 where the floor has
    a peak, as the one-input survey: :func:`hydromodal.ema.multisine._average`) as
    ``sigma_oi² = sigma_o² / P (G_xx⁻¹)_ii``; the multiple and partial coherence from every
    averaged period as a block.  Returns ``(frf, noise_floor (S,))``.
    """
    from hydromodal.ema.multisine import _running_mean

    xb = np.array([np.mean(f, axis=0) for f in survey.period_force])  # (K, N, F)
    yb = np.array([np.mean(a, axis=0) for a in survey.period_acc])  # (K, S, F)
    lines = survey.freqs
    mean = h1_mimo(xb, yb, lines)
    h = mean.h  # (S, N, F)
    ns, nx, _ = h.shape
    per = h1_mimo(np.concatenate(survey.period_force), np.concatenate(survey.period_acc),
                  lines)
    qb = survey.noise_bins_hz
    yn = np.concatenate(survey.noise_acc)  # (P K, S, Q)
    fn = np.concatenate(survey.noise_force)  # (P K, N, Q)
    if qb is not None and qb.size:
        hq = np.empty((ns, nx, qb.size), complex)
        for o in range(ns):
            for i in range(nx):
                hq[o, i] = np.interp(qb, lines, h[o, i].real) + 1j * np.interp(
                    qb, lines, h[o, i].imag)
        res = yn - np.einsum("siq,biq->bsq", hq, fn)
        pn = np.mean(np.abs(res) ** 2, axis=0)  # (S, Q)
        pn = np.maximum(_running_mean(pn, 51), _running_mean(pn, 5))
        var_y = np.array([np.interp(lines, qb, pn[o]) for o in range(ns)])  # (S, F)
        floor = np.sqrt(np.mean(np.abs(res) ** 2, axis=(0, 2)))
    else:  # no unexcited bin: the period scatter about each block's mean
        res = np.concatenate([a - np.mean(a, axis=0) for a in survey.period_acc])
        var_y = np.sum(np.abs(res) ** 2, axis=0) / max(res.shape[0] - survey.blocks, 1)
        floor = np.zeros(ns)
    gxx = np.einsum("bif,bjf->fij", xb, xb.conj())
    inv_diag = np.real(np.diagonal(np.linalg.pinv(gxx, hermitian=True), axis1=1, axis2=2))
    sigma = np.sqrt(var_y[:, None, :] / periods * inv_diag.T[None, :, :])
    sigma = np.maximum(sigma, 1e-12 * np.max(np.abs(h)))  # never 0 (a weight)
    frf = MimoFrf(lines, h, sigma, mean.condition, per.multiple_coherence,
                  per.partial_coherence, per.blocks)
    return frf, floor


def kept_modes(fit: PolyFit) -> list[PolyMode]:
    """The fit's modes less the null members of repeated roots
    (:data:`MIN_MEMBER_SHARE`), named in ``fit.log``."""
    drop = set()
    for g in repeated_roots(fit.poles):
        size = [float(np.linalg.norm(fit.modes[k].residues)) for k in g]
        for k, v in zip(g, size, strict=True):
            if v < MIN_MEMBER_SHARE * max(size):
                drop.add(k)
                fit.log.append(f"not a mode: the member at {fit.modes[k].frequency_hz:.4g} "
                               f"Hz of a repeated root, its residues {v / max(size):.1g} of "
                               "the root's strongest member's")
    return [m for k, m in enumerate(fit.modes) if k not in drop]


def _appropriated_dwells(grp: ControllerGroup, result: MimoResult, say) -> list[dict]:
    """The appropriated multi-exciter sine dwells on the identified modes
    (:func:`hydromodal.ema.appropriated.run_appropriated_dwells`, docs/model-notes.md
    §46), after the identification with the group in CONTROL and no signal running: one
    dwell per kept mode (a null member of a repeated root that :func:`kept_modes` dropped
    is not dwelled), as JSON-able dicts in the order of ``result.modes`` (each with
    ``mode``, the 1-based number of the result's mode, and ``fit_mode``, its index in the
    fit's modes).  A trip ends them: what was measured before it is kept and the caller
    raises :class:`MimoTripped` with the result.
    """
    from hydromodal.ema.appropriated import AppropriatedSettings, run_appropriated_dwells

    fit = result.fit
    index = {id(m): k for k, m in enumerate(fit.modes)}
    todo = tuple(index[id(m.mode)] for m in result.modes if id(m.mode) in index)
    if not todo:
        return []
    seen: list[str] = []

    def log(msg: str) -> None:  # "[t s] mode r (...)": progress per mode begun
        hit = re.search(r"\bmode (\d+)", msg)
        if hit and hit.group(1) not in seen:
            seen.append(hit.group(1))
        say("appropriated dwell", len(seen), len(todo), 0.0)

    st = AppropriatedSettings(modes=todo,
                              max_response_m_s2=result.settings.max_response_m_s2)
    number = {index[id(m.mode)]: m.index for m in result.modes if id(m.mode) in index}
    out = []
    for d in run_appropriated_dwells(grp, fit, st, log=log):
        j = d.to_json()
        # numbered as the result's modes (1-based, kept modes), the fit's index beside it
        j["fit_mode"], j["mode"] = j["mode"], number[j["mode"]]
        out.append(j)
    return out


def _dwell_stage(grp: ControllerGroup, result: MimoResult, say) -> str:
    """The appropriated dwells as a stage of ``result``; the trip's message if one ended
    them ("" if none: the fit and the dwells before a trip are kept either way)."""
    t0, w0 = grp.time_s, time.perf_counter()
    result.dwells = _appropriated_dwells(grp, result, say)
    if result.dwells:
        result.stages.append({"stage": "dwells", "rig_time_s": grp.time_s - t0,
                              "points": len(result.dwells),
                              "wall_s": time.perf_counter() - w0})
    return _trip_message(grp, "the appropriated dwells") if grp.any_tripped else ""


def run_mimo_ema(cfg: RigConfig, structure: Structure, f_lo: float = 1.0,
                 f_hi: float = 10.0, settings: MimoSettings | None = None,
                 rig: RigGroup | None = None, survey_recorder=None, progress=None,
                 dwell: bool = True) -> MimoResult:
    """The multi-input test: pre-flight, survey, H1 MIMO, poly-reference, CMIF, checks.

    Parameters
    ----------
    cfg : the rig configuration of every exciter.
    structure : the structure, with 2 to 8 exciter points.
    f_lo, f_hi : band [Hz].
    settings : :class:`MimoSettings` (default ones).
    rig : the exciters' group (default: a fresh twin group,
        :func:`~hydromodal.rig.factory.make_twin_group`); its lifecycle is the caller's.
    survey_recorder : optional, with ``append(group_block)`` (every lockstep block of the
        test) and ``mark(stage, f_lo, f_hi)``: ``ema.h5``'s
        :class:`~hydromodal.ema.store.SurveyStore` for a group.
    progress : ``progress(stage, i, n, f)``.
    dwell : run the appropriated dwells (:func:`_appropriated_dwells`).

    Raises
    ------
    InputError
        A structure or settings the test cannot run, or a failed pre-flight.
    MimoTripped
        A trip of any exciter (every exciter stopped in the same tick).
    """
    st = settings or MimoSettings()
    st.validate()
    check_mimo_structure(structure)
    check_mimo_range(st, f_lo, f_hi)
    t_wall = time.perf_counter()
    say = progress or (lambda *a: None)
    if rig is None:
        rig = make_twin_group(cfg, structure)
    names = tuple(structure.exciter_points)
    if tuple(rig.names) != names:
        raise RigError(f"the rig group drives {', '.join(rig.names)}; the structure "
                       f"{structure.name!r} has exciter points {', '.join(names)}")
    want = tuple(f"acc_{n}" for n in structure.sensor_names)
    if tuple(rig.sensor_fields) != want:
        raise RigError(f"the rig group records {', '.join(rig.sensor_fields) or 'no'} "
                       f"accelerometers; the EMA of {structure.name!r} needs "
                       f"{', '.join(want)}")
    design = design_mimo_multisine(cfg, f_lo, f_hi, st.line_spacing_hz, len(names),
                                   st.design, st.realisations, st.seed, st.margin)
    grp = ControllerGroup(cfg, rig, block_s=st.block_s)
    signals = _block_signals(design, names)
    bad = grp.preflight() + sorted({p for s in signals for p in grp.signal_problems(s)})
    if bad:
        raise InputError("pre-flight of the multi-input survey: " + "; ".join(bad))
    if survey_recorder is not None:
        grp.add_listener(survey_recorder.append)
    stages: list[dict] = []
    survey = MimoSurvey(design, design.lines_hz)
    dwell_trip = ""
    try:
        grp.close_loop()
        if grp.any_tripped:
            raise MimoTripped(_trip_message(grp, "closing the loop"),
                              [e.to_json() for e in grp.events], survey)
        if st.rest_s > 0:
            t0 = grp.time_s
            grp.advance(st.rest_s)
            stages.append({"stage": "at rest", "rig_time_s": grp.time_s - t0})
        m = design.samples
        bins = design.bins
        odd_noise = np.setdiff1d(np.arange(max(1, bins[0] - 1), bins[-1] + 2, 2), bins)
        keep = np.union1d(bins, odd_noise)
        sel = (np.searchsorted(keep, bins), np.searchsorted(keep, odd_noise))
        survey.noise_bins_hz = odd_noise * design.fs / m
        t_s0 = grp.time_s
        for b, sig in enumerate(signals):
            t0, w0 = grp.time_s, time.perf_counter()
            where = f"block {b + 1} of {design.n_blocks}"
            if survey_recorder is not None:
                survey_recorder.mark(f"mimo {b + 1}", f_lo, f_hi)
            _play_block(grp, design, sig, st, grp.force_fields, grp.sensor_fields, keep,
                        sel, where, survey, say)
            stages.append({"stage": f"mimo block {b + 1}", "rig_time_s": grp.time_s - t0,
                           "points": int(bins.size), "wall_s": time.perf_counter() - w0})
        survey.rig_time_s = grp.time_s - t_s0
        survey.frf, survey.noise_floor = mimo_frf(survey, st.periods)
        say("identify", 0, 1, f_lo)
        w0 = time.perf_counter()
        frf = survey.frf
        fit = identify_polyref(frf.freqs_hz, frf.h, frf.sigma, f_lo, f_hi)
        stages.append({"stage": "identify", "rig_time_s": 0.0, "points": 0,
                       "wall_s": time.perf_counter() - w0})
        cm = cmif(frf.h)
        modes = []
        for k, pm in enumerate(kept_modes(fit)):
            j = int(np.argmin(np.abs(frf.freqs_hz - pm.frequency_hz)))
            ratio = float(cm[1, j] / cm[0, j]) if cm.shape[0] > 1 and cm[0, j] > 0 else 0.0
            modes.append(MimoMode(k + 1, pm, ratio))
        ds = driving_sensors(structure)
        fz = [(m.frequency_hz, m.damping_ratio) for m in modes]
        rec = reciprocity(frf.freqs_hz, frf.h, ds, fz, frf.sigma)
        dpp = driving_point_phase(frf.freqs_hz, frf.h, ds, fz, frf.sigma)
        result = MimoResult(structure.name, list(structure.sensor_names), list(names), f_lo,
                            f_hi, st, survey, fit, modes, cm, ds, rec, dpp, stages, [], [],
                            0.0, 0.0)
        if dwell and modes:
            dwell_trip = _dwell_stage(grp, result, say)
    finally:
        grp.shutdown()
    events = [e.to_json() for e in grp.events]
    result.events = events
    result.trips = [e for e in events if e.get("trip")]
    result.simulated_s = grp.time_s
    result.wall_s = time.perf_counter() - t_wall
    if dwell_trip:
        raise MimoTripped(dwell_trip, events, survey, result)
    return result


def compare_mimo_with_truth(result: MimoResult, structure: Structure) -> list[dict]:
    """Each identified mode beside its true mode (the twin knows the truth): among the
    true modes within 2 % in frequency the one of the highest MAC, each true mode used
    once (a repeated pair's two members are told apart by their shapes)."""
    truth = structure.shape_matrix()  # (S, R)
    used: set[int] = set()
    rows = []
    for m in result.modes:
        near = [r for r, t in enumerate(structure.modes)
                if abs(t.frequency_hz / m.frequency_hz - 1) <= 0.02 and r not in used]
        if not near:
            near = [int(np.argmin([abs(t.frequency_hz - m.frequency_hz)
                                   for t in structure.modes]))]
        r = max(near, key=lambda q: mac(m.shape, truth[:, q]))
        used.add(r)
        t = structure.modes[r]
        rows.append({
            "true_mode": t.name, "true_frequency_hz": t.frequency_hz,
            "frequency_error_pct": (m.frequency_hz - t.frequency_hz) / t.frequency_hz * 100,
            "true_damping_ratio": t.damping_ratio,
            "damping_error_pct": (m.damping_ratio - t.damping_ratio) / t.damping_ratio * 100,
            "mac": mac(m.shape, truth[:, r])})
    return rows
