"""Rig configuration: one validated record, TOML in and out, SI units inside.

Every field carries its unit in its name (``_m``, ``_pa``, ``_hz`` ...).  The defaults
are the parameters of thesis Appendix A-I and the rig of §2.4.1 / chapter 3; values
the thesis does not give are marked ``not in thesis`` below and explained in
``docs/model-notes.md``.

Invalid input is refused with :class:`ConfigError`, whose message names the file,
the section and field and the limit that was broken.
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

import tomli_w

from hydromodal.config.gains import gains_for_load_mass
from hydromodal.config.limits import (  # N_ACC_RING: its old import path
    FIELD_LIMITS,
    INFINITE_OK,
    N_ACC_RING,  # noqa: F401
)
from hydromodal.errors import ConfigError


@dataclass
class ActuatorConfig:
    """Double-acting, double-rod cylinder (MTS 242.25 class), eq. 1.6-1.16."""

    area_1_m2: float = 5.9e-4
    area_2_m2: float = 5.9e-4
    chamber_volume_m3: float = 5.9e-5
    piston_mass_kg: float = 9.0
    #: Total travel.  The thesis's "103 mm maximum stroke" (Fig. 2.11) is read as the
    #: largest displacement from the centred position (eq. 1.6), so the total travel is
    #: 206 mm and the 90 mm-amplitude sines of Table 4.2 fit (docs/model-notes.md).
    stroke_m: float = 0.206
    double_rod: bool = True
    #: not in the model of ch. 1: stiffness and damping at the piston (§4.1 attributes
    #: the rig's mean steady-state error of Table 4.1 to them); in parallel with the
    #: load's K_l, C_l of eq. 1.14.  0 in the default twin; fitted by ``calibrate``.
    piston_stiffness_n_m: float = 0.0
    piston_damping_n_s_m: float = 0.0


@dataclass
class LoadConfig:
    """Attached load as mass-spring-damper (eq. 1.14)."""

    mass_kg: float = 0.0
    stiffness_n_m: float = 0.0
    damping_n_s_m: float = 0.0


@dataclass
class HydraulicsConfig:
    """Oil supply and leakage (eq. 1.1-1.13, §3.1.5)."""

    supply_pressure_pa: float = 20.7e6
    supply_pressure_min_pa: float = 20.0e6
    supply_pressure_max_pa: float = 31.0e6
    return_pressure_pa: float = 0.0
    bulk_modulus_pa: float = 1.8e9
    #: measurements win (docs/model-notes.md §2a): A-I gives 2.11e-11 each; Tables
    #: 2.6-2.8 (the loaded loop's damping) need 7x less.  ``--config thesis-a1`` keeps A-I.
    external_leakage_m5_n_s: float = 3.0e-12
    internal_leakage_m5_n_s: float = 3.0e-12


@dataclass
class ServovalveConfig:
    """Two-stage flapper-nozzle servovalve (MTS 252.25 class), eq. 1.17-1.20."""

    rated_flow_m3_s: float = 9.0e-4
    rated_pressure_pa: float = 6.89e6
    saturation_current_a: float = 0.05
    natural_frequency_hz: float = 70.0
    #: not in thesis: Table 2.4 shows a complex pair of magnitude 70 Hz; 0.7 is the
    #: usual second-order fit of a two-stage valve's catalogue Bode plot (eq. 1.17).
    damping_ratio: float = 0.7
    #: measured / Appendix A-I loop gain (docs/model-notes.md §7): multiplies the flow
    #: gain K_SV = Qr / Isat of eq. 1.18.  It lumps the conditioner, amplifier and valve
    #: gains the thesis does not report; Table 4.1 (Tr = 0.039 s at Kp = 1) needs 7.6.
    flow_gain_scale: float = 5.53
    #: not in thesis: null bias [A], the current the spool adds to the command (ISO 10770-1
    #: "null bias"; a few % of rated current at most).  At rest it leaves the constant
    #: *absolute* error -bias / (Kp K_w K_sa) of Table 4.1's Test rows (model-notes §2a);
    #: 0 on the default twin, a rig's own is found by `hydromodal calibrate`.
    null_bias_a: float = 0.0


@dataclass
class TransducerConfig:
    """LVDT and its conditioner (LDM-1000, ±5 V over the stroke, eq. 2.10)."""

    output_min_v: float = -5.0
    output_max_v: float = 5.0
    filter_cutoff_hz: float = 100.0
    #: not in thesis: order of the 100 Hz low-pass Butterworth (1 or 2).
    filter_order: int = 2


@dataclass
class AmplifierConfig:
    """Servo amplifier AX 178 (±10 V in, ±50 mA out, eq. 2.11)."""

    input_min_v: float = -10.0
    input_max_v: float = 10.0
    output_min_a: float = -0.05
    output_max_a: float = 0.05


@dataclass
class DaqConfig:
    """Analog I/O ranges (C-RIO 9263 AO, 9205 AI)."""

    ao_min_v: float = -10.0
    ao_max_v: float = 10.0
    ai_min_v: float = -10.0
    ai_max_v: float = 10.0


@dataclass
class ControllerConfig:
    """PID of eq. 2.2 and its execution rate."""

    rate_hz: float = 5000.0
    #: where the gains come from: ``"load-mass"`` (the table of config/gains.py for
    #: ``load.mass_kg``; the default when a configuration gives no gains) or ``"fixed"``
    #: (kp, ti_s, td_s as written; the default when a configuration gives any of them).
    gain_set: str = "load-mass"
    #: default gains (restored on entering CONTROL), in the thesis's units (the measured
    #: loop gain, servovalve.flow_gain_scale; docs/model-notes.md §2a/§2b): the 0 kg row of
    #: config/gains.py, Kp 2.9 / Td 2 ms (5 % step overshoot, half-way to K_OS).
    kp: float = 2.9
    ti_s: float = math.inf
    td_s: float = 0.002
    #: not in thesis: derivative filter, time constant Td/N (Astrom & Hagglund, N = 10).
    derivative_filter_n: float = 10.0
    #: "error" (eq. 2.2 literally) or "measurement" (no derivative kick on steps).
    derivative_on: str = "error"
    #: not in thesis: RK4 sub-steps of the plant per controller tick in simulation;
    #: 0 = automatic (smallest count with h * max|pole| <= 1.5, inside RK4's stability).
    plant_substeps: int = 0


@dataclass
class LimitsConfig:
    """Test limits (Appendix A-VI.3: maximum stroke and acceleration; §2.3.4)."""

    #: maximum acceleration of the structure/load [m/s^2] (§2.3.4: 5 m/s^2)
    max_acceleration_m_s2: float = 5.0
    #: relative allowance on the acceleration rule of a plan: Table 2.3's amplitudes are
    #: printed to 0.01 mm, so its 10 Hz row (1.27 mm for 1.2665 mm) reaches 5.014 m/s^2
    acceleration_tolerance: float = 5.0e-3
    #: highest test frequency accepted in a plan [Hz] (thesis band 0-10 Hz, rig to 15 Hz)
    max_frequency_hz: float = 20.0
    #: lowest sine frequency accepted in a plan, a free sine and the panel [Hz]: the fade
    #: in and out takes ``generator.fade_cycles`` periods (20 s at 0.1 Hz) and the
    #: pre-flight runs several periods, so a lower one would never finish its Stop
    min_frequency_hz: float = 0.1
    #: soft stroke limits sit this far inside the end stops [m]
    soft_limit_margin_m: float = 0.005
    #: the reference is clamped this far inside the soft limits [m]
    reference_margin_m: float = 0.002


@dataclass
class SafetyConfig:
    """Trip thresholds of the safety supervisor (docs/safety.md)."""

    following_error_abs_m: float = 0.005
    #: 2 x amplitude allows any phase lag (the thesis allows phase delay, §2.3.3)
    following_error_rel: float = 2.0
    following_error_time_s: float = 0.02
    #: trip at this factor times limits.max_acceleration_m_s2
    acceleration_trip_factor: float = 1.25
    acceleration_lag_s: float = 0.005
    #: not in thesis: 4th-order Butterworth low-pass of the position the acceleration is
    #: estimated from, so LVDT noise cannot trip it (docs/safety.md); 0 = none
    acceleration_filter_hz: float = 25.0
    #: the estimate must stay beyond the trip level this long (a glitch is not motion)
    acceleration_time_s: float = 0.002
    valve_saturation_time_s: float = 0.25
    pressure_debounce_s: float = 0.01
    overrun_limit_s: float = 0.02
    heartbeat_timeout_s: float = 0.5
    #: identical readings this long while the valve is open (|I| above the next value)
    lvdt_stuck_time_s: float = 0.001
    lvdt_stuck_current_a: float = 0.0025
    lvdt_rail_margin_v: float = 0.05


@dataclass
class GeneratorConfig:
    """Signal generator behaviour (fades, ramps, bumpless gain changes)."""

    fade_cycles: float = 2.0
    offset_rate_m_s: float = 0.01
    gain_transition_s: float = 0.05


@dataclass
class CompensatorConfig:
    """Amplitude compensator (eq. 2.23)."""

    ratio_min: float = 0.9
    ratio_max: float = 1.1
    cycles_per_update: int = 2
    settle_cycles: int = 2
    steady_tolerance: float = 0.002
    converge_tolerance: float = 1.0e-4


@dataclass
class SequencerConfig:
    """Modal-analysis sequencing (per mode: fade in, settle, compensate, dwell, fade out)."""

    settle_cycles: int = 2
    settle_min_s: float = 0.5
    dwell_cycles: int = 10
    dwell_min_s: float = 2.0
    compensate_timeout_s: float = 60.0
    #: recording goes on this long after a trip, so the stop itself is on file
    post_trip_record_s: float = 1.0
    #: the operator's tolerance on each mode's main-harmonic amplitude error [%] when the
    #: LVDT is noisy (noise measured at rest before the plan): the averaging is chosen
    #: so that the reported error stays within it at ``tolerance_sigmas`` standard
    #: deviations (model-notes, "Averaging for an operator tolerance")
    tolerance_pct: float = 0.05
    tolerance_sigmas: float = 3.0
    #: ... but a compensator update or a dwell never averages longer than this [s]
    max_averaging_s: float = 300.0


@dataclass
class SimulatedRigConfig:
    """The embedded digital twin's hardware properties."""

    #: 3/2 solenoid manifold valve: relay (~10 ms) plus valve (~30 ms) response
    manifold_delay_s: float = 0.04
    #: LVDT noise (rms) [V]; 0 for a noise-free twin
    lvdt_noise_v: float = 0.0
    seed: int = 1


@dataclass
class RigConfig:
    """The whole rig: every parameter in SI units."""

    actuator: ActuatorConfig = field(default_factory=ActuatorConfig)
    load: LoadConfig = field(default_factory=LoadConfig)
    hydraulics: HydraulicsConfig = field(default_factory=HydraulicsConfig)
    servovalve: ServovalveConfig = field(default_factory=ServovalveConfig)
    transducer: TransducerConfig = field(default_factory=TransducerConfig)
    amplifier: AmplifierConfig = field(default_factory=AmplifierConfig)
    daq: DaqConfig = field(default_factory=DaqConfig)
    controller: ControllerConfig = field(default_factory=ControllerConfig)
    limits: LimitsConfig = field(default_factory=LimitsConfig)
    safety: SafetyConfig = field(default_factory=SafetyConfig)
    generator: GeneratorConfig = field(default_factory=GeneratorConfig)
    compensator: CompensatorConfig = field(default_factory=CompensatorConfig)
    sequencer: SequencerConfig = field(default_factory=SequencerConfig)
    simulated_rig: SimulatedRigConfig = field(default_factory=SimulatedRigConfig)

    # ---- derived quantities (thesis notation) -------------------------------------
    @property
    def stroke_min_m(self) -> float:
        """Lower end stop, eq. 2.13 (actuator centred at 0, eq. 1.6)."""
        return -0.5 * self.actuator.stroke_m

    @property
    def stroke_max_m(self) -> float:
        """Upper end stop, eq. 2.13."""
        return 0.5 * self.actuator.stroke_m

    @property
    def kw_v_m(self) -> float:
        """Transducer sensitivity K_w, eq. 2.10."""
        t = self.transducer
        return (t.output_max_v - t.output_min_v) / (self.stroke_max_m - self.stroke_min_m)

    @property
    def ksa_a_v(self) -> float:
        """Servo amplifier gain K_sa, eq. 2.11."""
        a = self.amplifier
        return (a.output_max_a - a.output_min_a) / (a.input_max_v - a.input_min_v)

    @property
    def ksv_m3_s_a(self) -> float:
        """Servovalve gain K_SV = Q_r / I_sat, eq. 1.18."""
        return self.servovalve.rated_flow_m3_s / self.servovalve.saturation_current_a

    @property
    def soft_min_m(self) -> float:
        """Lower soft stroke limit (trip)."""
        return self.stroke_min_m + self.limits.soft_limit_margin_m

    @property
    def soft_max_m(self) -> float:
        """Upper soft stroke limit (trip)."""
        return self.stroke_max_m - self.limits.soft_limit_margin_m

    @property
    def usable_half_stroke_m(self) -> float:
        """Largest |offset| + amplitude the generator will command."""
        return self.soft_max_m - self.limits.reference_margin_m

    @property
    def critical_speed_m_s(self) -> float:
        """Rig's piston speed at the maximum-power load point Pl = 2 Ps / 3 (eq. 1.20, 1.54):
        ``Qr / (A_H1 sqrt(3))``."""
        from hydromodal.config.limits import SQRT3

        a_h1 = 0.5 * (self.actuator.area_1_m2 + self.actuator.area_2_m2)
        return self.servovalve.rated_flow_m3_s / (a_h1 * SQRT3)

    def with_load_mass(self, mass_kg: float) -> RigConfig:
        """Copy with another attached load mass (validated); with ``controller.gain_set =
        "load-mass"`` the gains follow the mass (config/gains.py)."""
        new = dataclasses.replace(self, load=dataclasses.replace(self.load, mass_kg=mass_kg))
        new.validate()
        return new.with_mass_gains() if new.controller.gain_set == "load-mass" else new

    def with_mass_gains(self) -> RigConfig:
        """Copy whose PID gains are those :func:`gains_for_load_mass` gives its load."""
        kp, ti, td = gains_for_load_mass(self.load.mass_kg)
        c = dataclasses.replace(self.controller, gain_set="load-mass", kp=kp, ti_s=ti,
                                td_s=td)
        return dataclasses.replace(self, controller=c)

    def to_dict(self) -> dict[str, dict[str, Any]]:
        """Plain nested dict (TOML/JSON ready; infinities kept as float)."""
        return {f.name: dataclasses.asdict(getattr(self, f.name)) for f in fields(self)}

    def to_json_dict(self) -> dict[str, dict[str, Any]]:
        """As :meth:`to_dict` with infinities written as the string ``"inf"``."""
        out = self.to_dict()
        for sec in out.values():
            for k, v in sec.items():
                if isinstance(v, float) and math.isinf(v):
                    sec[k] = "inf" if v > 0 else "-inf"
        return out

    def to_toml(self) -> str:
        """TOML text that :func:`load_config` reads back to an equal configuration."""
        return tomli_w.dumps(self.to_dict())

    def save(self, path: str | Path) -> None:
        """Write the configuration as TOML."""
        Path(path).write_text(self.to_toml())

    # ---- validation ---------------------------------------------------------------
    def validate(self, source: str = "configuration") -> None:
        """Check every field; raise :class:`ConfigError` naming field and limit.

        Every number must be a finite number (+inf only where the table allows it), then
        each row of :data:`~hydromodal.config.limits.FIELD_LIMITS` is checked in its order
        and the first broken one is reported with the limit this configuration gives it.
        """
        for sec in fields(self):
            obj = getattr(self, sec.name)
            for f in fields(obj):
                _check_number(getattr(obj, f.name), f"{sec.name}.{f.name}", source)
        for row in FIELD_LIMITS:
            v = getattr(getattr(self, row.section), row.name)
            if row.broken(v, self):
                raise ConfigError(f"{source}: [{row.section}] {row.name} = {v!r} breaks the "
                                  f"limit {row.text(self)}")


def _check_number(v, where: str, source: str) -> None:
    """A number field holds a finite number (+inf where the limits table allows it)."""
    if isinstance(v, bool | str):
        return
    sec, name = where.split(".")
    text = f"{source}: [{sec}] {name}"
    if not isinstance(v, int | float):
        raise ConfigError(f"{text} = {v!r} is not a number")
    if math.isnan(v):
        raise ConfigError(f"{text} is NaN")
    if math.isinf(v) and not (v > 0 and where in INFINITE_OK):
        raise ConfigError(f"{text} is infinite")


def _from_mapping(data: dict[str, Any], source: str) -> RigConfig:
    cfg = RigConfig()
    known = {f.name: f for f in fields(RigConfig)}
    for sec_name, sec_val in data.items():
        if sec_name == "daqmx":  # the channel map: validated by hydromodal.rig.daqmx
            continue
        if sec_name not in known:
            raise ConfigError(
                f"{source}: unknown section [{sec_name}] (known: {', '.join(known)})"
            )
        if not isinstance(sec_val, dict):
            raise ConfigError(f"{source}: [{sec_name}] must be a table")
        obj = getattr(cfg, sec_name)
        sec_fields = {f.name: f for f in fields(obj)}
        for key, val in sec_val.items():
            if key not in sec_fields:
                raise ConfigError(
                    f"{source}: unknown key [{sec_name}] {key} "
                    f"(known: {', '.join(sec_fields)})"
                )
            default = getattr(obj, key)
            where = f"{source}: [{sec_name}] {key}"
            if isinstance(default, bool):
                if not isinstance(val, bool):
                    raise ConfigError(f"{where} = {val!r} must be true or false")
            elif isinstance(default, str):
                if not isinstance(val, str):
                    raise ConfigError(f"{where} = {val!r} must be a string")
            elif isinstance(default, int):
                if isinstance(val, bool) or not isinstance(val, int | float) or not \
                        math.isfinite(val) or val != int(val):
                    raise ConfigError(f"{where} = {val!r} must be an integer")
                val = int(val)
            else:
                if isinstance(val, str) and val.strip().lower() in ("inf", "+inf", "infinity"):
                    val = math.inf
                if isinstance(val, bool) or not isinstance(val, int | float):
                    raise ConfigError(f"{where} = {val!r} must be a number")
                val = float(val)
            setattr(obj, key, val)
    ctl = data.get("controller", {})
    given = [k for k in ("kp", "ti_s", "td_s") if k in ctl]
    if given and "gain_set" not in ctl:
        cfg.controller.gain_set = "fixed"
    cfg.validate(source)
    if cfg.controller.gain_set == "load-mass":
        # the table decides (a saved file's kp/ti_s/td_s are the table's, for reference)
        cfg = cfg.with_mass_gains()
    elif len(given) < 3:  # gains partly written: the rest from the table row of this mass
        table = dict(zip(("kp", "ti_s", "td_s"), gains_for_load_mass(cfg.load.mass_kg),
                         strict=True))
        for k, v in table.items():
            if k not in given:
                setattr(cfg.controller, k, v)
    return cfg


def config_from_dict(data: dict[str, Any], source: str = "configuration") -> RigConfig:
    """Build and validate a configuration from a nested mapping (unknown keys refused)."""
    return _from_mapping(data, source)


PRESETS = {"default": None, "0kg": None, "450kg": "rig-450kg.toml",
           "thesis-a1": "rig-thesis-a1.toml", "thesis-sim": "rig-thesis-sim.toml"}


def preset_path(name: str) -> Path | None:
    """File of a shipped preset (``default``/``0kg`` are the built-in defaults)."""
    from importlib.resources import files

    fname = PRESETS[name]
    return None if fname is None else Path(str(files("hydromodal") / "data" / fname))


def decode_text(raw: bytes, path: str | Path, what: str) -> str:
    """UTF-8 text, with or without a BOM ("UTF-8 with BOM" of Excel and Notepad);
    anything else (UTF-16, Latin-1 ...) is a one-line :class:`ConfigError`."""
    if raw.startswith((b"\xff\xfe", b"\xfe\xff")):
        raise ConfigError(f"{path}: {what} saved as UTF-16: save it as UTF-8")
    try:
        return raw.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise ConfigError(f"{path}: {what} is not UTF-8 text (byte {exc.start}): save it as "
                          "UTF-8") from None


def load_config(path: str | Path | None) -> RigConfig:
    """Read and validate a TOML rig configuration.

    ``None`` gives the defaults; a preset name (``default``, ``0kg``, ``450kg``,
    ``thesis-a1``, ``thesis-sim``) a configuration shipped with the package.
    """
    if isinstance(path, str) and path in PRESETS:
        path = preset_path(path)
    if path is None:
        cfg = RigConfig()
        cfg.validate("default configuration")
        return cfg
    p = Path(path)
    try:
        raw = p.read_bytes()
    except OSError as exc:
        raise ConfigError(f"{p}: cannot read configuration ({exc.strerror})") from None
    text = decode_text(raw, p, "configuration")
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{p}: not valid TOML: {exc}") from None
    return _from_mapping(data, str(p))
