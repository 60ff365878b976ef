"""Calibration of the twin from recordings: the uncertain plant parameters fitted so that
the twin, driven by the recorded reference, reproduces the recorded response.

Every record (a ``free step`` or ``free sine`` run, from the rig or from the twin) is
reduced to the generator signal that produced it: the reference is at rest up to the start
of motion, then a step (constant) or a sine (faded in by the generator).  The twin
(:func:`hydromodal.rig.simulate.simulate`, non-linear model eq. 1.52-1.56) runs the same
signal with the recording's own controller, conditioner and load, and the residual is the
difference of the raw LVDT position (the filtered feedback if the raw channel is absent),
normalised by the record's amplitude.

The fit is :func:`scipy.optimize.least_squares` (trust region) on the logarithm of every
parameter (a parameter that may be zero, piston stiffness or damping, starts at 1 % of its
typical size).  Confidence intervals come from the Jacobian at the optimum:
``cov = s² (JᵀJ)⁻¹`` with ``s²`` the residual variance (95 %: 1.96 σ).  A parameter is
*not identified* when the records barely move the response (its scaled Jacobian column is
below 1e-6 of the largest singular value) or when it is almost perfectly correlated with
another one (|ρ| > 0.999, e.g. internal and external leakage, which enter the double-rod
model only through C°_1 = C_il + C_el / 2, eq. 1.13); such parameters are reported and
kept at their start value.
"""

from __future__ import annotations

import dataclasses
import json
import math
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from scipy import optimize

from hydromodal.config import RigConfig
from hydromodal.config.rig import config_from_dict
from hydromodal.control.params import Signal
from hydromodal.errors import ConfigError, InputError


@dataclass(frozen=True)
class Parameter:
    """A fittable configuration field: dotted name, and how it is parametrised."""

    name: str  #: ``section.field`` of :class:`RigConfig`
    log: bool  #: strictly positive in the configuration (False: may be 0)
    scale: float = 1.0  #: typical size of a parameter that may be 0 (its fit starts at 1 %)
    what: str = ""
    signed: bool = False  #: either sign: fitted as start + scale x (not in log)


#: The uncertain parameters (issue 13): loop gain, leakages, piston stiffness and damping
#: (§4.1), servovalve natural frequency and damping (eq. 1.17).
PARAMETERS: dict[str, Parameter] = {p.name: p for p in (
    Parameter("servovalve.flow_gain_scale", True, what="loop gain / A-I (K_SV scale)"),
    Parameter("hydraulics.internal_leakage_m5_n_s", True, what="C_il, eq. 1.13"),
    Parameter("hydraulics.external_leakage_m5_n_s", True, what="C_el, eq. 1.13"),
    Parameter("actuator.piston_stiffness_n_m", False, 1.0e5, "piston stiffness (§4.1)"),
    Parameter("actuator.piston_damping_n_s_m", False, 1.0e3, "piston damping (§4.1)"),
    Parameter("servovalve.natural_frequency_hz", True, what="omega_sv, eq. 1.17"),
    Parameter("servovalve.damping_ratio", True, what="delta_sv, eq. 1.17"),
    Parameter("servovalve.null_bias_a", False, 1.0e-4, "servovalve null bias (Table 4.1 Test)",
              signed=True),
)}

DEFAULT_FIT = tuple(PARAMETERS)
INTERNAL, EXTERNAL = "hydraulics.internal_leakage_m5_n_s", "hydraulics.external_leakage_m5_n_s"
#: sections the experiment fixes (taken from the recording, not from the start)
EXPERIMENT_SECTIONS = ("controller", "transducer", "amplifier", "daq", "generator", "load",
                       "limits", "safety")
REST_TOL_M = 1e-7
SHIFT_SEARCH = 20  #: ticks searched to align the replayed reference


class ReplayTrip(InputError):
    """The twin tripped while closing the loop, before the record's reference could be
    replayed (a candidate of the fit, or the start configuration, that the recording's
    controller cannot hold at rest)."""

    def __init__(self, path: str, trip: str, cfg: RigConfig) -> None:
        c = cfg.controller
        super().__init__(
            f"{path}: the twin of the starting configuration trips ('{trip}') while "
            f"closing the loop with the recording's controller (Kp {c.kp:g}, Ti {c.ti_s:g} "
            f"s, Td {c.td_s:g} s), before the record could be replayed: start the fit from "
            "a configuration closer to the rig that made the record (--config, e.g. its "
            "loop gain servovalve.flow_gain_scale), or fit fewer parameters (--fit)")
        self.trip = trip


@dataclass
class TimeRecord:
    """One recording in time: the reference the twin replays and the response to match
    (beside :class:`FrfRecord`; named apart from ``hydromodal.typed.Record``, the typed
    records of the controller and the twin)."""

    path: str
    config: RigConfig  #: the recording's configuration (experiment sections used)
    reference: np.ndarray  #: recorded reference from one sample before motion [m]
    feedback: np.ndarray  #: recorded raw LVDT position (else the filtered feedback) [m]
    offset_m: float  #: reference at rest before the motion [m]
    amplitude_m: float  #: largest excursion of the reference from the offset [m]
    raw: bool = True  #: ``feedback`` is the raw LVDT channel


def get_value(cfg: RigConfig, name: str) -> float:
    """Value of a dotted configuration field."""
    sec, key = name.split(".", 1)
    return float(getattr(getattr(cfg, sec), key))


def with_values(cfg: RigConfig, values: dict[str, float]) -> RigConfig:
    """Copy of ``cfg`` with the dotted fields replaced (validated)."""
    secs: dict[str, dict[str, float]] = {}
    for name, v in values.items():
        sec, key = name.split(".", 1)
        secs.setdefault(sec, {})[key] = v
    new = dataclasses.replace(cfg, **{s: dataclasses.replace(getattr(cfg, s), **kv)
                                      for s, kv in secs.items()})
    new.validate("calibration")
    return new


def check_fit_names(names: list[str]) -> list[str]:
    """The ``--fit`` names, checked against :data:`PARAMETERS` (one-line error)."""
    for n in names:
        if n not in PARAMETERS:
            raise InputError(f"--fit {n!r} is not a fittable parameter (known: "
                             f"{', '.join(PARAMETERS)})")
    return list(dict.fromkeys(names))


def _as_run(data: dict, source: str) -> RigConfig:
    """The configuration a run was made with: its gains as recorded (``fixed``), whatever
    the load-mass table of this version says."""
    data.setdefault("controller", {})["gain_set"] = "fixed"
    return config_from_dict(data, source)


def load_record(path: str | Path) -> TimeRecord:
    """Read a recording: its configuration, reference and feedback from the start of motion.

    Any problem (not a recording, no configuration, a reference that never moves,
    non-finite samples) is a one-line :class:`InputError` naming the file.
    """
    import tomllib

    from hydromodal.runtime.run_reader import read_run

    p = Path(path)
    head = read_run(p, samples=slice(0, 0))
    has_raw = "feedback_raw" in head.storage
    chans = ["time", "reference", "feedback_raw" if has_raw else "feedback"]
    has_mode = "mode" in head.storage
    extra = ["mode"] + (["manifold"] if "manifold" in head.storage else [])
    run = read_run(p, channels=chans + (extra if has_mode else []))
    attrs, data = run.attrs, run.data
    try:
        rec_cfg = _as_run(tomllib.loads(str(attrs["config"])), f"{p} (config)")
    except (KeyError, ValueError) as exc:
        raise InputError(f"{p}: recording has no readable configuration ({exc})") from None
    except ConfigError as exc:
        raise InputError(str(exc)) from None
    ref, fb = data.get("reference"), data.get("feedback_raw" if has_raw else "feedback")
    if ref is None or fb is None or ref.size < 100:
        raise InputError(f"{p}: recording needs reference and feedback channels with "
                         ">= 100 samples")
    if not (np.all(np.isfinite(ref)) and np.all(np.isfinite(fb))):
        raise InputError(f"{p}: recording holds non-finite samples")
    # the closed loop: a CONTROL segment with the manifold open (before it, in CONFIGURE,
    # the reference tracks the measured position; after it the piston stops following);
    # of several, the one whose reference moves most
    lo, hi = 0, ref.size
    if has_mode:
        from hydromodal.control.tick import CONTROL

        loop = data["mode"] == CONTROL
        if "manifold" in data:
            loop &= data["manifold"] > 0.5
        edges = np.flatnonzero(np.diff(np.concatenate([[0], loop.astype(np.int8), [0]])))
        segments = list(zip(edges[::2], edges[1::2], strict=True))
        if not segments:
            raise InputError(f"{p}: the loop was never closed (no CONTROL samples with the "
                             "manifold open): nothing to calibrate on")
        lo, hi = max(segments, key=lambda ab: float(np.ptp(ref[ab[0]:ab[1]])))
        lo, hi = int(lo), int(hi)
    moving = np.nonzero(np.abs(ref[lo:hi] - ref[lo]) > REST_TOL_M)[0]
    if moving.size == 0:
        raise InputError(f"{p}: the reference never moves: nothing to calibrate on")
    start, end = lo + max(int(moving[0]) - 1, 0), hi
    if end - start < 100:
        raise InputError(f"{p}: fewer than 100 samples of closed-loop motion")
    r0 = float(ref[start])
    amp = float(np.max(np.abs(ref[start:end] - r0)))
    return TimeRecord(str(p), rec_cfg, ref[start:end].copy(), fb[start:end].copy(), r0, amp,
                  has_raw)


@dataclass
class FrfRecord:
    """A controlled-system FRF (position / reference) that ``hydromodal frf --out`` wrote:
    the twin is fitted to it by running the same sine tests."""

    path: str
    config: RigConfig  #: the measurement's configuration (experiment sections used)
    frequency_hz: np.ndarray
    h: np.ndarray  #: complex FRF, one point per frequency
    amplitude_m: float  #: the commanded amplitude (capped per frequency as ``frf`` does)

    @property
    def size(self) -> int:
        """Residuals it contributes: real and imaginary part per point."""
        return 2 * self.h.size


def load_frf_record(path: str | Path) -> FrfRecord:
    """Read an FRF file of ``hydromodal frf --out``; a one-line :class:`InputError` names
    the file and what is wrong."""
    import json
    import tomllib

    p = Path(path)
    try:
        data = json.loads(p.read_text(encoding="utf-8"))
        rows = data["controlled"]
        f = np.array([float(r["frequency_hz"]) for r in rows])
        mag = np.array([float(r["magnitude_db"]) for r in rows])
        ph = np.array([float(r["phase_deg"]) for r in rows])
        amp = float(data["amplitude_mm"]) * 1e-3
        cfg = _as_run(tomllib.loads(str(data["config"])), f"{p} (config)")
    except ConfigError as exc:
        raise InputError(str(exc)) from None
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise InputError(f"{p}: not an FRF file of `hydromodal frf --out` ({exc!s})") from None
    if f.size == 0 or not (np.all(np.isfinite(f)) and np.all(np.isfinite(mag))
                           and np.all(np.isfinite(ph)) and np.all(f > 0)):
        raise InputError(f"{p}: FRF file needs finite points at positive frequencies")
    if not 0 < amp <= 0.1:
        raise InputError(f"{p}: amplitude_mm = {amp * 1e3:g} outside (0, 100] mm")
    if np.max(f) > cfg.limits.max_frequency_hz:
        raise InputError(f"{p}: {np.max(f):g} Hz above its limits.max_frequency_hz "
                         f"{cfg.limits.max_frequency_hz:g}")
    if np.min(mag) < -60.0:
        raise InputError(f"{p}: |H| = {np.min(mag):.1f} dB below -60 dB: not a controlled-"
                         "system FRF (position / reference)")
    h = 10 ** (mag / 20) * np.exp(1j * np.radians(ph))
    return FrfRecord(str(p), cfg, f, h, amp)


def load_any(path: str | Path) -> TimeRecord | FrfRecord:
    """A recording (``*.h5``) or an FRF file (``*.json``)."""
    return load_frf_record(path) if str(path).lower().endswith(".json") else load_record(path)


def frf_residuals(cfg: RigConfig, rec: FrfRecord, model: str = "nonlinear") -> np.ndarray:
    """Twin minus record, per unit of the record's |H|, real and imaginary parts: the same
    sine tests (1 s settle, one record of whole cycles) on the twin of ``cfg``."""
    from hydromodal.tuning.characterise import measure

    c = experiment_config(cfg, rec)
    out = []
    for f, h in zip(rec.frequency_hz, rec.h, strict=True):
        n = max(2, math.ceil(f))
        res = measure(c, [float(f)], rec.amplitude_m, records=1, record_s=n / f, settle_s=1.0,
                      model=model)
        d = (res["controlled"][0].h - h) / abs(h)
        out.append((d.real, d.imag) if np.isfinite(d) else (10.0, 10.0))
    return np.array(out).T.ravel()


def _size(rec: TimeRecord | FrfRecord) -> int:
    return rec.size if isinstance(rec, FrfRecord) else rec.feedback.size


def experiment_config(start: RigConfig, rec: TimeRecord | FrfRecord) -> RigConfig:
    """The start's plant with the recording's experiment (controller, conditioner, load)."""
    new = dataclasses.replace(start, **{s: getattr(rec.config, s) for s in
                                        EXPERIMENT_SECTIONS})
    new.validate("calibration")
    return new


def replay(cfg: RigConfig, rec: TimeRecord, model: str = "nonlinear") -> tuple[np.ndarray,
                                                                            np.ndarray]:
    """Run the recorded reference through the twin; returns (reference, feedback) [m].

    The reference is played as the generator's periodic ``wave`` (one period = a rest
    of ``fade_cycles`` seconds, during which the generator's fade-in acts on zeros, then
    the record) on the runtime controller, after the loop has closed at the offset.
    """
    from hydromodal.rig.factory import make_twin
    from hydromodal.runtime.controller import Controller

    rate = cfg.controller.rate_hz
    pad = int(math.ceil((cfg.generator.fade_cycles + 0.05) * rate))
    dev = rec.reference - rec.offset_m
    w = np.concatenate([np.zeros(pad), dev / rec.amplitude_m])
    n = w.size
    ctl = Controller(cfg, rig=make_twin(cfg, model=model))
    ctl.close_loop(rec.offset_m)
    if ctl.tripped:  # the loop cannot even hold still: no replay (the fit's penalty)
        raise ReplayTrip(rec.path, ctl.tripped, cfg)
    ctl.set_signal(Signal("wave", rec.amplitude_m, rate / n, offset_m=rec.offset_m,
                          waveform=w))
    ctl.start_signal()
    ctl.start_capture()
    ctl.advance((n + 2 * SHIFT_SEARCH) / rate)
    data = ctl.stop_capture()
    ref, fb = data["reference"], data["feedback_raw" if rec.raw else "feedback"]
    # the wave starts within a few ticks of start_signal: align on the played reference
    m = dev.size
    best, k_best = math.inf, pad
    for k in range(max(pad - SHIFT_SEARCH, 0), pad + SHIFT_SEARCH + 1):
        if k + m > ref.size:
            break
        e = float(np.max(np.abs(ref[k:k + m] - rec.reference)))
        if e < best:
            best, k_best = e, k
    return ref[k_best:k_best + m], fb[k_best:k_best + m]


def residuals_for(cfg: RigConfig, rec: TimeRecord | FrfRecord,
                  model: str = "nonlinear") -> np.ndarray:
    """Twin minus record, raw LVDT position (white noise on a rig, so the intervals hold),
    per unit of the record's amplitude; for an FRF file :func:`frf_residuals`."""
    if isinstance(rec, FrfRecord):
        return frf_residuals(cfg, rec, model)
    _, fb = replay(experiment_config(cfg, rec), rec, model)
    n = min(fb.size, rec.feedback.size)
    r = (fb[:n] - rec.feedback[:n]) / rec.amplitude_m
    r = np.where(np.isfinite(r), r, 10.0)
    if n < rec.feedback.size:
        r = np.concatenate([r, np.full(rec.feedback.size - n, 10.0)])
    return r


@dataclass
class CalibrationResult:
    """Fitted values, their 95 % intervals and what the records could not identify."""

    parameters: dict[str, dict]
    residual_pct: float
    start_residual_pct: float
    not_identified: list[str]
    config: RigConfig
    records: list[str]
    notes: list[str] = field(default_factory=list)

    def to_json(self) -> dict:
        """JSON-ready summary (dotted config names, SI units)."""
        return {"parameters": self.parameters, "residual_pct": self.residual_pct,
                "start_residual_pct": self.start_residual_pct,
                "not_identified": self.not_identified, "records": self.records,
                "notes": self.notes}


@dataclass(frozen=True)
class _Unknowns:
    """The fitted parameters as the optimiser sees them: ``x_i = log(value / base)`` (or
    ``(value - start) / scale`` for a signed one); a double-rod cylinder's two leakages
    tied into one factor (eq. 1.13)."""

    specs: list
    v0: np.ndarray  #: start values
    base: np.ndarray
    tied_leak: bool
    v_ext0: float

    @classmethod
    def of(cls, start: RigConfig, names: list[str]) -> _Unknowns:
        tied = INTERNAL in names and EXTERNAL in names and start.actuator.double_rod
        fitted = [n for n in names if not (tied and n == EXTERNAL)]
        specs = [PARAMETERS[n] for n in fitted]
        v0 = np.array([get_value(start, n) for n in fitted])
        # every parameter is fitted as log(value / base): the base of one that may be zero
        # (piston stiffness, damping) is a small value of its scale (1 % of it)
        base = np.array([v if sp.log or v > 0 else 0.01 * sp.scale
                         for sp, v in zip(specs, v0, strict=True)])
        for sp, v in zip(specs, v0, strict=True):
            if sp.log and not v > 0:
                raise InputError(f"--config: {sp.name} = {v!r} must be > 0 to be fitted")
        return cls(specs, v0, base, tied, get_value(start, EXTERNAL))

    def values(self, x: np.ndarray) -> dict[str, float]:
        out = {}
        for sp, xi, v, v_start in zip(self.specs, x, self.base, self.v0, strict=True):
            if sp.signed:
                out[sp.name] = float(v_start + sp.scale * xi)
                continue
            out[sp.name] = float(v * math.exp(min(max(xi, -30.0), 30.0)))
            if self.tied_leak and sp.name == INTERNAL:
                out[EXTERNAL] = float(self.v_ext0 * math.exp(xi))
        return out


def _forward_jacobian(fun: Callable[[np.ndarray], np.ndarray], x: np.ndarray) -> np.ndarray:
    """Forward differences, 1 % of a log parameter or 0.01 scale units."""
    f0 = fun(x)
    cols = []
    for i in range(x.size):
        h = 1e-2
        xx = x.copy()
        xx[i] += h
        cols.append((fun(xx) - f0) / h)
    return np.column_stack(cols)


def _covariance(jac: np.ndarray, res: np.ndarray):
    """Standard deviations, correlations and singular values of the fit (SVD of J)."""
    m, n = jac.shape
    s2 = float(res @ res) / max(m - n, 1)
    _, sv, vt = np.linalg.svd(jac, full_matrices=False)
    tol = sv[0] * 1e-6 if sv.size and sv[0] > 0 else 0.0
    inv_sv2 = np.zeros_like(sv)
    inv_sv2[sv > tol] = 1.0 / sv[sv > tol] ** 2
    cov = (vt.T * inv_sv2) @ vt * s2
    sd = np.sqrt(np.maximum(np.diag(cov), 0.0))
    with np.errstate(invalid="ignore", divide="ignore"):
        corr = cov / np.outer(sd, sd)
    return sd, corr, sv


def _not_identified(specs: list, jac: np.ndarray, sd: np.ndarray, corr: np.ndarray,
                    sv: np.ndarray) -> list[str]:
    """Parameters the records do not determine: no effect, tied to another, or more than
    a factor e uncertain at 1 sigma."""
    colnorm = np.linalg.norm(jac, axis=0)
    n = jac.shape[1]
    out = []
    for i, sp in enumerate(specs):
        weak = colnorm[i] <= 1e-6 * max(float(sv[0]) if sv.size else 0.0, 1e-300)
        tied = [specs[j].name for j in range(n) if j != i and np.isfinite(corr[i, j])
                and abs(corr[i, j]) > 0.999]
        if weak or tied or sd[i] > 1.0:
            out.append(sp.name)
    return out


def _refit(fun, jacobian, x_final: np.ndarray, x: np.ndarray, keep: list[int],
           m: int, max_nfev: int):
    """The identified parameters fitted again with the others at their start values;
    returns their standard deviations (0 for the others) and the residuals."""
    def fun_sub(xs: np.ndarray) -> np.ndarray:
        xx = x_final.copy()
        xx[keep] = xs
        return fun(xx)

    def jac_sub(xs: np.ndarray) -> np.ndarray:
        xx = x_final.copy()
        xx[keep] = xs
        return jacobian(xx)[:, keep]

    sol2 = optimize.least_squares(fun_sub, x[keep], jac=jac_sub, max_nfev=max_nfev,
                                  xtol=1e-10, ftol=1e-12, gtol=1e-12)
    x_final[keep] = sol2.x
    j2, res = sol2.jac, sol2.fun
    s2 = float(res @ res) / max(m - len(keep), 1)
    cov2 = np.linalg.pinv(j2.T @ j2) * s2
    sd = np.zeros(x.size)
    sd[keep] = np.sqrt(np.maximum(np.diag(cov2), 0.0))
    return sd, res


def _parameter_table(u: _Unknowns, values: dict[str, float], sd: np.ndarray,
                     not_id: list[str], notes: list[str]) -> dict[str, dict]:
    """Each parameter's value, start, 95 % interval (``None`` if not identified)."""
    params = {}
    for i, sp in enumerate(u.specs):
        v = values[sp.name]
        ident = sp.name not in not_id
        e = math.exp(min(1.96 * float(sd[i]), 700.0))
        lo95, hi95 = v / e, v * e
        if sp.signed:
            lo95, hi95 = v - 1.96 * sp.scale * float(sd[i]), v + 1.96 * sp.scale * float(sd[i])
        elif not sp.log and ident and 1.96 * sd[i] >= 1.0:
            # the linearised interval v (1 +- 1.96 sd) reaches 0: the records allow none
            lo95 = 0.0
            notes.append(f"{sp.name}: consistent with 0 (95 % interval [0, {hi95:.3g}])")
        params[sp.name] = {"value": v, "start": float(u.v0[i]),
                           "ci95": [lo95, hi95] if ident else None,
                           "identified": ident, "what": sp.what}
        if u.tied_leak and sp.name == INTERNAL:
            ve = values[EXTERNAL]
            params[EXTERNAL] = {"value": ve, "start": u.v_ext0,
                                "ci95": [ve / e, ve * e] if ident else None,
                                "identified": ident,
                                "what": PARAMETERS[EXTERNAL].what + " (same factor as C_il)"}
    return params


def calibrate(records: list[TimeRecord], start: RigConfig, fit: list[str] | None = None,
              model: str = "nonlinear", max_nfev: int = 30) -> CalibrationResult:
    """Fit the ``fit`` parameters of ``start`` to the records (least squares).

    Parameters
    ----------
    records
        From :func:`load_record`.
    start
        Starting configuration (its plant parameters are the initial guess).
    fit
        Dotted names from :data:`PARAMETERS` (default: all of them).
    """
    names = check_fit_names(list(fit) if fit else list(DEFAULT_FIT))
    notes = []
    # a double-rod cylinder sees its leakages only through C°_1 = C_il + C_el / 2 (eq.
    # 1.13): asked for both, they are fitted as one common factor
    u = _Unknowns.of(start, names)
    if u.tied_leak:
        notes.append("double-rod cylinder: the leakages enter only as C°_1 = C_il + C_el/2 "
                     "(eq. 1.13); both were fitted as one common factor")

    def fun(x: np.ndarray) -> np.ndarray:
        try:
            cfg = with_values(start, u.values(x))
            return np.concatenate([residuals_for(cfg, r, model) for r in records])
        except (ConfigError, ReplayTrip):
            # a candidate outside the configuration's ranges, or one whose twin trips
            # before the replay (the recording's gains unstable on it): the penalty
            # residual, as for a replay that trips part-way
            return np.full(sum(_size(r) for r in records), 10.0)

    def jacobian(x: np.ndarray, *_: object) -> np.ndarray:
        return _forward_jacobian(fun, x)

    x0 = np.zeros(len(u.specs))
    # the start itself must replay every record (a penalty there would be no fit at all)
    r0 = np.concatenate([residuals_for(with_values(start, u.values(x0)), r, model)
                         for r in records])
    sol = optimize.least_squares(fun, x0, jac=jacobian,
                                 max_nfev=max_nfev, xtol=1e-10, ftol=1e-12, gtol=1e-12)
    x, jac, res = sol.x, sol.jac, sol.fun
    sd, corr, sv = _covariance(jac, res)
    not_id = _not_identified(u.specs, jac, sd, corr, sv)
    # the unidentified parameters stay at their start values
    x_final = x.copy()
    for i, sp in enumerate(u.specs):
        if sp.name in not_id:
            x_final[i] = x0[i]
    if not_id and len(not_id) < x.size:
        keep = [i for i, sp in enumerate(u.specs) if sp.name not in not_id]
        sd, res = _refit(fun, jacobian, x_final, x, keep, jac.shape[0], max_nfev)
    values = u.values(x_final)
    params = _parameter_table(u, values, sd, not_id, notes)
    if u.tied_leak and INTERNAL in not_id:
        not_id.append(EXTERNAL)
    rms = float(np.sqrt(np.mean(res ** 2))) * 100.0
    rms0 = float(np.sqrt(np.mean(r0 ** 2))) * 100.0
    return CalibrationResult(params, rms, rms0, not_id, with_values(start, values),
                             [r.path for r in records], notes)


def calibrated_toml(result: CalibrationResult, start: RigConfig) -> str:
    """Rig TOML (``--config`` reads it): the start configuration with the fitted values."""
    head = ("# hydromodal rig configuration calibrated from "
            + ", ".join(Path(r).name for r in result.records)
            + f"\n# residual {result.residual_pct:.4g} % of the amplitude (rms)\n")
    cfg = with_values(start, {k: v["value"] for k, v in result.parameters.items()})
    return head + cfg.to_toml()


def report_text(result: CalibrationResult) -> str:
    """Human-readable table of the fit."""
    lines = [f"calibration on {len(result.records)} record(s): residual "
             f"{result.residual_pct:.4g} % rms of the amplitude (start "
             f"{result.start_residual_pct:.4g} %)",
             f"{'parameter':<36} {'start':>11} {'fitted':>11}  95 % interval"]
    for name, p in result.parameters.items():
        ci = ("not identified (kept)" if p["ci95"] is None
              else f"[{p['ci95'][0]:.4g}, {p['ci95'][1]:.4g}]")
        lines.append(f"{name:<36} {p['start']:>11.4g} {p['value']:>11.4g}  {ci}")
    if result.not_identified:
        lines.append("not identified by these records: " + ", ".join(result.not_identified))
    lines += [f"note: {n}" for n in result.notes]
    return "\n".join(lines)


def dumps(result: CalibrationResult) -> str:
    """JSON text of :meth:`CalibrationResult.to_json`."""
    return json.dumps(result.to_json(), indent=2)


__all__ = ["PARAMETERS", "DEFAULT_FIT", "TimeRecord", "FrfRecord", "load_record",
           "load_frf_record", "load_any", "calibrate",
           "calibrated_toml", "report_text", "with_values", "get_value", "check_fit_names",
           "CalibrationResult"]
