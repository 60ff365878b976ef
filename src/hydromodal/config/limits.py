"""The limits: one table of every configuration field's range, the gain ranges and the
sine envelope.

:data:`FIELD_LIMITS` holds each configuration field's range (with its unit and a note
that says why), in the order the configuration is checked; ``RigConfig.validate`` loops
over it (model-notes §38.2).  Everything that accepts gains (configuration, gain
schedules, the command line, the panel, the controller) takes its range from
:data:`GAIN_RANGES`, which the table's gain rows read too; everything that accepts a sine
(plans, ``free sine``, the panel's generator) is checked by :func:`sine_problems` — the
same envelope, the same messages, before anything moves.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING

from hydromodal.config.gains import GAIN_SETS

if TYPE_CHECKING:  # config/rig.py reads the gain ranges from here: no import circle
    from hydromodal.config.rig import RigConfig

#: sqrt(3) of the critical speed (eq. 2.19), defined once here (no numpy: the parser needs
#: none); analysis.envelope and runtime.plan import it
SQRT3 = math.sqrt(3.0)
#: length of the compiled acceleration-estimate ring buffer (control.safety.RING_LEN);
#: the acceleration lag's limit reads it
N_ACC_RING = 64


@dataclass(frozen=True)
class Range:
    """A closed or half-open range of one quantity."""

    label: str
    lo: float
    hi: float
    lo_open: bool = False
    inf_ok: bool = False  #: +inf accepted (Ti: no integral action)
    unit: str = ""

    def text(self) -> str:
        """``(0, 1000]`` style."""
        hi = "inf" if self.inf_ok else f"{self.hi:g}"
        return f"{'(' if self.lo_open else '['}{self.lo:g}, {hi}]" + (
            f" {self.unit}" if self.unit else "")

    def problem(self, v) -> str | None:
        """Why ``v`` is refused, or ``None``."""
        if isinstance(v, bool) or not isinstance(v, int | float):
            return f"{self.label} = {v!r} is not a number"
        if math.isnan(v):
            return f"{self.label} is not a number (NaN)"
        if math.isinf(v):
            if v > 0 and self.inf_ok:
                return None
            return f"{self.label} must be finite"
        if v < self.lo or (self.lo_open and v == self.lo) or v > self.hi:
            return f"{self.label} = {v:g} outside {self.text()}"
        return None


#: PID gains of eq. 2.2.  Kp = 0 is refused: nothing would move (the loop is open).
GAIN_RANGES = {
    "kp": Range("Kp", 0.0, 1000.0, lo_open=True),
    "ti_s": Range("Ti", 0.0, math.inf, lo_open=True, inf_ok=True, unit="s"),
    "td_s": Range("Td", 0.0, 10.0, unit="s"),
}


#: what a refused gain's limit adds to its range
GAIN_NOTES = {"kp": " (0 leaves the loop open: nothing would move)",
              "ti_s": " (inf for no integral action)", "td_s": ""}


def bad_gain(kp, ti, td) -> tuple[str, str] | None:
    """``(key, why)`` of the first gain outside :data:`GAIN_RANGES`, or ``None``: the one
    check of a gain set (configuration, controller, panel, gain schedules)."""
    for key, v in (("kp", kp), ("ti_s", ti), ("td_s", td)):
        p = GAIN_RANGES[key].problem(v)
        if p:
            return key, p
    return None


def gain_range_problem(kp, ti, td) -> str | None:
    """Why the first gain outside :data:`GAIN_RANGES` is refused, or ``None``."""
    bad = bad_gain(kp, ti, td)
    return None if bad is None else bad[1]


def sine_problems(cfg: RigConfig, f: float, a_m: float, offset_m: float = 0.0) -> list[str]:
    """The envelope of a sine (frequency, amplitude, offset): every broken rule, named.

    Plans and free sines use this one check: frequency range, usable stroke, maximum
    acceleration w^2 A (with ``limits.acceleration_tolerance``) and the rig's critical
    speed sqrt(3) w A (eq. 2.17-2.19).
    """
    out: list[str] = []
    lim = cfg.limits
    if f < lim.min_frequency_hz:
        out.append(f"frequency {f:g} Hz below the configured minimum "
                   f"{lim.min_frequency_hz:g} Hz (limits.min_frequency_hz: its fades alone "
                   f"would take {2 * cfg.generator.fade_cycles / max(f, 1e-300):.3g} s)")
    if f > lim.max_frequency_hz:
        out.append(f"frequency {f:g} Hz above the configured maximum "
                   f"{lim.max_frequency_hz:g} Hz (limits.max_frequency_hz)")
    half = cfg.usable_half_stroke_m
    if abs(offset_m) + a_m > half + 1e-12:
        what = (f"amplitude {a_m * 1e3:g} mm" if offset_m == 0 else
                f"offset + amplitude {(abs(offset_m) + a_m) * 1e3:g} mm")
        out.append(f"{what} above the usable half stroke {half * 1e3:g} mm (stroke "
                   f"{cfg.actuator.stroke_m * 1e3:g} mm / 2 minus the soft-limit and "
                   "reference margins)")
    w = 2 * math.pi * f
    acc = w * w * a_m
    if acc > lim.max_acceleration_m_s2 * (1 + lim.acceleration_tolerance):
        amax_a = lim.max_acceleration_m_s2 / (w * w)
        out.append(f"acceleration w^2 A = {acc:.3f} m/s^2 above the maximum "
                   f"{lim.max_acceleration_m_s2:g} m/s^2 (limits.max_acceleration_m_s2); at "
                   f"{f:g} Hz the amplitude may be at most {amax_a * 1e3:.3f} mm")
    spc = SQRT3 * w * a_m
    if spc >= cfg.critical_speed_m_s:
        out.append(f"critical speed sqrt(3) w A = {spc * 1e3:.1f} mm/s at or above the rig's "
                   f"{cfg.critical_speed_m_s * 1e3:.1f} mm/s (Qr / (A sqrt 3), eq. 1.20 at "
                   "Pl = 2Ps/3)")
    return out


#: peak of the quintic smoothstep's second derivative, max s''(t) = 10 / sqrt(3)
SMOOTHSTEP5_PEAK_ACC = 10.0 / math.sqrt(3.0)


def step_rise_s(cfg: RigConfig, height_m: float) -> float:
    """Rise time of a quintic-smoothstep step of ``height_m`` whose peak acceleration
    is ``limits.max_acceleration_m_s2`` (the generator shapes steps to the limits)."""
    return math.sqrt(SMOOTHSTEP5_PEAK_ACC * abs(height_m) / cfg.limits.max_acceleration_m_s2)


#: a bound: a number, or a function of the configuration (a limit relative to another
#: field, e.g. the Nyquist limit of the controller's rate)
Bound = float | Callable[["RigConfig"], float] | None


def _value(b: Bound, cfg: RigConfig) -> float | None:
    return b(cfg) if callable(b) else b


@dataclass(frozen=True)
class FieldLimit:
    """The range of one configuration field: a row of :data:`FIELD_LIMITS`.

    ``lo``/``hi`` are numbers or functions of the configuration (``None``: unbounded);
    ``magnitude`` bounds ``|v|`` by ``hi``; ``choices`` lists the accepted values instead
    of a range; ``off`` is a value accepted beside the range (0: the function off);
    ``inf_ok`` accepts +inf (Ti: no integral action).  The refusal reads
    ``<source>: [<section>] <name> = <value> breaks the limit <text>``, where the text is
    the range with the bounds this configuration gives them, the unit and the note.
    """

    field: str  #: ``section.name``
    lo: Bound = None
    hi: Bound = None
    lo_open: bool = False
    hi_open: bool = False
    unit: str = ""
    note: str = ""
    magnitude: bool = False
    choices: tuple = ()
    off: float | None = None
    inf_ok: bool = False

    @property
    def section(self) -> str:
        return self.field.split(".")[0]

    @property
    def name(self) -> str:
        return self.field.split(".")[1]

    def bounds(self, cfg: RigConfig) -> tuple[float | None, float | None]:
        """``(lo, hi)`` as this configuration gives them (``None``: unbounded)."""
        return _value(self.lo, cfg), _value(self.hi, cfg)

    def broken(self, v, cfg: RigConfig) -> bool:
        """True if ``v`` is outside this limit (with ``cfg`` for the relative bounds)."""
        if self.choices:
            return v not in self.choices
        if self.off is not None and v == self.off:
            return False
        lo, hi = self.bounds(cfg)
        x = abs(v) if self.magnitude else v
        if lo is not None and (x < lo or (self.lo_open and x == lo)):
            return True
        if hi is not None and (x > hi or (self.hi_open and x == hi)):
            return not (self.inf_ok and x == math.inf)
        return False

    def text(self, cfg: RigConfig) -> str:
        """The limit as a refusal states it, e.g. ``(0, 2250) Hz (below Nyquist ...)``."""
        if self.choices:
            out = " or ".join(repr(c) for c in self.choices)
        else:
            out = self._range(*self.bounds(cfg))
            if self.unit:
                out += f" {self.unit}"
        if self.off is not None:
            out = f"{self.off:g} (off) or {out}"
        return out + (f" ({self.note})" if self.note else "")

    def _range(self, lo: float | None, hi: float | None) -> str:
        if self.magnitude:
            return f"|{self.name}| {'<' if self.hi_open else '<='} {hi:g}"
        if hi is None or (hi == math.inf and not self.inf_ok):
            return f"{'>' if self.lo_open else '>='} {lo:g}"
        if lo is None:
            return f"{'<' if self.hi_open else '<='} {hi:g}"
        hi_t = "inf" if hi == math.inf else f"{hi:g}"
        return (f"{'(' if self.lo_open else '['}{lo:g}, {hi_t}"
                f"{')' if self.hi_open else ']'}")


def _gain_row(key: str) -> FieldLimit:
    r = GAIN_RANGES[key]
    return FieldLimit(f"controller.{key}", r.lo, r.hi, lo_open=r.lo_open, inf_ok=r.inf_ok,
                      unit=r.unit, note=GAIN_NOTES[key].strip().strip("()"))


def _positive(*fields_: str, unit: str = "") -> list[FieldLimit]:
    return [FieldLimit(f, 0.0, lo_open=True, unit=unit) for f in fields_]


def _not_negative(*fields_: str, unit: str = "") -> list[FieldLimit]:
    return [FieldLimit(f, 0.0, unit=unit) for f in fields_]


#: a trip threshold too large to ever act is the trip silently switched off
_OFF = "a larger value switches the trip off"


def _trip(field_: str, lo: float, hi: Bound, unit: str = "", why: str = "",
          lo_open: bool = True) -> FieldLimit:
    return FieldLimit(f"safety.{field_}", lo, hi, lo_open=lo_open, unit=unit,
                      note=f"{why}; {_OFF}" if why else _OFF)


def _rate(factor: float) -> Callable[[RigConfig], float]:
    return lambda c: factor * c.controller.rate_hz


def _stroke_quarter(c: RigConfig) -> float:
    return 0.25 * c.actuator.stroke_m


#: Every configuration field's range, in the order ``RigConfig.validate`` checks them
#: (the first broken is reported).  The controller's rate comes before the limits that
#: are fractions of it.
FIELD_LIMITS: tuple[FieldLimit, ...] = (
    *_positive("actuator.area_1_m2", "actuator.area_2_m2", "actuator.chamber_volume_m3",
               "actuator.stroke_m"),
    FieldLimit("actuator.piston_mass_kg", 0.0, lo_open=True, unit="kg"),
    FieldLimit("actuator.stroke_m", hi=2.0, unit="m"),
    *_not_negative("load.mass_kg", "load.stiffness_n_m", "load.damping_n_s_m"),
    *_not_negative("actuator.piston_stiffness_n_m", "actuator.piston_damping_n_s_m"),
    FieldLimit("load.mass_kg", hi=1.0e5, unit="kg"),
    FieldLimit("hydraulics.supply_pressure_min_pa", 0.0, lo_open=True, unit="Pa"),
    FieldLimit("hydraulics.supply_pressure_max_pa",
               lambda c: c.hydraulics.supply_pressure_min_pa, lo_open=True, unit="Pa",
               note="above hydraulics.supply_pressure_min_pa"),
    FieldLimit("hydraulics.supply_pressure_pa", lambda c: c.hydraulics.supply_pressure_min_pa,
               lambda c: c.hydraulics.supply_pressure_max_pa, unit="Pa",
               note="§3.1.5: 20-31 MPa"),
    FieldLimit("hydraulics.return_pressure_pa", 0.0, lambda c: c.hydraulics.supply_pressure_pa,
               hi_open=True, unit="Pa", note="below hydraulics.supply_pressure_pa"),
    FieldLimit("hydraulics.bulk_modulus_pa", 0.0, lo_open=True, unit="Pa"),
    *_not_negative("hydraulics.external_leakage_m5_n_s", "hydraulics.internal_leakage_m5_n_s"),
    FieldLimit("servovalve.rated_flow_m3_s", 0.0, lo_open=True, unit="m^3/s"),
    FieldLimit("servovalve.rated_pressure_pa", 0.0, lo_open=True, unit="Pa"),
    FieldLimit("servovalve.saturation_current_a", 0.0, lo_open=True, unit="A"),
    FieldLimit("servovalve.natural_frequency_hz", 0.0, lo_open=True, unit="Hz"),
    FieldLimit("servovalve.damping_ratio", 0.0, 5.0, lo_open=True),
    FieldLimit("servovalve.flow_gain_scale", 0.01, 100.0),
    FieldLimit("servovalve.null_bias_a", hi=lambda c: 0.1 * c.servovalve.saturation_current_a,
               magnitude=True, unit="A", note="10 % of servovalve.saturation_current_a"),
    FieldLimit("controller.rate_hz", 100.0, 100_000.0, unit="Hz"),
    FieldLimit("transducer.output_max_v", lambda c: c.transducer.output_min_v, lo_open=True,
               unit="V", note="above transducer.output_min_v"),
    FieldLimit("transducer.filter_order", choices=(1, 2)),
    FieldLimit("transducer.filter_cutoff_hz", 0.0, _rate(0.45), lo_open=True, hi_open=True,
               unit="Hz", note="below Nyquist of controller.rate_hz: 0.45 x its rate"),
    FieldLimit("amplifier.input_max_v", lambda c: c.amplifier.input_min_v, lo_open=True,
               unit="V", note="above amplifier.input_min_v"),
    FieldLimit("amplifier.output_max_a", lambda c: c.amplifier.output_min_a, lo_open=True,
               unit="A", note="above amplifier.output_min_a"),
    *(FieldLimit(f"amplifier.{n}", hi=lambda c: 1.5 * c.servovalve.saturation_current_a,
                 magnitude=True, unit="A", note="1.5 x servovalve.saturation_current_a")
      for n in ("output_max_a", "output_min_a")),
    FieldLimit("daq.ao_max_v", lambda c: c.daq.ao_min_v, lo_open=True, unit="V",
               note="above daq.ao_min_v"),
    FieldLimit("daq.ai_max_v", lambda c: c.daq.ai_min_v, lo_open=True, unit="V",
               note="above daq.ai_min_v"),
    FieldLimit("transducer.output_min_v", lambda c: c.daq.ai_min_v, unit="V",
               note="inside the AI range daq.ai_min_v .. daq.ai_max_v"),
    FieldLimit("transducer.output_max_v", hi=lambda c: c.daq.ai_max_v, unit="V",
               note="inside the AI range daq.ai_min_v .. daq.ai_max_v"),
    _gain_row("kp"), _gain_row("ti_s"), _gain_row("td_s"),
    FieldLimit("controller.derivative_filter_n", 1.0, 1000.0),
    FieldLimit("controller.gain_set", choices=GAIN_SETS),
    FieldLimit("controller.derivative_on", choices=("error", "measurement")),
    FieldLimit("controller.plant_substeps", 0, 100),
    FieldLimit("limits.max_acceleration_m_s2", 0.0, 1000.0, lo_open=True, unit="m/s^2"),
    FieldLimit("limits.acceleration_tolerance", 0.0, 0.05),
    FieldLimit("limits.max_frequency_hz", 0.0, _rate(0.25), lo_open=True, unit="Hz",
               note="a quarter of controller.rate_hz"),
    FieldLimit("limits.min_frequency_hz", 0.01, lambda c: c.limits.max_frequency_hz,
               hi_open=True, unit="Hz", note="below limits.max_frequency_hz"),
    FieldLimit("limits.soft_limit_margin_m", 0.0, _stroke_quarter, hi_open=True, unit="m",
               note="a quarter of actuator.stroke_m"),
    FieldLimit("limits.reference_margin_m", 0.0, _stroke_quarter, hi_open=True, unit="m",
               note="a quarter of actuator.stroke_m"),
    _trip("following_error_abs_m", 0.0, _stroke_quarter, "m", "a quarter of the stroke"),
    _trip("following_error_rel", 0.0, 5.0, lo_open=False),
    _trip("following_error_time_s", 0.0, 1.0, "s"),
    _trip("acceleration_trip_factor", 1.0, 3.0, lo_open=False),
    _trip("acceleration_time_s", 0.0, 0.05, "s"),
    _trip("valve_saturation_time_s", 0.0, 5.0, "s"),
    _trip("pressure_debounce_s", 0.0, 1.0, "s"),
    _trip("overrun_limit_s", 0.0, 1.0, "s"),
    _trip("heartbeat_timeout_s", 0.0, 5.0, "s"),
    _trip("lvdt_stuck_time_s", 0.0, 1.0, "s"),
    _trip("lvdt_stuck_current_a", 0.0, lambda c: 0.5 * c.servovalve.saturation_current_a,
          "A", "half of servovalve.saturation_current_a"),
    _trip("lvdt_rail_margin_v", 0.0,
          lambda c: 0.1 * (c.transducer.output_max_v - c.transducer.output_min_v), "V",
          "a tenth of the conditioner span"),
    FieldLimit("safety.acceleration_filter_hz", 1.0, _rate(0.2), off=0.0, unit="Hz",
               note="a fifth of controller.rate_hz"),
    FieldLimit("safety.acceleration_lag_s", lambda c: 1.0 / c.controller.rate_hz,
               lambda c: (N_ACC_RING // 2 - 1) / c.controller.rate_hz, unit="s",
               note="one sample to half the acceleration ring"),
    # a sine started or stopped without a fade steps the velocity: an acceleration trip
    FieldLimit("generator.fade_cycles", 1, 100,
               note="0 starts the sine with a velocity step: a certain acceleration trip"),
    FieldLimit("generator.offset_rate_m_s", 0.0, lo_open=True, unit="m/s"),
    FieldLimit("generator.gain_transition_s", 0.0, 10.0, unit="s"),
    FieldLimit("compensator.ratio_min", 0.0, 1.0, lo_open=True),
    FieldLimit("compensator.ratio_max", 1.0, 10.0),
    FieldLimit("compensator.cycles_per_update", 1, 100),
    FieldLimit("compensator.settle_cycles", 0, 100),
    FieldLimit("compensator.steady_tolerance", 0.0, 1.0, lo_open=True, hi_open=True),
    FieldLimit("compensator.converge_tolerance", 0.0, 0.1, lo_open=True, hi_open=True),
    FieldLimit("sequencer.settle_cycles", 0, 1000),
    FieldLimit("sequencer.dwell_cycles", 1, 10000),
    FieldLimit("sequencer.settle_min_s", 0.0, 3600.0, unit="s"),
    FieldLimit("sequencer.dwell_min_s", 0.0, 3600.0, unit="s"),
    FieldLimit("sequencer.compensate_timeout_s", 1.0, 3600.0, unit="s"),
    FieldLimit("sequencer.post_trip_record_s", 1.0, 60.0, unit="s"),
    FieldLimit("sequencer.tolerance_pct", 1e-4, 10.0, unit="%"),
    FieldLimit("sequencer.tolerance_sigmas", 1.0, 6.0),
    FieldLimit("sequencer.max_averaging_s", 1.0, 3600.0, unit="s"),
    FieldLimit("simulated_rig.manifold_delay_s", 0.0, 1.0, unit="s"),
    FieldLimit("simulated_rig.lvdt_noise_v", 0.0, 1.0, unit="V"),
)

#: fields that may be +inf (every other number must be finite)
INFINITE_OK = frozenset(row.field for row in FIELD_LIMITS if row.inf_ok)
