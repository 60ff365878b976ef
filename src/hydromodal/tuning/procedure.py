"""The tuning procedure of thesis §2.3.4, as one fast command.

For a load mass, a model and a set of (frequency, amplitude) conditions (default: Table
2.3) every step of the thesis's eleven-step procedure is run on the compiled simulator:

1. pole magnitudes and derivative-time limits (Tables 2.4, 2.5);
2. Sp per condition (eq. 2.18);
3. P-only steps of each amplitude: K_u and T_u (sustained oscillation, cross-checked with
   the linear model's gain margin), K_spc (Sr = sqrt(3) Sp), K_sp (Sr = Sp), K_OS (10 %
   overshoot, kept only below K_spc), K_CD (largest gain without overshoot);
4. P-only sines at K_OS / K_spc: main-harmonic and static errors (Tables 2.6, 2.7);
5. K_sine: the gain with the smallest |main-harmonic error| (Table 2.8) among gains
   whose steps do not oscillate (§2.3.3: at or below K_OS and K_spc), found by a
   log-spaced bracket and Brent refinement (root or bounded minimum); the error it leaves
   for the compensator and the sensitivity of every gain (% amplitude error per % gain)
   are reported;
6. harmonics above 2 % of the amplitude;
7. the amplitude compensator on the runtime sequencer at K_sine (Tables 2.9, 2.10);
8. PD step and sine where derivative action is feasible (Table 2.5 ranges), and the
   Ziegler-Nichols values of Table 2.2 for comparison.

Every search reports in ``notes`` when no gain meets its condition instead of returning a
bracket end.
"""

from __future__ import annotations

import math
import os
import time
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field

import numpy as np
from scipy import optimize

from hydromodal.analysis.envelope import sp
from hydromodal.analysis.harmonics import harmonic_errors
from hydromodal.analysis.step import step_metrics
from hydromodal.config import RigConfig
from hydromodal.config.limits import SQRT3
from hydromodal.control.params import Signal
from hydromodal.jsonsafe import json_safe
from hydromodal.plant.linear import loop_gain, pole_summary
from hydromodal.rig.simulate import simulate, with_gains
from hydromodal.tuning.condition import (
    Compensated,
    CompensatorNeed,
    ConditionResult,
    GainResult,
    Harmonic,
    PdResult,
    ReferenceSine,
    TuningRun,
    ZieglerNichols,
)

KP_MIN = 0.2
KP_MAX = 1000.0
NO_OVERSHOOT_PCT = 0.1  #: "no overshoot" for K_CD
OVERSHOOT_TARGET_PCT = 10.0  #: K_OS


@dataclass
class Evaluator:
    """Cached step/sine evaluations for one (configuration, model, condition)."""

    cfg: RigConfig
    model: str
    frequency_hz: float
    amplitude_m: float
    evaluations: int = 0
    _steps: dict = field(default_factory=dict)
    _sines: dict = field(default_factory=dict)

    def _cfg(self, kp: float, td: float) -> RigConfig:
        return with_gains(self.cfg, kp=kp, ti=math.inf, td=td)

    def step(self, kp: float, td: float = 0.0, long: bool = False):
        """Step metrics and record of a P(D) step of the condition's amplitude."""
        key = (round(kp, 12), td, long)
        if key not in self._steps:
            cfg = self._cfg(kp, td)
            tau = 1.0 / loop_gain(cfg, kp)
            # long enough to settle (the overshoot is measured against the final value)
            dur = min(max(0.3, 15.0 * tau), 30.0) if not long else min(max(1.0, 40 * tau), 8.0)
            res = simulate(cfg, Signal("step", self.amplitude_m), dur, self.model)
            m = step_metrics(res.time, res.position, self.amplitude_m)
            self._steps[key] = (m, res)
            self.evaluations += 1
        return self._steps[key]

    def sine(self, kp: float, td: float = 0.0):
        """Harmonic errors of a P(D) sine at the condition (second half analysed)."""
        key = (round(kp, 12), td)
        if key not in self._sines:
            cfg = self._cfg(kp, td)
            f = self.frequency_hz
            settle = min(max(1.0, 12.0 / loop_gain(cfg, kp)), 4.0)
            dur = 2 * max(settle, 6.0 / f)
            res = simulate(cfg, Signal("sine", self.amplitude_m, f), dur, self.model)
            half = slice(res.time.size // 2, None)
            he = harmonic_errors(res.reference[half], res.position[half], cfg.controller.rate_hz,
                                 f)
            unstable = not np.all(np.isfinite(res.position)) or (
                np.max(np.abs(res.position)) >= 0.999 * cfg.stroke_max_m)
            self._sines[key] = (he, unstable)
            self.evaluations += 1
        return self._sines[key]

    def sustained(self, kp: float) -> tuple[bool, float]:
        """Whether a P step at ``kp`` oscillates without decaying; and its period [s]."""
        _, res = self.step(kp, long=True)
        e = res.reference - res.position
        n = e.size
        a = np.max(np.abs(e[n // 3: 2 * n // 3]))
        b = np.max(np.abs(e[2 * n // 3:]))
        scale = abs(self.amplitude_m)
        grows = b > 1e-4 * scale and b >= 0.5 * a
        period = math.nan
        tail = e[2 * n // 3:] - np.mean(e[2 * n // 3:])
        zc = np.nonzero(np.diff(np.signbit(tail)))[0]
        if zc.size >= 3:
            period = 2.0 * float(np.mean(np.diff(zc))) / self.cfg.controller.rate_hz
        return bool(grows), period


def _bracket_increasing(fun: Callable[[float], float], target: float, lo: float = KP_MIN,
                        hi: float = KP_MAX) -> tuple[float, float] | None:
    """Geometric search for ``fun(a) < target <= fun(b)`` with ``fun`` increasing."""
    a = lo
    fa = fun(a)
    if fa >= target:
        return None
    b = a
    while b < hi:
        b = min(b * 2.0, hi)
        fb = fun(b)
        if fb >= target:
            return a, b
        a = b
    return None


def _boundary(pred: Callable[[float], bool], lo: float, hi: float, rtol: float = 2e-3,
              last_false: bool = False) -> float:
    """Bisection (geometric) of the boundary where ``pred`` turns from False to True.

    Returns the first gain found True, or with ``last_false`` the last one found False.
    """
    while hi / lo > 1 + rtol:
        mid = math.sqrt(lo * hi)
        if pred(mid):
            hi = mid
        else:
            lo = mid
    return lo if last_false else hi


def _root_gain(ev: Evaluator, quantity: Callable[[float], float], target: float,
               hi: float = KP_MAX) -> float | None:
    """Gain below ``hi`` where an increasing ``quantity(kp)`` reaches ``target`` (Brent)."""
    br = _bracket_increasing(quantity, target, hi=hi)
    if br is None:
        return None
    a, b = br
    return float(optimize.brentq(lambda k: quantity(k) - target, a, b, xtol=1e-6, rtol=1e-5))


def _with_step(ev: Evaluator, kp: float | None, note: str = "") -> GainResult:
    if kp is None:
        return GainResult(None, note=note)
    m, _ = ev.step(kp)
    sr = m.response_speed_m_s if math.isfinite(m.response_speed_m_s) else None
    return GainResult(kp, sr, m.overshoot_pct, note)


def _nan_to_none(v):
    return json_safe(v)


def linear_ultimate_gain(cfg: RigConfig) -> tuple[float, float]:
    """K_u and T_u from the gain margin of the sampled linear loop (ZOH plant + filter)."""
    import control as ct

    from hydromodal.runtime.loop_model import sampled_loop

    loop = sampled_loop(cfg, 1.0, math.inf, 0.0).open_loop
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)
        gm, _, wcg, _ = ct.margin(loop)
    return float(gm), (2 * math.pi / wcg if wcg and math.isfinite(wcg) else math.nan)


def _sr(ev: Evaluator, kp: float) -> float:
    v = ev.step(kp)[0].response_speed_m_s
    return v if math.isfinite(v) else 0.0


def _os(ev: Evaluator, kp: float) -> float:
    v = ev.step(kp)[0].overshoot_pct
    return v if math.isfinite(v) else 0.0


def _ultimate_gain(ev: Evaluator, notes: list[str]) -> tuple[float | None, float | None]:
    """K_u, T_u: the boundary of sustained oscillation of a P step (step 3)."""
    sus_hi = next((k for k in (10.0, 30.0, 100.0, 300.0, KP_MAX) if ev.sustained(k)[0]), None)
    if sus_hi is None:
        notes.append(f"K_u: no sustained oscillation up to Kp {KP_MAX:g}")
        return None, None
    lo = sus_hi / 3.0 if sus_hi > 10 else KP_MIN
    while ev.sustained(lo)[0] and lo > KP_MIN:
        lo /= 3.0
    ku = _boundary(lambda k: ev.sustained(k)[0], lo, sus_hi)
    return ku, _nan_to_none(ev.sustained(ku * 1.002)[1])


@dataclass(frozen=True)
class _Gains:
    k_spc: float | None
    k_sp: float | None
    k_os: float | None  #: found, even above K_spc
    os_note: str  #: not empty when K_OS is above K_spc (then not used)
    k_cd: float | None


def _speed_gains(ev: Evaluator, ku: float | None, spv: float, spc: float,
                 notes: list[str]) -> _Gains:
    """K_spc, K_sp, K_OS and K_CD, searched among stable gains only (below K_u)."""
    k_hi = ku if ku is not None else KP_MAX
    bound = f"K_u = {ku:.4g}" if ku is not None else f"Kp {KP_MAX:g}"
    k_spc = _root_gain(ev, lambda k: _sr(ev, k), spc, k_hi)
    if k_spc is None:
        best = max(_sr(ev, k) for k in np.geomspace(KP_MIN, k_hi * 0.999, 12))
        notes.append(f"K_spc: Sr never reaches sqrt(3) Sp = {spc * 1e3:.1f} mm/s below {bound} "
                     f"(largest Sr found {best * 1e3:.1f} mm/s)")
    k_sp = _root_gain(ev, lambda k: _sr(ev, k), spv, k_hi)
    if k_sp is None:
        notes.append(f"K_sp: Sr never reaches Sp = {spv * 1e3:.1f} mm/s below {bound}")
    k_os = _root_gain(ev, lambda k: _os(ev, k), OVERSHOOT_TARGET_PCT, k_hi)
    os_note = ""
    if k_os is None:
        notes.append("K_OS: no gain gives 10 % overshoot")
    elif k_spc is not None and k_os > k_spc:
        os_note = f"K_OS = {k_os:.4g} is above K_spc"
        notes.append(os_note + " (not used, §2.3.4 step 3)")
    return _Gains(k_spc, k_sp, k_os, os_note, _no_overshoot_gain(ev, k_os, notes))


def _no_overshoot_gain(ev: Evaluator, k_os: float | None, notes: list[str]) -> float | None:
    """K_CD: the largest gain with no overshoot."""
    if _os(ev, KP_MIN) > NO_OVERSHOOT_PCT:
        notes.append("K_CD: overshoot even at the smallest gain")
        return None
    hi = k_os
    if hi is None:
        br = _bracket_increasing(lambda k: _os(ev, k), NO_OVERSHOOT_PCT)
        hi = br[1] if br else None
    if hi is None:
        notes.append("K_CD: no overshoot anywhere in the gain range")
        return None
    return _boundary(lambda k: _os(ev, k) > NO_OVERSHOOT_PCT, KP_MIN, hi, last_false=True)


def _reference_sine(ev: Evaluator, g: _Gains) -> ReferenceSine | None:
    """Sine errors at the thesis's gain of choice (K_OS if below K_spc, else K_spc)."""
    k_os, k_spc = g.k_os, g.k_spc
    k_ref = k_os if (k_os is not None and (k_spc is None or k_os <= k_spc)) else k_spc
    if k_ref is None:
        return None
    he, _ = ev.sine(k_ref)
    return ReferenceSine(k_ref, "k_os" if k_ref == k_os else "k_spc",
                         he.main_harmonic_error_pct, he.static_error_pct)


def _sine_gain(ev: Evaluator, g: _Gains, ku: float | None, notes: list[str]):
    """K_sine: the smallest |error| among gains whose steps are not oscillatory (§2.3.3):
    at or below K_OS (10 % overshoot) and K_spc (critical speed); K_u only if neither
    exists.  Returns ``(k_sine, its error, the bound, the bound's name)``."""
    caps = [k for k in (g.k_spc, g.k_os) if k is not None]
    upper = min(caps) if caps else (ku * 0.9 if ku else None)
    if upper is None:
        notes.append("K_sine: no upper bound (neither K_spc, K_OS nor K_u)")
        return None, None, None, None
    name = ("K_OS" if g.k_os is not None and upper == g.k_os else "K_spc") if caps \
        else "0.9 K_u"
    k_sine, err = _search_k_sine(ev, upper, [k for k in (g.k_os, g.k_spc, g.k_cd)
                                             if k and k <= upper * (1 + 1e-12)])
    if k_sine is None:
        notes.append("K_sine: every gain below the bound is unstable on the sine")
    return k_sine, err, upper, name


def _compensator_need(cfg: RigConfig, sine_err: float | None,
                      notes: list[str]) -> CompensatorNeed | None:
    """What the compensator (eq. 2.23, R_c within [ratio_min, ratio_max]) has to close."""
    if sine_err is None or not math.isfinite(sine_err):
        return None
    rc_needed = 1.0 / (1.0 - sine_err / 100.0) if sine_err < 100.0 else math.inf
    cm = cfg.compensator
    need = CompensatorNeed(sine_err, rc_needed, bool(cm.ratio_min <= rc_needed <= cm.ratio_max))
    if not need.within_authority:
        notes.append(f"K_sine leaves {sine_err:.3g} %: R_c = {rc_needed:.4g} is outside "
                     f"the compensator's [{cm.ratio_min:g}, {cm.ratio_max:g}]")
    return need


def tune_condition(cfg: RigConfig, model: str, frequency_hz: float, amplitude_m: float,
                   compensate: bool = True) -> ConditionResult:
    """Run steps 2-8 for one condition (SI inside; ``.to_json()`` is the thesis-unit row)."""
    t0 = time.perf_counter()
    ev = Evaluator(cfg, model, frequency_hz, amplitude_m)
    notes: list[str] = []
    spv = sp(frequency_hz, amplitude_m)
    spc = SQRT3 * spv
    ku, tu = _ultimate_gain(ev, notes)
    ku_lin, tu_lin = linear_ultimate_gain(cfg)
    g = _speed_gains(ev, ku, spv, spc, notes)
    steps = {"k_spc": _with_step(ev, g.k_spc), "k_sp": _with_step(ev, g.k_sp),
             "k_os": _with_step(ev, g.k_os, g.os_note), "k_cd": _with_step(ev, g.k_cd),
             "k_u": _with_step(ev, ku)}
    reference = _reference_sine(ev, g)
    k_sine, sine_err, upper, upper_name = _sine_gain(ev, g, ku, notes)
    he_sine = ev.sine(k_sine)[0] if k_sine is not None else None
    harmonics = () if he_sine is None else tuple(
        Harmonic(h["order"], h["frequency_hz"], h["amplitude"], h["phase_deg"])
        for h in he_sine.response.significant(0.02))
    comp = None
    if compensate and k_sine is not None:
        comp = compensated_error(cfg, model, frequency_hz, amplitude_m, k_sine, 0.0)
        if comp.status != "ok":
            notes.append(f"compensation at K_sine ended with status {comp.status}")
    need = _compensator_need(cfg, sine_err, notes)
    sensitivity = {name: _sensitivity(ev, k) for name, k in
                   (("k_sine", k_sine), ("k_os", g.k_os), ("k_spc", g.k_spc), ("k_cd", g.k_cd))}
    pd = _pd_results(cfg, ev, k_sine or g.k_spc)
    zn = ZieglerNichols(ku, tu) if ku is not None and tu is not None else None
    return ConditionResult(
        frequency_hz=frequency_hz, amplitude_m=amplitude_m, sp_m_s=spv, spc_m_s=spc,
        k_u=ku, t_u_s=tu, k_u_linear=ku_lin, t_u_linear_s=_nan_to_none(tu_lin),
        k_spc=g.k_spc, k_sp=g.k_sp, k_os_unrestricted=g.k_os,
        k_os_above_k_spc=bool(g.os_note), k_cd=g.k_cd, k_sine=k_sine, k_sine_upper=upper,
        k_sine_upper_gain=upper_name, steps=steps, reference=reference,
        compensator_need=need, sensitivity=sensitivity, main_harmonic_error_pct=sine_err,
        static_error_pct=he_sine.static_error_pct if he_sine else None,
        thd_pct=he_sine.thd_pct if he_sine else None, harmonics=harmonics,
        compensated=comp, pd=pd, ziegler_nichols=zn, evaluations=ev.evaluations,
        wall_s=time.perf_counter() - t0, notes=tuple(notes))


def _search_k_sine(ev: Evaluator, upper: float, must: list[float]) -> tuple[float | None,
                                                                             float | None]:
    """Bracket (log-spaced scan) then refine: root of the error if it changes sign, else
    a bounded Brent minimum of |error| around the best scan point."""
    def err(k: float) -> float:
        he, unstable = ev.sine(k)
        return math.inf if unstable else he.main_harmonic_error_pct

    ks = sorted(set(np.geomspace(max(KP_MIN, upper / 30.0), upper, 9).tolist() + must))
    ks = [k for k in ks if k <= upper * (1 + 1e-12)]
    es = [err(k) for k in ks]
    best = None
    for (k0, e0), (k1, e1) in zip(zip(ks, es, strict=True), zip(ks[1:], es[1:], strict=True),
                                  strict=False):
        if math.isfinite(e0) and math.isfinite(e1) and e0 * e1 <= 0:
            k = optimize.brentq(err, k0, k1, xtol=1e-7, rtol=1e-6) if e0 != e1 else k0
            cand = (abs(err(k)), k)
            best = cand if best is None or cand < best else best
    finite = [(abs(e), k) for k, e in zip(ks, es, strict=True) if math.isfinite(e)]
    if not finite:
        return None, None
    best_scan = min(finite)
    if best is None or best_scan < best:
        i = ks.index(best_scan[1])
        lo, hi = ks[max(i - 1, 0)], ks[min(i + 1, len(ks) - 1)]
        if hi > lo:
            r = optimize.minimize_scalar(lambda k: abs(err(k)), bounds=(lo, hi),
                                         method="bounded", options={"xatol": 1e-4 * hi})
            cand = (abs(err(float(r.x))), float(r.x))
            best_scan = min(best_scan, cand)
        best = best_scan if best is None or best_scan < best else best
    k = best[1]
    return k, err(k)


def _sensitivity(ev: Evaluator, kp: float | None, rel: float = 0.01) -> float | None:
    """Main-harmonic amplitude error change per % of gain [percentage points / %].

    Central difference over ``kp (1 ± rel)`` on the P-only sine of the condition: how
    much a gain error (or a plant drift of the loop gain) moves the amplitude (§2.3.3)."""
    if kp is None:
        return None
    lo, _ = ev.sine(kp * (1 - rel))
    hi, _ = ev.sine(kp * (1 + rel))
    d = hi.main_harmonic_error_pct - lo.main_harmonic_error_pct
    return float(d / (2 * rel * 100.0)) if math.isfinite(d) else None


def _pd_results(cfg: RigConfig, ev: Evaluator, kp: float | None) -> tuple[PdResult, ...]:
    """Steps 8-11: PD at Td from the feasible ranges of Table 2.5."""
    if kp is None:
        return ()
    ps = pole_summary(cfg)
    out = []
    td_sv, td_h1 = ps.td_limit_sv, ps.td_limit_h1
    cases = [("case 1: 1/Td < omega_h1", 2.0 * td_h1)]
    if td_h1 > td_sv * 1.05:
        cases.append(("case 2: omega_h1 < 1/Td < omega_sv", math.sqrt(td_h1 * td_sv)))
    for name, td in cases:
        if td > 10:
            continue
        m, _ = ev.step(kp, td)
        he, unstable = ev.sine(kp, td)
        out.append(PdResult(name, kp, td, _nan_to_none(m.response_speed_m_s),
                            _nan_to_none(m.overshoot_pct),
                            None if unstable else he.main_harmonic_error_pct,
                            None if unstable else he.static_error_pct, not unstable))
    return tuple(out)


def compensated_error(cfg: RigConfig, model: str, frequency_hz: float, amplitude_m: float,
                      kp: float, td: float) -> Compensated:
    """Run the mode on the runtime (fades, compensator, dwell) at the given gains."""
    from hydromodal.rig.factory import make_twin
    from hydromodal.runtime.controller import Controller
    from hydromodal.runtime.plan import Dwell, Plan
    from hydromodal.runtime.sequencer import Sequencer

    c = with_gains(cfg, kp=kp, ti=math.inf, td=td)
    ctl = Controller(c, make_twin(c, model))
    ctl.advance(0.05)
    ctl.start_motion()
    ctl.advance(0.1)
    plan = Plan("tune", "", [Dwell(1, 0, frequency_hz, amplitude_m)])
    r = Sequencer(ctl).run(plan)[0]
    return Compensated(r.status, r.true_main_harmonic_error_pct, r.static_error_pct,
                       r.compensation_ratio)


def _task(args: tuple) -> ConditionResult:
    cfg, model, f, a, comp = args
    return tune_condition(cfg, model, f, a, comp)


def _poles_json(cfg: RigConfig) -> dict:
    ps = pole_summary(cfg)
    two_pi = 2 * math.pi
    return {"omega_h_hz": ps.omega_h / two_pi, "zeta_h": ps.delta_h,
            "omega_h1_hz": ps.omega_h1 / two_pi, "omega_h2_hz": ps.omega_h2 / two_pi,
            "omega_sv_hz": ps.omega_sv1 / two_pi, "td_limit_sv_s": ps.td_limit_sv,
            "td_limit_h1_s": ps.td_limit_h1}


def tune(cfg: RigConfig, model: str, conditions: list[tuple[float, float]],
         compensate: bool = True, workers: int | None = None,
         progress: Callable[[int, int], None] | None = None) -> TuningRun:
    """The whole procedure for one load mass and model; conditions in (Hz, m)."""
    return tune_campaign([(cfg, model)], conditions, compensate, workers, progress)[0]


def tune_campaign(cases: list[tuple[RigConfig, str]], conditions: list[tuple[float, float]],
                  compensate: bool = True, workers: int | None = None,
                  progress: Callable[[int, int], None] | None = None) -> list[TuningRun]:
    """Every (configuration, model) case x condition, on one pool of processes."""
    t0 = time.perf_counter()
    _warm_up(cases[0][0])
    tasks = [(cfg, model, f, a, compensate) for cfg, model in cases for f, a in conditions]
    rows = run_tasks(tasks, workers, progress)
    wall = time.perf_counter() - t0
    out = []
    n = len(conditions)
    for i, (cfg, model) in enumerate(cases):
        out.append(TuningRun(cfg.load.mass_kg, model, _poles_json(cfg),
                             tuple(rows[i * n:(i + 1) * n]), wall))
    return out


def _warm_up(cfg: RigConfig) -> None:
    """Compile (or load) every compiled function once, before worker processes fork."""
    simulate(cfg, Signal("sine", 0.001, 5.0), 0.01, "nonlinear")
    from hydromodal.runtime.controller import Controller

    c = Controller.on_twin(cfg)
    c.advance(0.02)


def run_tasks(tasks: list[tuple], workers: int | None = None,
              progress: Callable[[int, int], None] | None = None) -> list[ConditionResult]:
    """Run condition tasks on ``workers`` processes (default: all cores), in order."""
    workers = workers or os.cpu_count() or 1
    n = len(tasks)
    if workers <= 1 or n <= 1:
        out = []
        for i, t in enumerate(tasks):
            out.append(_task(t))
            if progress:
                progress(i + 1, n)
        return out
    with ProcessPoolExecutor(max_workers=workers) as pool:
        futs = [pool.submit(_task, t) for t in tasks]
        out = []
        for i, fu in enumerate(futs):
            out.append(fu.result())
            if progress:
                progress(i + 1, n)
    return out


def table_2_3_conditions(max_accel: float = 5.0, freqs: np.ndarray | None = None,
                         stroke_m: float = 0.206) -> list[tuple[float, float]]:
    """Default conditions: the envelope of Table 2.3."""
    from hydromodal.analysis.envelope import envelope, parse_range

    fr = parse_range("2:10:0.5") if freqs is None else freqs
    return [(r.frequency_hz, r.amplitude_m) for r in envelope(fr, max_accel, stroke_m)]


def schedule_points(result: TuningRun) -> list[dict]:
    """Gain schedule rows (frequency -> Kp, Ti, Td) from a tuning result: K_sine, P-only."""
    return [{"frequency_hz": c.frequency_hz, "kp": c.k_sine, "ti_s": math.inf, "td_s": 0.0}
            for c in result.conditions if c.k_sine is not None]


__all__ = ["tune", "tune_campaign", "tune_condition", "table_2_3_conditions",
           "schedule_points", "compensated_error"]
