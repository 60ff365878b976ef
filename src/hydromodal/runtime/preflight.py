"""Pre-flight checks from the linear model, before anything moves (issue 11).

* :func:`loop_prediction`: the sampled closed loop of the real controller — ZOH plant
  G12 (eq. 1.41), amplifier K_sa, LVDT K_w, the conditioner's low-pass and the discrete
  PID of ``control/pid.py`` (backward-difference filtered derivative, integral from the
  previous sample) — its stability and the ultimate gain K_u for the gains' shape
  (Ti, Td fixed, Kp scaled).
* :func:`gain_problem`: gains beyond K_u are refused (the loop would oscillate and trip).
* :func:`mode_prediction` / :func:`plan_problems`: per plan row, the closed-loop amplitude
  ratio |T(jw)| and the command it needs; a row is refused when the amplitude
  compensator's authority ``[ratio_min, ratio_max]`` cannot make up the shortfall or the
  command would saturate the servovalve.

The model is linear (no flow saturation, no load-pressure effect on the flow): it finds
gains and rows that certainly fail; it cannot promise the rest will pass.

The acceleration a row is judged by is the one the supervision acts on
(:func:`supervised_acceleration`: the 25 Hz low-passed second difference of the raw LVDT
position, ``control/safety.py``), not the twin's true piston acceleration: on a noisy LVDT
the loop jitters the piston at high frequency (the true peak of Table 2.3's 9.5 Hz row
reached 9.5 m/s^2 at 5 mV) while the supervised estimate, which alone can trip, stays
near the sine's own 5.0 m/s^2 (issue 24, item 13).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from hydromodal.config import RigConfig
from hydromodal.config.gains import LOAD_MASS_GAINS, gains_for_load_mass

#: the compensator must not need more than this share of its range (margin for the
#: nonlinear plant the linear model leaves out)
AUTHORITY_USE = 0.8


@dataclass(frozen=True)
class LoopPrediction:
    """Stability and ultimate gain of the sampled loop for given gains."""

    stable: bool
    ku: float  #: Kp at which the loop (same Ti, Td) loses stability
    max_pole: float  #: largest closed-loop pole magnitude


def _char(cfg, kp, ti, td):
    from hydromodal.runtime.loop_model import sampled_loop

    return sampled_loop(cfg, kp, ti, td).characteristic()


def _max_pole(cfg, kp, ti, td) -> float:
    return float(np.max(np.abs(np.roots(_char(cfg, kp, ti, td)))))


def loop_prediction(cfg: RigConfig, kp: float, ti: float, td: float) -> LoopPrediction:
    """Closed-loop stability and the ultimate gain (bisection on Kp, Ti/Td fixed)."""
    tol = 1.0 - 1e-9
    mp = _max_pole(cfg, kp, ti, td)
    stable = mp < tol
    lo, hi = (kp, 2 * kp) if stable else (0.0, kp)
    if stable:
        while _max_pole(cfg, hi, ti, td) < tol and hi < 1e5:
            lo, hi = hi, 2 * hi
    for _ in range(40):
        mid = 0.5 * (lo + hi)
        if mid <= 0:
            break
        if _max_pole(cfg, mid, ti, td) < tol:
            lo = mid
        else:
            hi = mid
    return LoopPrediction(stable, 0.5 * (lo + hi), mp)


def gain_problem(cfg: RigConfig, kp: float, ti: float, td: float) -> str | None:
    """Refusal message for gains the linear model predicts unstable, else ``None``."""
    p = loop_prediction(cfg, kp, ti, td)
    if p.stable:
        return None
    return (f"Kp {kp:g} (Ti {ti:g} s, Td {td:g} s) is beyond the ultimate gain "
            f"K_u = {p.ku:.3g} the linear model predicts for this rig (load "
            f"{cfg.load.mass_kg:g} kg): the loop would oscillate and trip; use Kp below "
            f"{p.ku:.3g} (Kp {0.5 * p.ku:.3g} leaves a gain margin of 2)")


@dataclass(frozen=True)
class ModePrediction:
    """The digital twin's prediction for one sine (no compensation, safety off)."""

    ratio: float  #: achieved / commanded amplitude without compensation
    needed_rc: float  #: R_c the compensator must reach, 1 / ratio
    current_a: float  #: peak valve current with R_c applied [A]
    acceleration_m_s2: float  #: peak of the supervised acceleration estimate [m/s^2]
    stable: bool


def supervised_acceleration(cfg: RigConfig, raw_m: np.ndarray) -> np.ndarray:
    """The safety's acceleration estimate of a raw LVDT position series [m/s^2]: the
    4th-order Butterworth at ``safety.acceleration_filter_hz`` (started at rest on the
    first reading), then the second difference over ``safety.acceleration_lag_s``, as
    ``control/safety.py::_acceleration`` computes it tick by tick."""
    from scipy.signal import sosfilt, sosfilt_zi

    from hydromodal.control.params import acceleration_filter

    rate = cfg.controller.rate_hz
    x = np.asarray(raw_m, dtype=float)
    sec = acceleration_filter(cfg.safety.acceleration_filter_hz, rate)
    if x.size and sec[0, 0] != 0.0:
        sos = np.column_stack([sec[:, :3], np.ones(len(sec)), sec[:, 3:]])
        x = sosfilt(sos, x, zi=sosfilt_zi(sos) * x[0])[0]
    m = max(1, round(cfg.safety.acceleration_lag_s * rate))
    if x.size <= 2 * m:
        return np.zeros(0)
    h = m / rate
    return (x[2 * m:] - 2.0 * x[m:-m] + x[:-2 * m]) / (h * h)


def mode_prediction(cfg: RigConfig, f: float, a_m: float, kp: float, ti: float,
                    td: float, model: str = "nonlinear") -> ModePrediction:
    """Simulate the sine on the twin (a few seconds, ~ms of wall time) and measure it."""
    from hydromodal.analysis.harmonics import harmonics
    from hydromodal.control.params import Signal
    from hydromodal.plant.linear import loop_gain
    from hydromodal.rig.simulate import simulate, with_gains

    c = with_gains(cfg, kp=kp, ti=ti, td=td)
    settle = min(max(1.0, 12.0 / loop_gain(c, kp)), 4.0)
    dur = 2 * max(settle, 6.0 / f)
    res = simulate(c, Signal("sine", a_m, f), dur, model)
    half = slice(res.time.size // 2, None)
    x = res.position[half]
    if not np.all(np.isfinite(x)) or np.max(np.abs(res.position)) >= 0.999 * cfg.stroke_max_m:
        return ModePrediction(0.0, math.inf, math.inf, math.inf, False)
    h = harmonics(x, cfg.controller.rate_hz, f)
    ratio = h.fundamental / a_m
    rc = 1.0 / ratio if ratio > 0 else math.inf
    cur = float(np.max(np.abs(res.valve_current[half]))) * rc
    est = supervised_acceleration(cfg, res.feedback_raw)
    acc = float(np.max(np.abs(est[res.time.size // 2:]))) * rc if est.size else math.inf
    return ModePrediction(ratio, rc, cur, acc, True)


def _mass_gains_text(mass_kg: float) -> str:
    kp, ti, td = gains_for_load_mass(mass_kg)
    return f"Kp {kp:g}, Td {td * 1e3:g} ms" + ("" if math.isinf(ti) else f", Ti {ti:g} s")


def plan_problems(cfg: RigConfig, plan, gains_for=None, compensate: bool = True,
                  model: str = "nonlinear") -> list[str]:
    """Rows predicted not to be reached, each with the shortfall and the remedy; empty
    when every row is predicted reachable.

    Gains are checked on the linear model (:func:`gain_problem`); each row is then run
    on the digital twin (``model``) without compensation: the amplitude it reaches says
    whether the compensator's authority can make up the rest.  ``gains_for(f) ->
    (kp, ti, td)`` is a gain schedule; the configuration's gains if ``None``.
    """
    c = cfg.controller
    cm = cfg.compensator
    out: list[str] = []
    checked: dict[tuple, str | None] = {}
    if c.gain_set == "load-mass":  # the table's gains are what failed
        remedy = (f"the load-mass gains ({_mass_gains_text(cfg.load.mass_kg)} at "
                  f"{cfg.load.mass_kg:g} kg; config/gains.py ends at {LOAD_MASS_GAINS[-1][0]:g}"
                  " kg) do not reach it: tune for this load (`hydromodal tune --load-mass "
                  f"{cfg.load.mass_kg:g}`, then --schedule), or --kp/--td")
    else:
        remedy = ("pick gains for this load: let the load mass choose them (a configuration "
                  "without kp/ti_s/td_s, or controller.gain_set = \"load-mass\"; "
                  f"{cfg.load.mass_kg:g} kg gives {_mass_gains_text(cfg.load.mass_kg)}), a "
                  "gain schedule from `hydromodal tune` (--schedule), or --kp/--td")
    lo = 1 - AUTHORITY_USE * (1 - cm.ratio_min)
    hi = 1 + AUTHORITY_USE * (cm.ratio_max - 1)
    isat = cfg.servovalve.saturation_current_a
    trip_acc = cfg.safety.acceleration_trip_factor * cfg.limits.max_acceleration_m_s2
    for m in plan.dwells:
        kp, ti, td = gains_for(m.frequency_hz) if gains_for else (c.kp, c.ti_s, c.td_s)
        key = (kp, ti, td)
        if key not in checked:
            checked[key] = gain_problem(cfg, kp, ti, td)
        where = (f"mode {m.index} (line {m.line}, {m.frequency_hz:g} Hz, "
                 f"{m.amplitude_m * 1e3:g} mm)")
        if checked[key]:
            out.append(f"{where}: {checked[key]}; {remedy}")
            continue
        p = mode_prediction(cfg, m.frequency_hz, m.amplitude_m, kp, ti, td, model)
        if not p.stable:
            out.append(f"{where}: the loop runs away on the twin with Kp {kp:g}, Td {td:g} s; "
                       f"{remedy}")
            continue
        short = (1 - p.ratio) * 100
        if compensate and not (lo <= p.needed_rc <= hi):
            out.append(f"{where}: the twin reaches {p.ratio * m.amplitude_m * 1e3:.3f} mm "
                       f"before compensation ({short:+.1f} % short); the compensator would "
                       f"need R_c {p.needed_rc:.3f}, beyond its usable range "
                       f"[{lo:.3f}, {hi:.3f}] (80 % of compensator.ratio_min/max); {remedy}")
        elif p.current_a >= 0.98 * isat:
            out.append(f"{where}: the valve current would reach {p.current_a * 1e3:.1f} mA, "
                       f"its saturation ({isat * 1e3:g} mA); lower the amplitude or the gains")
        elif p.acceleration_m_s2 > trip_acc:
            out.append(f"{where}: the piston acceleration would reach "
                       f"{p.acceleration_m_s2:.2f} m/s^2, beyond the trip level "
                       f"{trip_acc:.2f} m/s^2; {remedy}")
    return out
