"""The records of a tuning condition's result (thesis §2.3.4), SI inside, JSON at the edge.

:func:`hydromodal.tuning.procedure.tune_condition` returns a :class:`ConditionResult`;
its :meth:`ConditionResult.to_json` writes the row of ``hydromodal tune --json`` and of
the report's tables, in the thesis's units (mm, mm/s, %) under the keys those have always
had (model-notes §38.3).  The mapping from a field to its JSON key:

=====================================  ================================================
field (SI)                             JSON key (thesis units)
=====================================  ================================================
``amplitude_m``                        ``amplitude_mm``
``sp_m_s``, ``spc_m_s``                ``sp_mm_s``, ``spc_mm_s``
``steps[g].sr_m_s``                    ``sr_at_<g>_mm_s`` (g: k_spc, k_sp, k_os, k_cd, k_u)
``steps[g].overshoot_pct``             ``overshoot_at_<g>_pct`` (not for k_u)
``k_os`` (property: None above K_spc)  ``k_os``; ``k_os_unrestricted`` the gain found
``reference``                          ``reference_gain`` (dict)
``compensator_need``                   ``error_left_for_compensator`` (dict)
``sensitivity``                        ``sensitivity_pct_per_pct``
``compensated.*``                      ``main_harmonic_error_compensated_pct``,
                                       ``static_error_compensated_pct``,
                                       ``compensation_ratio``
``harmonics[i].amplitude_m``           ``harmonics[i].amplitude_mm`` (and ``amplitude``,
                                       the same in m, as before)
``pd[i].sr_m_s``                       ``pd[i].sr_mm_s``
``ziegler_nichols`` (K_u, T_u)         ``ziegler_nichols``: ``{p, pi, pid}`` gains
=====================================  ================================================

Every other field has its JSON key as its name.  NaN and inf become ``null`` through the
one JSON helper (:func:`hydromodal.jsonsafe.json_safe`).
"""

from __future__ import annotations

from dataclasses import dataclass, field

from hydromodal.jsonsafe import json_safe

#: the characteristic gains whose P-only steps a condition reports, in the JSON's order
STEP_GAINS = ("k_spc", "k_sp", "k_os", "k_cd", "k_u")


def _mm(v: float | None) -> float | None:
    return None if v is None else v * 1e3


@dataclass(frozen=True)
class GainResult:
    """A characteristic gain and its step response (``None``: no gain met the condition)."""

    kp: float | None
    sr_m_s: float | None = None
    overshoot_pct: float | None = None
    note: str = ""


@dataclass(frozen=True)
class ReferenceSine:
    """Errors of the P-only sine at the thesis's gain of choice (Tables 2.6, 2.7)."""

    kp: float
    gain: str  #: "k_os" (if below K_spc) or "k_spc"
    main_harmonic_error_pct: float
    static_error_pct: float

    def to_json(self) -> dict:
        return json_safe({"kp": self.kp, "gain": self.gain,
                          "main_harmonic_error_pct": self.main_harmonic_error_pct,
                          "static_error_pct": self.static_error_pct})


@dataclass(frozen=True)
class CompensatorNeed:
    """What the compensator (eq. 2.23, R_c within [ratio_min, ratio_max]) has to close."""

    error_pct: float
    ratio_needed: float
    within_authority: bool

    def to_json(self) -> dict:
        return json_safe({"error_pct": self.error_pct, "ratio_needed": self.ratio_needed,
                          "within_authority": self.within_authority})


@dataclass(frozen=True)
class Compensated:
    """The condition run on the runtime with the amplitude compensator (Tables 2.9, 2.10)."""

    status: str
    main_harmonic_error_pct: float
    static_error_pct: float
    compensation_ratio: float

    def to_json(self) -> dict:
        return json_safe({"status": self.status,
                          "main_harmonic_error_pct": self.main_harmonic_error_pct,
                          "static_error_pct": self.static_error_pct,
                          "compensation_ratio": self.compensation_ratio})


@dataclass(frozen=True)
class Harmonic:
    """One harmonic of the response above 2 % of the fundamental (§2.3.4 step 6)."""

    order: int
    frequency_hz: float
    amplitude_m: float
    phase_deg: float

    def to_json(self) -> dict:
        return json_safe({"order": self.order, "frequency_hz": self.frequency_hz,
                          "amplitude": self.amplitude_m, "phase_deg": self.phase_deg,
                          "amplitude_mm": self.amplitude_m * 1e3})


@dataclass(frozen=True)
class PdResult:
    """A PD step and sine at a derivative time of Table 2.5 (steps 8-11)."""

    case: str
    kp: float
    td_s: float
    sr_m_s: float | None
    overshoot_pct: float | None
    main_harmonic_error_pct: float | None  #: None when the sine was unstable
    static_error_pct: float | None
    stable: bool

    def to_json(self) -> dict:
        return json_safe({"case": self.case, "kp": self.kp, "td_s": self.td_s,
                          "sr_mm_s": _mm(json_safe(self.sr_m_s)),
                          "overshoot_pct": self.overshoot_pct,
                          "main_harmonic_error_pct": self.main_harmonic_error_pct,
                          "static_error_pct": self.static_error_pct, "stable": self.stable})


@dataclass(frozen=True)
class ZieglerNichols:
    """The Ziegler-Nichols values of Table 2.2 from K_u and T_u (for comparison)."""

    k_u: float
    t_u_s: float

    def to_json(self) -> dict:
        ku, tu = self.k_u, self.t_u_s
        return json_safe({"p": {"kp": 0.5 * ku}, "pi": {"kp": 0.4 * ku, "ti_s": 0.8 * tu},
                          "pid": {"kp": 0.6 * ku, "ti_s": 0.5 * tu, "td_s": 0.125 * tu}})


@dataclass(frozen=True)
class ConditionResult:
    """Steps 2-8 of §2.3.4 for one (frequency, amplitude) condition, in SI units.

    A gain is ``None`` where no gain meets its condition (``notes`` says why).
    """

    frequency_hz: float
    amplitude_m: float
    sp_m_s: float  #: eq. 2.18
    spc_m_s: float  #: sqrt(3) Sp
    k_u: float | None
    t_u_s: float | None
    k_u_linear: float
    t_u_linear_s: float | None
    k_spc: float | None
    k_sp: float | None
    k_os_unrestricted: float | None  #: the 10 % overshoot gain, even above K_spc
    k_os_above_k_spc: bool  #: then it is not used (§2.3.4 step 3)
    k_cd: float | None
    k_sine: float | None
    k_sine_upper: float | None
    k_sine_upper_gain: str | None  #: "K_OS", "K_spc" or "0.9 K_u"
    steps: dict[str, GainResult]  #: the P-only step at each of :data:`STEP_GAINS`
    reference: ReferenceSine | None
    compensator_need: CompensatorNeed | None
    sensitivity: dict[str, float | None]  #: percentage points of error per % of gain
    main_harmonic_error_pct: float | None  #: at K_sine
    static_error_pct: float | None
    thd_pct: float | None
    harmonics: tuple[Harmonic, ...]
    compensated: Compensated | None
    pd: tuple[PdResult, ...]
    ziegler_nichols: ZieglerNichols | None
    evaluations: int
    wall_s: float
    notes: tuple[str, ...] = field(default=())

    @property
    def k_os(self) -> float | None:
        """K_OS where it is used: below K_spc (§2.3.4 step 3)."""
        return None if self.k_os_above_k_spc else self.k_os_unrestricted

    def to_json(self) -> dict:
        """The row of ``tune --json`` (thesis units, the mapping of the module docstring)."""
        st, c = self.steps, self.compensated
        row = {
            "frequency_hz": self.frequency_hz, "amplitude_mm": self.amplitude_m * 1e3,
            "sp_mm_s": self.sp_m_s * 1e3, "spc_mm_s": self.spc_m_s * 1e3,
            "k_u": self.k_u, "t_u_s": self.t_u_s, "k_u_linear": self.k_u_linear,
            "t_u_linear_s": self.t_u_linear_s, "k_spc": self.k_spc, "k_sp": self.k_sp,
            "k_os": self.k_os, "k_os_unrestricted": self.k_os_unrestricted,
            "k_cd": self.k_cd, "k_sine": self.k_sine, "k_sine_upper": self.k_sine_upper,
            "k_sine_upper_gain": self.k_sine_upper_gain,
            "error_left_for_compensator": _json(self.compensator_need),
            "sensitivity_pct_per_pct": dict(self.sensitivity),
            **{f"sr_at_{g}_mm_s": _mm(st[g].sr_m_s) for g in STEP_GAINS},
            **{f"overshoot_at_{g}_pct": st[g].overshoot_pct for g in STEP_GAINS[:-1]},
            "reference_gain": _json(self.reference),
            "main_harmonic_error_pct": self.main_harmonic_error_pct,
            "static_error_pct": self.static_error_pct, "thd_pct": self.thd_pct,
            "harmonics": [h.to_json() for h in self.harmonics],
            "main_harmonic_error_compensated_pct": c.main_harmonic_error_pct if c else None,
            "static_error_compensated_pct": c.static_error_pct if c else None,
            "compensation_ratio": c.compensation_ratio if c else None,
            "pd": [p.to_json() for p in self.pd],
            "ziegler_nichols": _json(self.ziegler_nichols),
            "evaluations": self.evaluations, "wall_s": self.wall_s, "notes": list(self.notes),
        }
        return json_safe(row)


def _json(rec) -> dict | None:
    return None if rec is None else rec.to_json()


@dataclass(frozen=True)
class TuningRun:
    """The procedure for one load mass and model: poles and every condition."""

    load_mass_kg: float
    model: str
    poles: dict[str, float]  #: Tables 2.4, 2.5 in Hz and s (already the JSON's units)
    conditions: tuple[ConditionResult, ...]
    wall_s: float

    def to_json(self) -> dict:
        """``{"load_mass_kg", "model", "poles", "conditions": [row], "wall_s"}``."""
        return json_safe({"load_mass_kg": self.load_mass_kg, "model": self.model,
                          "poles": dict(self.poles),
                          "conditions": [c.to_json() for c in self.conditions],
                          "wall_s": self.wall_s})

