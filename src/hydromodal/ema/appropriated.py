"""Appropriated multi-exciter sine dwells: one identified mode at a time, responding alone
(issue 22, docs/model-notes.md §46).

For each mode of a poly-reference fit (:class:`~hydromodal.analysis.modal.polyref.PolyFit`)
the force ratios that make it respond alone come from the identification
(:func:`~hydromodal.analysis.modal.appropriation.appropriate_modes`: real ratios, the
in-phase response and the other modes' share least), and every exciter of a
:class:`~hydromodal.runtime.group.ControllerGroup` runs a sine at the mode with its share
of the force vector.  Per dwell:

1. **Level.**  The force vector ``s F`` (``F`` unit norm) is scaled as a whole: the
   largest exciter at ``share`` of its sine envelope (the survey's
   :func:`~hydromodal.ema.survey.envelope_amplitude`, Table 2.3), lower if the predicted
   response would pass ``max_response_m_s2`` at a sensor.  Which limit set it is
   reported; a ratio is never distorted to fit one exciter's envelope.
2. **Commands.**  Exciter ``k`` moves ``A_k = s |F_k| / (M_k w^2)`` (its moving mass:
   the load cell reads ``M_k`` times the piston's absolute acceleration), in phase or in
   antiphase by the sign of ``F_k``; each exciter's amplitude compensator (eq. 2.23) holds
   its displacement amplitude against that target, as the thesis's dwell does.
3. **The force ratio, held.**  The load cells' settled phasors ``F_m`` are compared with
   the target (``c`` the complex least-squares scale of ``F_m`` on ``F``; the ratio error
   ``||F_m / c - s F|| / s``).  Beyond ``ratio_tol`` the commands-to-forces matrix ``J``
   is measured (each exciter's amplitude in turn a quarter larger, a settled point each:
   the structure couples the exciters, a heavy moving mass reads mostly its mount's
   motion) and Newton steps ``u += J^-1 (s F e^{j arg c} - F_m)`` follow, ``J``
   Broyden-updated, at most ``force_iterations``: the amplitude through the generator's
   one-cycle ramp, the phase by running that exciter ``delta f`` off the dwell frequency
   for a whole number of blocks, which moves its phase accumulator by exactly ``2 pi
   delta f T`` without a step.
4. **Settle** (the SIMO dwell's rule, :func:`hydromodal.ema.run.neighbour_settle`, with
   the appropriated force): the other modes' transients are waited for, ``tau_q ln(a_q /
   tan 0.5 deg)`` with ``a_q`` their share at the reference sensor; the dwelled mode's own
   is extrapolated from :data:`~hydromodal.ema.run.DWELL_WINDOWS` windows of whole cycles
   (:func:`~hydromodal.ema.run.settled_phasor`); the previous dwell's mode rings on after
   its fade-out and is waited for too (the modes are dwelled on from the highest down).
5. **Measure.**  Phase-resonance criterion: each sensor's displacement-to-force phase,
   the reference being the force vector's phase ``arg c``, the sign of the mode's shape
   removed, reads -90 degrees for the mode alone (acceleration +90); sensors at a node of
   the mode (``|shape| < node_share`` of the largest) are reported, not judged.  The MIF of
   the dwell ``1 - ||Re(Y e^-j arg c)||^2 / ||Y||^2`` from the measured responses ``Y``.
6. **Tune** (optional, ``tune_steps``): the phase of the response projected on the mode's
   shape gives, by the single-mode relation ``tan(phi + 90) = (w_n^2 - w^2) / (2 zeta w_n
   w)``, the undamped natural frequency; the dwell moves there (phase-continuous, every
   exciter together, so the ratios' phases stay) until the phase is within
   ``tune_tol_deg``.  Two dwell points of different phase give ``w_n^2`` and ``zeta w_n``
   from that relation (linear in both): the refined damping, when their phases differ by
   more than :data:`DAMPING_MIN_SPREAD_DEG`.

A trip of any exciter stops the group (shared safety, §41); the dwell under way is
returned as ``tripped`` with what it had measured, the modes after it are not run.
A mode whose appropriated force cannot make it respond alone by the model (predicted MIF or
purity below ``isolate_min``: more close modes than exciters, or a pair whose shapes the
exciter points cannot tell apart) is reported ``not-isolable`` and not dwelled.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from hydromodal.analysis.modal.appropriation import Appropriation, appropriate_modes
from hydromodal.analysis.modal.mif import dwell_mif
from hydromodal.control.params import Signal
from hydromodal.ema.run import DWELL_PHASE_SIGMA_DEG, DWELL_WINDOWS, settled_phasor, window_leakage
from hydromodal.ema.survey import envelope_amplitude
from hydromodal.errors import InputError
from hydromodal.plant.compiled import plant_params

if TYPE_CHECKING:
    from hydromodal.analysis.modal.polyref import PolyFit
    from hydromodal.runtime.group import ControllerGroup

#: two dwell points must differ by this much in phase [deg] for the damping from them
DAMPING_MIN_SPREAD_DEG = 10.0


@dataclass
class AppropriatedSettings:
    """How the appropriated dwells run (docs/model-notes.md §46)."""

    share: float = 0.6  #: the largest exciter's amplitude / its sine envelope
    max_response_m_s2: float = 2.0  #: predicted response kept below this at every sensor
    ratio_tol: float = 0.02  #: ``||F_m / c - s F|| / ||s F||`` accepted (2 %: ~1 deg)
    force_iterations: int = 3  #: corrections of the commands at most, per dwell point
    tune_steps: int = 2  #: frequency steps to the phase resonance (0: dwell at the fit's)
    tune_tol_deg: float = 0.5  #: the modal phase within this of -90: tuned
    phase_tol_deg: float = 10.0  #: each sensor's phase within this of -90: the check
    node_share: float = 0.1  #: sensors with |shape| below this share: nodes, not judged
    isolate_min: float = 0.95  #: the model's MIF and purity below this: not isolable
    mif_min: float = 0.95  #: the dwell's MIF target (the issue's)
    compensate: bool = True  #: each exciter's amplitude compensator on (eq. 2.23)
    compensate_timeout_s: float = 30.0
    own_settle_tau: float = 1.0  #: the dwelled mode's time constants before its windows
    max_settle_s: float = 300.0
    #: which of the fit's modes (indices) to dwell on; ``None``: every one
    modes: tuple[int, ...] | None = None

    def validate(self) -> None:
        """Refuse settings outside their meaning (one line naming the field)."""
        checks = [("share", 0 < self.share <= 1.0, "(0, 1]"),
                  ("max_response_m_s2", 0 < self.max_response_m_s2 <= 100, "(0, 100]"),
                  ("ratio_tol", 0 < self.ratio_tol < 1, "(0, 1)"),
                  ("force_iterations", 0 <= self.force_iterations <= 10, "0..10"),
                  ("tune_steps", 0 <= self.tune_steps <= 10, "0..10"),
                  ("tune_tol_deg", 0 < self.tune_tol_deg < 45, "(0, 45)"),
                  ("phase_tol_deg", 0 < self.phase_tol_deg < 90, "(0, 90)"),
                  ("node_share", 0 <= self.node_share < 1, "[0, 1)"),
                  ("isolate_min", 0 <= self.isolate_min <= 1, "[0, 1]"),
                  ("mif_min", 0 <= self.mif_min <= 1, "[0, 1]"),
                  ("own_settle_tau", 0 <= self.own_settle_tau <= 20, "[0, 20]")]
        for name, ok, rng in checks:
            if not ok:
                raise InputError(f"appropriated dwell setting {name} = {getattr(self, name)!r}"
                                 f" outside {rng}")


@dataclass
class DwellPoint:
    """One settled measurement of an appropriated dwell."""

    frequency_hz: float
    command_m: np.ndarray  #: (N,) complex command phasors (amplitude [m], start phase)
    force_n: np.ndarray  #: (N,) complex settled load-cell phasors [N]
    response: np.ndarray  #: (S,) complex settled acceleration phasors [m/s^2]
    ratio_error: float  #: ``||F_m / c - s F|| / ||s F||``
    mif: float  #: of the dwell, from the measured forces and responses
    modal_phase_deg: float  #: the response on the mode's shape, displacement to force
    probe: bool = False  #: a point of the commands-to-forces matrix's measurement

    def to_json(self) -> dict:
        return {"frequency_hz": self.frequency_hz,
                "command_amplitude_m": np.abs(self.command_m).tolist(),
                "command_phase_deg": np.degrees(np.angle(self.command_m)).tolist(),
                "force_amplitude_n": np.abs(self.force_n).tolist(),
                "force_phase_deg": np.degrees(np.angle(self.force_n)).tolist(),
                "ratio_error": self.ratio_error, "mif": self.mif,
                "modal_phase_deg": self.modal_phase_deg, "probe": self.probe}


@dataclass
class AppropriatedDwell:
    """The appropriated dwell of one identified mode (:func:`run_appropriated_dwells`).

    ``status``: ``ok`` (MIF and every judged sensor's phase within target), ``mif-low``,
    ``phase-off``, ``not-isolable`` (not dwelled), ``tripped`` (a trip stopped it: what was
    measured before is kept), ``refused`` (the group refused the sines).
    """

    mode: int  #: index in the fit's modes
    frequency_hz: float  #: identified
    damping_ratio: float  #: identified
    status: str
    reason: str = ""
    exciters: tuple[str, ...] = ()
    target_ratio: np.ndarray = field(default_factory=lambda: np.zeros(0))  #: (N,) real
    predicted_mif: float = math.nan  #: the model's, at the appropriated line
    predicted_purity: float = math.nan
    force_level_n: float = math.nan  #: ``s``: the force vector's norm commanded [N]
    level_limit: str = ""  #: what set ``s`` (share, an exciter's envelope, the response)
    scaled: list[str] = field(default_factory=list)  #: every scaling of the whole vector
    points: list[DwellPoint] = field(default_factory=list)
    sensors: tuple[str, ...] = ()
    sensor_phase_deg: np.ndarray = field(default_factory=lambda: np.zeros(0))  #: (S,)
    judged: np.ndarray = field(default_factory=lambda: np.zeros(0, bool))  #: (S,)
    mif: float = math.nan  #: of the last point
    refined_frequency_hz: float | None = None
    refined_damping_ratio: float | None = None
    refined_note: str = ""
    compensation_ratio: list[float] = field(default_factory=list)
    trip: tuple[str, str] | None = None  #: (exciter, trip) when a trip stopped it
    time_s: float = math.nan  #: rig time at its end

    @property
    def last(self) -> DwellPoint | None:
        return self.points[-1] if self.points else None

    @property
    def achieved_ratio(self) -> np.ndarray:
        """``(N,)`` complex: the last point's forces over the force vector's phase and
        norm, comparable with :attr:`target_ratio`."""
        if not self.points:
            return np.full(len(self.exciters), np.nan + 0j)
        fm = self.points[-1].force_n
        c = complex(self.target_ratio @ fm)
        return fm / (c / abs(c)) / np.linalg.norm(fm)

    @property
    def max_phase_dev_deg(self) -> float:
        """The largest ``|phase + 90|`` over the judged sensors."""
        if not self.judged.any() or self.sensor_phase_deg.size != self.judged.size:
            return math.nan  # nothing measured (yet)
        return float(np.max(np.abs(self.sensor_phase_deg[self.judged] + 90.0)))

    def to_json(self) -> dict:
        ach = self.achieved_ratio
        fin = [v if v is not None and math.isfinite(v) else None
               for v in (self.mif, self.predicted_mif, self.predicted_purity,
                         self.force_level_n, self.time_s, self.max_phase_dev_deg)]
        return {
            "mode": self.mode, "frequency_hz": self.frequency_hz,
            "damping_ratio": self.damping_ratio, "status": self.status,
            "reason": self.reason, "exciters": list(self.exciters),
            "target_ratio": [float(v) for v in self.target_ratio],
            "achieved_ratio_re": [float(v) for v in ach.real],
            "achieved_ratio_im": [float(v) for v in ach.imag],
            "ratio_error": self.points[-1].ratio_error if self.points else None,
            "mif": fin[0], "predicted_mif": fin[1], "predicted_purity": fin[2],
            "force_level_n": fin[3], "level_limit": self.level_limit,
            "scaled": list(self.scaled),
            "dwell_frequency_hz": self.points[-1].frequency_hz if self.points else None,
            "sensors": list(self.sensors),
            "sensor_phase_deg": [float(v) for v in self.sensor_phase_deg],
            "judged": [bool(v) for v in self.judged],
            "max_phase_dev_deg": fin[5],
            "refined_frequency_hz": self.refined_frequency_hz,
            "refined_damping_ratio": self.refined_damping_ratio,
            "refined_note": self.refined_note,
            "compensation_ratio": list(self.compensation_ratio),
            "trip": list(self.trip) if self.trip else None, "time_s": fin[4],
            "points": [p.to_json() for p in self.points]}


class _Tripped(Exception):
    """A trip stopped the group during a dwell."""


def run_appropriated_dwells(group: ControllerGroup, fit: PolyFit,
                            settings: AppropriatedSettings | None = None,
                            log: Callable[[str], None] | None = None,
                            appropriations: list[Appropriation] | None = None,
                            ) -> list[AppropriatedDwell]:
    """Run an appropriated multi-exciter sine dwell on every mode of ``fit``.

    Parameters
    ----------
    group
        The exciters in lockstep, loop closed and at rest (:meth:`ControllerGroup.close_loop`);
        the fit's references are its exciters in :attr:`ControllerGroup.names` order and its
        outputs its sensors (:attr:`ControllerGroup.sensor_fields` order).
    fit
        The poly-reference identification
        (:func:`~hydromodal.analysis.modal.polyref.identify_polyref`).
    settings
        :class:`AppropriatedSettings` (default: its defaults).
    log
        Called with one line per step (``None``: quiet).
    appropriations
        The force ratios per mode (default: :func:`appropriate_modes` of ``fit``).

    Returns
    -------
    list of AppropriatedDwell, in the fit's mode order; after a trip the dwell it stopped
    (``tripped``) and no later one.

    Raises
    ------
    InputError
        The fit's references or sensors are not the group's, a setting is out of range,
        or the group is tripped.
    """
    st = settings or AppropriatedSettings()
    st.validate()
    say = log or (lambda _m: None)
    if group.any_tripped:
        o = group.trip_origin
        raise InputError("appropriated dwells refused: the group is tripped"
                         + (f" (exciter {o[0]!r}: {o[1]})" if o else "") + "; reset it first")
    s_n, n_in = fit.linear.psi.shape[0], fit.participation.shape[1]
    if n_in != len(group.names):
        raise InputError(f"the fit has {n_in} references but the group {len(group.names)} "
                         f"exciters ({', '.join(group.names)})")
    if s_n != len(group.sensor_fields):
        raise InputError(f"the fit has {s_n} outputs but the group {len(group.sensor_fields)}"
                         " sensors")
    apps = appropriations if appropriations is not None else appropriate_modes(fit)
    todo = range(len(fit.modes)) if st.modes is None else st.modes
    bad = [k for k in todo if not 0 <= k < len(fit.modes)]
    if bad:
        raise InputError(f"appropriated dwell setting modes: {bad} not among the fit's "
                         f"{len(fit.modes)} modes")
    if len(apps) != len(fit.modes):
        raise InputError(f"{len(apps)} appropriations for the fit's {len(fit.modes)} modes")
    run = _Runner(group, fit, st, lambda msg: say(f"[{group.time_s:.1f} s] {msg}"))
    out: dict[int, AppropriatedDwell] = {}
    # highest mode first: a dwelled mode rings on after its fade-out, the higher the
    # shorter
    for r in sorted(set(todo), key=lambda k: -fit.modes[k].frequency_hz):
        d = run.one(r, apps[r])
        out[r] = d
        if d.status == "tripped":
            break
    return [out[r] for r in sorted(out)]


class _Runner:
    def __init__(self, group: ControllerGroup, fit: PolyFit, st: AppropriatedSettings,
                 say: Callable[[str], None]) -> None:
        self.g, self.fit, self.st, self.say = group, fit, st, say
        self.fs = group.rig.rate_hz
        self.masses = np.array([plant_params(c).m for c in group.cfgs])
        self.prev: tuple[int, float, float] | None = None  # (mode, response, end time)
        self.sensors = tuple(s.removeprefix("acc_") for s in group.sensor_fields)
        self.rows = group.force_fields + group.sensor_fields
        self.shape = np.zeros(len(self.sensors))  # the dwelled mode's, signed to its force

    # ---- the model's view --------------------------------------------------------------
    def response(self, f: float, force: np.ndarray) -> np.ndarray:
        """(S,) predicted acceleration phasors of a real force vector at ``f``."""
        return self.fit.synthesise(np.array([f]))[:, :, 0] @ force

    def _tau(self, r: int) -> float:
        m = self.fit.modes[r]
        return 1.0 / (2 * math.pi * m.frequency_hz * max(m.damping_ratio, 1e-4))

    def others_settle(self, r: int, f: float, force: np.ndarray, cycles: int) -> float:
        """The other modes' transients at the reference sensor (the SIMO rule of
        :func:`hydromodal.ema.run.neighbour_settle`, with the appropriated force)."""
        m = self.fit.modes[r]
        k = int(np.argmax(np.abs(m.shape)))
        total = abs(self.response(f, force)[k])
        eps = math.tan(math.radians(DWELL_PHASE_SIGMA_DEG))
        t = 0.0
        for q, mq in enumerate(self.fit.modes):
            if q == r:
                continue
            hq = self.fit.mode_contribution(np.array([f]), q)[:, :, 0] @ force
            a = abs(hq[k]) * (mq.frequency_hz / f) ** 2 / max(total, 1e-300) \
                * window_leakage(mq.frequency_hz, f, cycles)
            if a > eps:
                t = max(t, math.log(a / eps) * self._tau(q))
        return t

    def ringing(self, r: int, f: float, force: np.ndarray, cycles: int) -> float:
        """The previous dwell's mode, ringing on at the reference sensor (0: none)."""
        if self.prev is None or self.prev[0] == r:
            return 0.0
        q, resp, t_end = self.prev
        mq = self.fit.modes[q]
        eps = math.tan(math.radians(DWELL_PHASE_SIGMA_DEG))
        now = float(np.max(np.abs(self.response(f, force))))
        a = resp / max(now, 1e-300) * window_leakage(mq.frequency_hz, f, cycles)
        return self._tau(q) * math.log(a / eps) - (self.g.time_s - t_end) if a > eps else 0.0

    # ---- the rig -----------------------------------------------------------------------
    def _check(self) -> None:
        if self.g.any_tripped:
            raise _Tripped

    def advance(self, seconds: float) -> None:
        t_end = self.g.time_s + seconds
        while self.g.time_s < t_end - 1e-12:
            self.g.advance(min(1.0, t_end - self.g.time_s))
            self._check()

    def set_all(self, f: float | np.ndarray, u: np.ndarray) -> None:
        fk = np.broadcast_to(np.asarray(f, float), u.shape)
        self.g.set_signals({k: Signal("sine", max(float(abs(u[k])), 1e-6), float(fk[k]),
                                      phase_rad=float(np.angle(u[k]) % (2 * math.pi)))
                            for k in range(u.size)})

    def shift_phases(self, f: float, u: np.ndarray, dphi: np.ndarray) -> None:
        """Each exciter's running phase moved by ``dphi`` [rad] without a step: ``f +
        dphi / (2 pi T)`` for a whole number of blocks ``T``, then ``f`` again."""
        big = float(np.max(np.abs(dphi)))
        if big < 1e-6:
            return
        blk = self.g.block_ticks / self.fs
        # at most 0.5 % off the dwell frequency, at least two cycles
        t = max(2.0 / f, big / (2 * math.pi * 0.005 * f))
        nb = math.ceil(t / blk - 1e-9)
        self.set_all(f + dphi / (2 * math.pi * nb * blk), u)
        for _ in range(nb):  # whole blocks, counted: the phase gained is exact
            self.g.advance(blk)
            self._check()
        self.set_all(f, u)

    def wait_compensators(self, weights: np.ndarray) -> None:
        """Until every exciter carrying >= 10 % of the force has its amplitude compensated
        (converged), or the timeout."""
        if not self.st.compensate:
            return
        ctl = [c for c, w in zip(self.g.controllers, weights, strict=True) if w >= 0.1]

        def done(c) -> bool:  # converged, or at its clamp (it can do no more)
            rc, p = float(c.cs.comp.rc), c.cp.comp
            return (c.compensator.converged or c.compensator.updates > 0
                    and not float(p.rc_min) < rc < float(p.rc_max))

        self.g.run_until(lambda g: all(c.signal_at_full_amplitude for c in g.controllers)
                         and all(done(c) for c in ctl), self.st.compensate_timeout_s)
        self._check()

    def measure(self, f: float, cycles: int) -> tuple[np.ndarray, np.ndarray]:
        """Settled phasors (forces, responses) from :data:`DWELL_WINDOWS` windows of
        ``cycles`` whole cycles each (the dwelled mode's transient extrapolated)."""
        n_cyc = int(round(self.fs / f * cycles))
        n_w = DWELL_WINDOWS
        self.g.start_capture()
        try:
            self.advance(n_w * n_cyc / self.fs)  # a trip ends it at once
        finally:
            blk = self.g.stop_capture()
        data = np.asarray(blk[list(self.rows)], float)
        tt = np.asarray(blk["time"], float)
        n_have = data.shape[1]
        wins, noises = [], []
        for i in range(n_w):
            sl = slice(n_have - (n_w - i) * n_cyc, n_have - (n_w - 1 - i) * n_cyc)
            c, s = _phasors(data[:, sl], tt[sl], f)
            wins.append(c)
            noises.append(s)
        c, _, _ = settled_phasor(wins, noises[-1])
        n_in = len(self.g.names)
        return c[:n_in], c[n_in:]

    # ---- one mode ----------------------------------------------------------------------
    def one(self, r: int, app: Appropriation) -> AppropriatedDwell:
        g, st, m = self.g, self.st, self.fit.modes[r]
        d = AppropriatedDwell(r, m.frequency_hz, m.damping_ratio, "ok",
                              exciters=tuple(g.names), target_ratio=np.asarray(app.force, float),
                              predicted_mif=app.mif, predicted_purity=app.purity,
                              sensors=self.sensors)
        pm = app.mif
        pp = app.purity if math.isfinite(app.purity) else 1.0
        if min(pm, pp) < st.isolate_min:
            d.status = "not-isolable"
            d.reason = (f"the force ratios ({_ratios(app.force)}) make the mode at most "
                        f"MIF {pm:.3f}, purity {pp:.3f} of the response by the fit (below "
                        f"{st.isolate_min:g}): {len(g.names)} exciter(s) at "
                        f"{', '.join(g.names)} cannot isolate it from its neighbours; not "
                        "dwelled")
            self.say(f"mode {r + 1} ({m.frequency_hz:.4g} Hz): {d.reason}")
            return d
        try:
            self._dwell(d, r, app)
        except _Tripped:
            o = g.trip_origin
            d.status, d.trip = "tripped", o
            d.reason = (f"exciter {o[0]!r} tripped ({o[1]}): every exciter stopped; "
                        f"{len(d.points)} point(s) measured before" if o else
                        "a trip stopped the group")
            self.say(f"mode {r + 1}: {d.reason}")
        except (InputError, np.linalg.LinAlgError, ZeroDivisionError) as exc:
            # a refusal of the group, or a commands-to-forces matrix that cannot be
            # inverted (an exciter that does not move the forces): this mode is not
            # dwelled, the ones before and after it are, nothing is lost
            d.status = "refused"
            d.reason = (str(exc) if isinstance(exc, InputError) else
                        f"the force correction failed ({type(exc).__name__}: {exc}): an "
                        "exciter's command does not move the measured forces")
            self.say(f"mode {r + 1}: refused: {d.reason}")
            if g.running and not g.any_tripped:
                g.stop_signals()
                g.run_until(lambda gg: not gg.running, 60.0)
        d.time_s = g.time_s
        return d

    def _level(self, d: AppropriatedDwell, f: float, force: np.ndarray) -> tuple[float, str]:
        """The force vector's norm ``s`` [N]: the largest exciter at ``share`` of its
        envelope, or lower for the response limit; and what set it."""
        w = 2 * math.pi * f
        env = np.array([envelope_amplitude(c, f) for c in self.g.cfgs])
        fmax = self.st.share * self.masses * w * w * env
        per = np.where(np.abs(force) > 1e-12, fmax / np.maximum(np.abs(force), 1e-300),
                       np.inf)
        k = int(np.argmin(per))
        s, why = float(per[k]), (f"exciter {self.g.names[k]!r} at {self.st.share:g} of its "
                                 "envelope")
        resp = float(np.max(np.abs(self.response(f, force))))
        if resp * s > self.st.max_response_m_s2:
            s = self.st.max_response_m_s2 / resp
            why = f"the predicted response ({self.st.max_response_m_s2:g} m/s^2 at a sensor)"
        return s, why

    def _fit_envelope(self, d: AppropriatedDwell, f: float, u: np.ndarray, s: float
                      ) -> tuple[np.ndarray, float]:
        """Commands inside every exciter's envelope: the whole vector scaled down (the
        ratio kept), the scaling reported."""
        env = np.array([envelope_amplitude(c, f) for c in self.g.cfgs])
        over = np.abs(u) / env
        k = int(np.argmax(over))
        if over[k] <= 1.0:
            return u, s
        note = (f"force vector scaled to {1 / over[k]:.1%} at {f:.4g} Hz: exciter "
                f"{self.g.names[k]!r} would need {abs(u[k]) * 1e3:.3g} mm, beyond its "
                f"envelope {env[k] * 1e3:.3g} mm")
        d.scaled.append(note)
        self.say(note)
        return u / over[k], s / over[k]

    def _dwell(self, d: AppropriatedDwell, r: int, app: Appropriation) -> None:
        g, st, m = self.g, self.st, self.fit.modes[r]
        force = np.asarray(app.force, float)
        f = float(app.frequency_hz)
        w = 2 * math.pi * f
        s, d.level_limit = self._level(d, f, force)
        d.force_level_n = s
        u = s * force / (self.masses * w * w) + 0j
        u, s = self._fit_envelope(d, f, u, s)
        d.force_level_n = s
        cycles = max(2, math.ceil(f * 0.25 * self._tau(r)))
        # the shape's sign that makes the mode's displacement read -90 deg from this
        # force (the shape and the ratios each have an arbitrary sign)
        shape = np.asarray(m.shape, float)
        own = -(self.fit.mode_contribution(np.array([f]), r)[:, :, 0] @ force)
        if float(np.imag(shape @ own)) > 0:
            shape = -shape
        self.shape = shape
        d.judged = np.abs(shape) >= st.node_share * np.max(np.abs(shape))
        self.say(f"mode {r + 1} ({m.frequency_hz:.4g} Hz): forces {_ratios(force)} x "
                 f"{s:.3g} N ({d.level_limit})")
        for c in g.controllers:
            c.set_compensator(st.compensate)
            c.reset_compensator()
        self.set_all(f, u)
        # the force in newtons, as the previous dwell's response is in m/s^2
        wait = self.ringing(r, f, s * force, cycles)
        if wait > 0:
            self.say(f"mode {r + 1}: {wait:.1f} s for the previous mode's ringing")
            self.advance(min(wait, st.max_settle_s))
        g.start_signals()
        weights = np.abs(force) / np.max(np.abs(force))
        tuned = 0
        jac = None  # the commands-to-forces matrix at this frequency
        last = None  # (u, forces) of the previous correction's point

        def settled() -> tuple[np.ndarray, np.ndarray]:
            # fade-in or ramp, the compensators, the other modes' transients, then the
            # windows from which the mode's own is extrapolated
            self.wait_compensators(weights)
            settle = max(self.others_settle(r, f, force, cycles),
                         st.own_settle_tau * self._tau(r))
            self.advance(min(settle, st.max_settle_s))
            return self.measure(f, cycles)

        n_corr = 0
        while True:
            fm, y = settled()
            p = self._point(d, f, u, fm, y, s)
            self.say(f"mode {r + 1} at {f:.5g} Hz: ratio error {p.ratio_error:.2%}, MIF "
                     f"{p.mif:.4f}, modal phase {p.modal_phase_deg:.2f} deg")
            if p.ratio_error > st.ratio_tol and n_corr < st.force_iterations:
                if jac is None:
                    jac, u, fm = self._probe(d, r, f, u, fm, settled)
                else:
                    du, df = u - last[0], fm - last[1]
                    n2 = float(np.real(np.vdot(du, du)))
                    if n2 > 0:  # Broyden's update
                        jac = jac + np.outer(df - jac @ du, du.conj()) / n2
                last = (u.copy(), fm.copy())
                c = complex(force @ fm)
                u_new = u + np.linalg.solve(jac, s * force * (c / abs(c)) - fm)
                u_new, s = self._fit_envelope(d, f, u_new, s)
                d.force_level_n = s
                dphi = np.angle(u_new / np.where(u == 0, 1, u))
                self.set_all(f, np.abs(u_new) * np.exp(1j * np.angle(u)))
                self.shift_phases(f, np.abs(u_new) * np.exp(1j * np.angle(u)), dphi)
                u = u_new
                n_corr += 1
                continue
            dev = p.modal_phase_deg + 90.0
            if abs(dev) > st.tune_tol_deg and tuned < st.tune_steps:
                tz = m.damping_ratio * math.tan(math.radians(max(min(dev, 80.0), -80.0)))
                f_new = f * (tz + math.sqrt(1.0 + tz * tz))
                u = u * (f / f_new) ** 2  # the same force at the new frequency
                u, s = self._fit_envelope(d, f_new, u, s)
                d.force_level_n = s
                f = f_new
                self.set_all(f, u)
                tuned += 1
                jac, last, n_corr = None, None, 0
                continue
            break
        self._finish(d, r, p, shape)
        d.compensation_ratio = [float(c.compensator.ratio) for c in g.controllers]
        resp = float(np.max(np.abs(p.response)))
        g.stop_signals()
        g.run_until(lambda gg: not gg.running, 60.0)
        self._check()
        self.prev = (r, resp, g.time_s)

    def _probe(self, d: AppropriatedDwell, r: int, f: float, u: np.ndarray,
               fm: np.ndarray, settled) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The commands-to-forces matrix ``dF / du`` ``(N, N)`` complex, measured: each
        exciter's command in turn changed in amplitude by a quarter (down if up would
        leave its envelope), a settled point each.  The structure couples the exciters
        (a heavy moving mass on a resonating mount reads mostly the structure's motion:
        its own gain alone is far from the matrix), so one column per exciter.  Returns
        the matrix and the last probe's commands and forces."""
        n = u.size
        jac = np.zeros((n, n), complex)
        env = np.array([envelope_amplitude(c, f) for c in self.g.cfgs])
        big = float(np.max(np.abs(u)))
        for k in range(n):
            mag = max(abs(u[k]), 0.1 * big * self.masses.max() / self.masses[k])
            ph = np.exp(1j * np.angle(u[k])) if abs(u[k]) > 1e-6 else 1.0
            step = 0.25 * mag * ph
            if abs(u[k] + step) > env[k]:
                step = -step if abs(u[k] - step) > 1e-6 else 0.5 * step
            u2 = u.copy()
            u2[k] = u[k] + step
            # a probe moves the amplitude only (a phase of 0 or pi: the sign flips none)
            self.set_all(f, u2)
            f2, y2 = settled()
            self._point(d, f, u2, f2, y2, d.force_level_n, probe=True)
            jac[:, k] = (f2 - fm) / step
            u, fm = u2, f2
        self.say(f"mode {r + 1}: commands-to-forces matrix probed ({n} points)")
        return jac, u, fm

    def _point(self, d: AppropriatedDwell, f: float, u: np.ndarray, fm: np.ndarray,
               y: np.ndarray, s: float, probe: bool = False) -> DwellPoint:
        force, shape = d.target_ratio, self.shape
        c = complex(force @ fm) / s
        err = float(np.linalg.norm(fm / c - s * force) / s)
        mi, theta = dwell_mif(y, fm, force)
        disp = -y * np.exp(-1j * theta)  # the displacement's phasor (times w^2)
        sgn = np.where(shape >= 0, 1.0, -1.0)
        d.sensor_phase_deg = _wrap_deg(np.degrees(np.angle(disp * sgn)))
        modal = complex(shape @ disp)
        p = DwellPoint(f, u.copy(), fm, y, err, mi, float(_wrap_deg(math.degrees(
            np.angle(modal)))), probe)
        d.points.append(p)
        d.mif = mi
        return p

    def _finish(self, d: AppropriatedDwell, r: int, p: DwellPoint, shape: np.ndarray) -> None:
        st, m = self.st, self.fit.modes[r]
        dev = p.modal_phase_deg + 90.0
        tz = m.damping_ratio * math.tan(math.radians(max(min(dev, 80.0), -80.0)))
        d.refined_frequency_hz = p.frequency_hz * (tz + math.sqrt(1.0 + tz * tz))
        # the damping from two points of different phase (the last two frequencies)
        pts = {}
        for q in d.points:
            if not q.probe and (q.ratio_error <= st.ratio_tol or q is p):
                pts[q.frequency_hz] = q
        fr = sorted(pts.values(), key=lambda q: abs(q.modal_phase_deg + 90.0))
        notes = []
        if len(fr) >= 2:
            a, b = fr[0], fr[-1]
            spread = abs(a.modal_phase_deg - b.modal_phase_deg)
            if spread >= DAMPING_MIN_SPREAD_DEG:
                rows, rhs = [], []
                for q in (a, b):
                    wq = 2 * math.pi * q.frequency_hz
                    tq = math.tan(math.radians(q.modal_phase_deg + 90.0))
                    rows.append([1.0, -2.0 * wq * tq])
                    rhs.append(wq * wq)
                wn2, zw = np.linalg.solve(np.array(rows), np.array(rhs))
                if wn2 > 0 and zw > 0:
                    wn = math.sqrt(wn2)
                    d.refined_damping_ratio = float(zw / wn)
                    notes.append(f"damping from the phases at {a.frequency_hz:.5g} and "
                                 f"{b.frequency_hz:.5g} Hz")
            else:
                notes.append(f"damping not refined: the dwell points' phases differ by "
                             f"{spread:.1f} deg (< {DAMPING_MIN_SPREAD_DEG:g})")
        else:
            notes.append("damping not refined: one dwell frequency")
        d.refined_note = "; ".join(notes)
        bad = []
        if not p.mif >= st.mif_min:
            bad.append(f"MIF {p.mif:.4f} below {st.mif_min:g}")
        if d.judged.any() and d.max_phase_dev_deg > st.phase_tol_deg:
            k = int(np.argmax(np.where(d.judged, np.abs(d.sensor_phase_deg + 90), -1)))
            bad.append(f"sensor {self.sensors[k]} at {d.sensor_phase_deg[k]:.1f} deg, "
                       f"{d.max_phase_dev_deg:.1f} deg from -90 (tolerance "
                       f"{st.phase_tol_deg:g})")
        if p.ratio_error > st.ratio_tol:
            bad.append(f"force ratio {p.ratio_error:.1%} off the target after "
                       f"{st.force_iterations} correction(s)")
        if bad:
            d.status = "mif-low" if not p.mif >= st.mif_min else "phase-off"
            d.reason = "; ".join(bad)
            # a dwell that fails its checks does not vouch for a frequency (issue 19's
            # third defect, as the one-exciter dwell: model-notes §46)
            d.refined_frequency_hz = d.refined_damping_ratio = None
            d.refined_note = "not published: the dwell failed its checks"


def _phasors(seg: np.ndarray, t: np.ndarray, f: float) -> tuple[np.ndarray, np.ndarray]:
    """Phasors ``y = Re(c e^{j w t})`` (absolute time: one reference for every window)
    of each row and their standard deviations from the residual."""
    n = seg.shape[1]
    wt = 2 * math.pi * f * t
    basis = np.column_stack([np.cos(wt), np.sin(wt), np.ones(n)])
    coef, *_ = np.linalg.lstsq(basis, seg.T, rcond=None)
    res = seg.T - basis @ coef
    var = np.sum(res**2, axis=0) / max(n - 3, 1)
    return coef[0] - 1j * coef[1], np.sqrt(4.0 * var / n)


def _wrap_deg(v):
    return (np.asarray(v, float) + 180.0) % 360.0 - 180.0


def _ratios(force: np.ndarray) -> str:
    return "[" + ", ".join(f"{v:+.3f}" for v in force) + "]"


__all__ = ["AppropriatedDwell", "AppropriatedSettings", "DwellPoint",
           "run_appropriated_dwells"]
