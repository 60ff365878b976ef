"""The channel map: which physical NI-DAQmx channel is which signal, read from the rig TOML.

The map lives in the ``[daqmx]`` table of the rig configuration file (the rest of the
file is the rig's :class:`~hydromodal.config.RigConfig`).  Example (direct loop on an X
Series card, ``src/hydromodal/data/rig-daqmx-x-series.toml``)::

    [daqmx]
    topology = "direct"            # "direct" (hydromodal closes the loop) or "outer"
    watchdog_device = "Dev1"       # device whose watchdog timer guards the outputs
    watchdog_timeout_s = 0.1
    late_trip_count = 5            # this many late samples in a row trip

    [daqmx.lvdt]                   # role -> physical channel
    channel = "Dev1/ai0"
    terminal = "diff"              # diff | rse | nrse | pseudo_diff
    min_v = -10.0                  # DAQ input range [V]
    max_v = 10.0

    [daqmx.supply_pressure]
    channel = "Dev1/ai1"
    terminal = "rse"
    min_v = 0.0
    max_v = 10.0
    scale = 3.5e6                  # SI per volt (sign = polarity): Pa/V
    offset_v = 0.0                 # volts at SI zero

    [daqmx.command]                # AO: the servo-amplifier input
    channel = "Dev1/ao0"
    min_v = -10.0
    max_v = 10.0

    [daqmx.manifold]               # DO: manifold / HPU enable
    line = "Dev1/port0/line0"

    [daqmx.amp_enable]             # DO: servo-amplifier enable / command relay (the
    line = "Dev1/port0/line2"      # watchdog's guard of the command on X Series)

    [daqmx.estop]                  # DI: the hardware emergency stop
    line = "Dev1/port0/line1"
    pressed_level = "low"          # a normally-closed loop reads low when pressed

Accelerometers are a list, one table per sensor (``sensor`` is the structure's sensor
name; the recorded column is ``acc_<sensor>``)::

    [[daqmx.accelerometers]]
    sensor = "A1"
    channel = "cDAQ1Mod4/ai0"      # NI 9234: IEPE
    sensitivity_mv_per_g = 100.0   # calibration sheet
    iepe_current_ma = 2.0          # IEPE excitation from the module; 0 = an external
                                   # conditioner, read as volts (X Series)
    range_g = 50.0                 # +/- full scale [g] (default: 5 V of output)
    terminal = "pseudo_diff"
    polarity = 1                   # -1: sensor axis against the structure's

Analogue roles take ``channel``, ``terminal``, ``min_v``, ``max_v``, ``scale`` (SI per
volt; negative reverses the polarity) and ``offset_v``; digital roles take ``line`` and
(inputs) ``pressed_level`` / (outputs) ``active_level``.  Every mistake is a
:class:`~hydromodal.errors.ConfigError` naming the file, the table and the key; device
checks (unknown channel, range not supported by the module) are
:meth:`ChannelMap.check_devices`, called before any task is created.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from hydromodal.errors import ConfigError

TERMINALS = ("diff", "rse", "nrse", "pseudo_diff", "default")
TOPOLOGIES = ("direct", "outer")

#: role -> (kind, required in direct, required in outer, SI unit of the scaled value)
ROLES: dict[str, tuple[str, bool, bool, str]] = {
    "lvdt": ("ai", True, True, "V"),
    "supply_pressure": ("ai", True, False, "Pa"),
    "load_cell": ("ai", False, False, "N"),
    "valve_current": ("ai", False, False, "A"),
    "command": ("ao", True, False, "V"),
    "reference": ("ao", False, True, "V"),
    "manifold": ("do", True, False, "1"),
    "interlock": ("do", False, True, "1"),
    # the servo-amplifier enable, or a relay that cuts the valve command: the guard of
    # the command where the watchdog cannot set AO expiration states (X Series)
    "amp_enable": ("do", False, False, "1"),
    "estop": ("di", True, True, "1"),
}
G = 9.80665  #: standard gravity [m/s^2] (accelerometer sensitivities are per g)
_ACCEL_KEYS = {"sensor", "channel", "sensitivity_mv_per_g", "iepe_current_ma", "range_g",
               "terminal", "polarity"}

_ANALOG_KEYS = {"channel", "terminal", "min_v", "max_v", "scale", "offset_v"}
_DIGITAL_KEYS = {"line", "pressed_level", "active_level"}
_TOP_KEYS = {"topology", "watchdog_device", "watchdog_timeout_s", "late_trip_count",
             "wait_timeout_s", "block_samples", "buffer_blocks", "sample_rate_hz",
             "accelerometers"}


@dataclass(frozen=True)
class AnalogChannel:
    """One analogue channel: physical name, terminal configuration, range, scaling."""

    role: str
    channel: str
    terminal: str = "default"
    min_v: float = -10.0
    max_v: float = 10.0
    scale: float = 1.0  #: SI per volt (sign = polarity)
    offset_v: float = 0.0  #: volts at SI zero
    unit: str = "V"

    def to_si(self, volts: float) -> float:
        """Measured volts to SI."""
        return (volts - self.offset_v) * self.scale

    def to_volts(self, si: float) -> float:
        """SI to output volts."""
        return si / self.scale + self.offset_v


@dataclass(frozen=True)
class Accelerometer:
    """One accelerometer channel of ``[[daqmx.accelerometers]]``.

    With ``iepe_current_ma > 0`` the module excites the sensor (IEPE, constant current)
    and NI-DAQmx scales it (``add_ai_accel_chan``, m/s^2); with 0 the sensor has an
    external conditioner and its volts are read and scaled here.
    """

    index: int  #: 1-based position in the list (for the messages)
    sensor: str
    channel: str
    sensitivity_mv_per_g: float
    iepe_current_ma: float = 0.0
    range_g: float = 50.0
    terminal: str = "default"
    polarity: float = 1.0  #: +1 or -1
    source: str = ""
    unit: str = "m/s^2"

    @property
    def role(self) -> str:
        """The recorded column (``acc_<sensor>``)."""
        return f"acc_{self.sensor}"

    @property
    def where(self) -> str:
        """Where the entry is, for messages."""
        return f"{self.source}: [[daqmx.accelerometers]] #{self.index} (sensor {self.sensor!r})"

    @property
    def iepe(self) -> bool:
        """Excited by the module (an ``add_ai_accel_chan`` channel)."""
        return self.iepe_current_ma > 0.0

    @property
    def volts_per_m_s2(self) -> float:
        """Sensor output per acceleration [V/(m/s^2)]."""
        return self.sensitivity_mv_per_g * 1e-3 / G

    @property
    def min_v(self) -> float:
        """Lower end of the sensor's output over ``range_g`` [V]."""
        return -self.max_v

    @property
    def max_v(self) -> float:
        """Upper end of the sensor's output over ``range_g`` [V]."""
        return self.range_g * self.sensitivity_mv_per_g * 1e-3

    def to_si(self, value):
        """What the driver returns (m/s^2 for IEPE, volts otherwise) to the structure's
        acceleration [m/s^2] along its axis (polarity applied)."""
        if self.iepe:
            return self.polarity * value
        return self.polarity * value / self.volts_per_m_s2


@dataclass(frozen=True)
class DigitalLine:
    """One digital line and the level that means "on" (output) or "pressed" (input)."""

    role: str
    line: str
    level_high: bool = True  #: True: high = on / pressed


@dataclass(frozen=True)
class ChannelMap:
    """The validated ``[daqmx]`` table."""

    source: str
    topology: str
    watchdog_device: str
    watchdog_timeout_s: float
    late_trip_count: int
    wait_timeout_s: float
    block_samples: int  #: outer loop: samples per block (0 = the controller's block)
    buffer_blocks: int  #: outer loop: AO blocks written ahead of the generation
    sample_rate_hz: float  #: 0 = the controller's rate
    analog: dict[str, AnalogChannel] = field(default_factory=dict)
    digital: dict[str, DigitalLine] = field(default_factory=dict)
    accelerometers: tuple[Accelerometer, ...] = ()

    def ai(self) -> list[AnalogChannel | Accelerometer]:
        """Analogue inputs in acquisition order (the roles, then the accelerometers)."""
        return [c for r, c in self.analog.items() if _kind(r) == "ai"] + \
            list(self.accelerometers)

    def physical_names(self) -> dict[str, str]:
        """role -> physical channel or line."""
        out = {r: c.channel for r, c in self.analog.items()}
        out.update({a.role: a.channel for a in self.accelerometers})
        out.update({r: d.line for r, d in self.digital.items()})
        return out

    def extra_roles(self, structure=None) -> list[str]:
        """The recorded rows after ``RECORD_FIELDS``, as input roles: the load cell
        (``force``), then one accelerometer per sensor — in the structure's sensor order
        when a structure is given (see :meth:`check_structure`), else the map's."""
        roles = ["load_cell"] if "load_cell" in self.analog else []
        if structure is None:
            return roles + [a.role for a in self.accelerometers]
        return roles + [f"acc_{n}" for n in structure.sensor_names]

    def check_structure(self, structure, what: str = "the EMA") -> None:
        """The map measures what an EMA of ``structure`` needs: the load cell and one
        accelerometer per sensor of the structure, and no other sensor.

        Raises
        ------
        ConfigError
            Naming the entry or the missing role.
        """
        names = list(structure.sensor_names)
        for a in self.accelerometers:
            if a.sensor not in names:
                raise ConfigError(f"{a.where} sensor = {a.sensor!r}: not a sensor of "
                                  f"structure {structure.name!r} (sensors: "
                                  f"{', '.join(names)})")
        have = {a.sensor for a in self.accelerometers}
        missing = [n for n in names if n not in have]
        if missing:
            raise ConfigError(f"{self.source}: [[daqmx.accelerometers]] has no entry for "
                              f"sensor(s) {', '.join(missing)} of structure "
                              f"{structure.name!r}: {what} needs one per sensor")
        if "load_cell" not in self.analog:
            raise ConfigError(f"{self.source}: [daqmx.load_cell] missing: {what} needs the "
                              "force into the structure")

    def check_devices(self, devices: dict[str, dict[str, Any]]) -> None:
        """Check the map against the devices the driver sees (before any task exists).

        Parameters
        ----------
        devices
            ``name -> {"product_type", "ai", "ao", "do", "di", "ai_ranges", "ao_ranges"}``
            (channel-name lists and ``(lo, hi)`` range lists), see
            :func:`hydromodal.rig.daqmx.driver.device_table`.

        Raises
        ------
        ConfigError
            Unknown device or channel, or a range the module does not offer.
        """
        where = f"{self.source}: [daqmx]"
        if self.watchdog_device not in devices:
            raise ConfigError(f"{where} watchdog_device = {self.watchdog_device!r}: no such "
                              f"device (seen: {', '.join(devices) or 'none'})")
        for role, c in self.analog.items():
            kind = _kind(role)
            at = f"{self.source}: [daqmx.{role}]"
            dev = _device_of(c.channel, devices, f"{at} channel")
            if c.channel not in dev[kind]:
                raise ConfigError(f"{at} channel = {c.channel!r}: not an {kind.upper()} "
                                  f"channel of {dev['product_type']} "
                                  f"(has {_span(dev[kind])})")
            rngs = dev[f"{kind}_ranges"]
            if not _fits(rngs, c.min_v, c.max_v):
                raise ConfigError(f"{at} min_v/max_v = [{c.min_v:g}, {c.max_v:g}] V: "
                                  f"not inside a range of {dev['product_type']} "
                                  f"({_ranges_text(rngs)})")
        for a in self.accelerometers:
            dev = _device_of(a.channel, devices, f"{a.where} channel")
            if a.channel not in dev["ai"]:
                raise ConfigError(f"{a.where} channel = {a.channel!r}: not an AI channel "
                                  f"of {dev['product_type']} (has {_span(dev['ai'])})")
            if a.iepe and "ACCELERATION_ACCELEROMETER_CURRENT_INPUT" not in \
                    dev.get("ai_meas_types", ()):
                raise ConfigError(f"{a.where} iepe_current_ma = {a.iepe_current_ma:g}: "
                                  f"{dev['product_type']} has no IEPE excitation (use an "
                                  "IEPE module such as the NI 9234, or an external "
                                  "conditioner with iepe_current_ma = 0)")
            rngs = dev["ai_ranges"]
            if not _fits(rngs, a.min_v, a.max_v):
                raise ConfigError(f"{a.where} range_g = {a.range_g:g}: the sensor's output "
                                  f"[{a.min_v:g}, {a.max_v:g}] V is not inside a range of "
                                  f"{dev['product_type']} ({_ranges_text(rngs)})")
        for role, d in self.digital.items():
            kind = _kind(role)
            at = f"{self.source}: [daqmx.{role}]"
            dev = _device_of(d.line, devices, f"{at} line")
            if d.line not in dev[kind]:
                raise ConfigError(f"{at} line = {d.line!r}: not a {kind.upper()} line "
                                  f"of {dev['product_type']} (has {_span(dev[kind])})")


def _fits(ranges, lo_v: float, hi_v: float) -> bool:
    """``[lo_v, hi_v]`` inside one of a module's ranges (any, when it lists none)."""
    return not ranges or any(lo <= lo_v + 1e-9 and hi_v <= hi + 1e-9 for lo, hi in ranges)


def _ranges_text(ranges) -> str:
    return ", ".join(f"[{lo:g}, {hi:g}]" for lo, hi in ranges)


def _span(names: list[str]) -> str:
    if not names:
        return "none"
    return names[0] if len(names) == 1 else f"{names[0]} .. {names[-1]}"


def _device_of(phys: str, devices: dict, where: str) -> dict:
    dev = phys.split("/", 1)[0]
    if dev not in devices:
        raise ConfigError(f"{where} = {phys!r}: no device {dev!r} (seen: "
                          f"{', '.join(devices) or 'none'})")
    return devices[dev]


def _kind(role: str) -> str:
    return ROLES[role][0]


def _accelerometers(entries: Any, source: str) -> tuple[Accelerometer, ...]:
    """Validate ``[[daqmx.accelerometers]]``."""
    top = f"{source}: [[daqmx.accelerometers]]"
    if not isinstance(entries, list) or not all(isinstance(e, dict) for e in entries):
        raise ConfigError(f"{top} must be a list of tables ([[daqmx.accelerometers]], "
                          "one per sensor)")
    out: list[Accelerometer] = []
    seen: dict[str, int] = {}
    for i, e in enumerate(entries, 1):
        where = f"{top} #{i}"
        for k in e:
            if k not in _ACCEL_KEYS:
                raise ConfigError(f"{where} unknown key {k!r} (known: "
                                  f"{', '.join(sorted(_ACCEL_KEYS))})")
        sensor = _str(e, "sensor", where)
        where = f"{where} (sensor {sensor!r})"
        if sensor in seen:
            raise ConfigError(f"{where} sensor = {sensor!r} is already entry "
                              f"#{seen[sensor]}: one channel per sensor")
        seen[sensor] = i
        if "sensitivity_mv_per_g" not in e:
            raise ConfigError(f"{where} sensitivity_mv_per_g: missing (the calibration "
                              "sheet's sensitivity, mV/g)")
        sens = _num(e, "sensitivity_mv_per_g", where, 0.0)
        if not 0.01 <= sens <= 100_000.0:
            raise ConfigError(f"{where} sensitivity_mv_per_g = {sens:g} breaks the limit "
                              "[0.01, 100000] mV/g")
        iepe = _num(e, "iepe_current_ma", where, 0.0)
        if iepe != 0.0 and not 0.5 <= iepe <= 20.0:
            raise ConfigError(f"{where} iepe_current_ma = {iepe:g} breaks the limit 0 "
                              "(external conditioner) or [0.5, 20] mA")
        rng = _num(e, "range_g", where, 5000.0 / sens)
        if not rng > 0.0:
            raise ConfigError(f"{where} range_g = {rng:g} must be above 0")
        term = _str(e, "terminal", where, "default").lower()
        if term not in TERMINALS:
            raise ConfigError(f"{where} terminal = {term!r}: use one of "
                              f"{', '.join(TERMINALS)}")
        pol = e.get("polarity", 1)
        if isinstance(pol, bool) or pol not in (1, -1):
            raise ConfigError(f"{where} polarity = {pol!r}: use 1 or -1")
        out.append(Accelerometer(i, sensor, _str(e, "channel", where), sens, iepe, rng, term,
                                 float(pol), source))
    return tuple(out)


def _num(tab: dict, key: str, where: str, default: float) -> float:
    v = tab.get(key, default)
    if isinstance(v, bool) or not isinstance(v, int | float):
        raise ConfigError(f"{where} {key} = {v!r} must be a number")
    v = float(v)
    if not math.isfinite(v):
        raise ConfigError(f"{where} {key} = {v!r} must be finite")
    return v


def _int(tab: dict, key: str, where: str, default: int, lo: int, hi: int) -> int:
    v = tab.get(key, default)
    if isinstance(v, bool) or not isinstance(v, int):
        raise ConfigError(f"{where} {key} = {v!r} must be an integer")
    if not lo <= v <= hi:
        raise ConfigError(f"{where} {key} = {v} breaks the limit [{lo}, {hi}]")
    return v


def _str(tab: dict, key: str, where: str, default: str | None = None) -> str:
    v = tab.get(key, default)
    if v is None:
        raise ConfigError(f"{where} {key}: missing")
    if not isinstance(v, str) or not v.strip():
        raise ConfigError(f"{where} {key} = {v!r} must be a non-empty string")
    return v.strip()


def _analog(key: str, val: dict, where: str, kind: str) -> AnalogChannel:
    """One ``[daqmx.<role>]`` analogue channel."""
    term = _str(val, "terminal", where, "default").lower()
    if term not in TERMINALS:
        raise ConfigError(f"{where} terminal = {term!r}: use one of "
                          f"{', '.join(TERMINALS)}")
    if kind == "ao" and "terminal" in val:
        raise ConfigError(f"{where} terminal: analogue outputs have none")
    lo = _num(val, "min_v", where, -10.0)
    hi = _num(val, "max_v", where, 10.0)
    if not lo < hi:
        raise ConfigError(f"{where} min_v = {lo:g} must be below max_v = {hi:g}")
    scale = _num(val, "scale", where, 1.0)
    if scale == 0.0:
        raise ConfigError(f"{where} scale = 0: must be non-zero (SI per volt; "
                          "negative reverses the polarity)")
    return AnalogChannel(key, _str(val, "channel", where), term, lo, hi, scale,
                         _num(val, "offset_v", where, 0.0), ROLES[key][3])


def _digital(key: str, val: dict, where: str, kind: str) -> DigitalLine:
    """One ``[daqmx.<role>]`` digital line."""
    lvl_key = "pressed_level" if kind == "di" else "active_level"
    other = "active_level" if kind == "di" else "pressed_level"
    if other in val:
        raise ConfigError(f"{where} {other}: a digital "
                          f"{'input' if kind == 'di' else 'output'} takes {lvl_key}")
    level = _str(val, lvl_key, where, "high").lower()
    if level not in ("high", "low"):
        raise ConfigError(f"{where} {lvl_key} = {level!r}: use high or low")
    return DigitalLine(key, _str(val, "line", where), level == "high")


def _roles(table: dict, source: str, top: str):
    """The role tables of ``[daqmx]``: ``(analog, digital)`` by role."""
    analog: dict[str, AnalogChannel] = {}
    digital: dict[str, DigitalLine] = {}
    for key, val in table.items():
        if key in _TOP_KEYS:
            continue
        if key == "exciters":
            raise ConfigError(f"{top} exciters: a map of several exciters; it runs as a "
                              "lockstep group on a structure with as many exciter points "
                              "(rig/daqmx/group_map.py), not as one exciter's rig")
        if key not in ROLES:
            raise ConfigError(f"{top} unknown key or role {key!r} (roles: "
                              f"{', '.join(ROLES)}; keys: {', '.join(sorted(_TOP_KEYS))})")
        where = f"{source}: [daqmx.{key}]"
        if not isinstance(val, dict):
            raise ConfigError(f"{where} must be a table")
        kind = _kind(key)
        allowed = _ANALOG_KEYS if kind in ("ai", "ao") else _DIGITAL_KEYS
        for k in val:
            if k not in allowed:
                raise ConfigError(f"{where} unknown key {k!r} (known: "
                                  f"{', '.join(sorted(allowed))})")
        if kind in ("ai", "ao"):
            analog[key] = _analog(key, val, where, kind)
        else:
            digital[key] = _digital(key, val, where, kind)
    return analog, digital


def _check_topology(analog: dict, digital: dict, topology: str, source: str) -> None:
    """Every role the topology needs is there, none it does not use."""
    for role, (_k, need_direct, need_outer, _) in ROLES.items():
        need = need_direct if topology == "direct" else need_outer
        if need and role not in analog and role not in digital:
            what = {"estop": "the hardware E-stop line is required",
                    "lvdt": "the position feedback is required"}.get(role, "required")
            raise ConfigError(f"{source}: [daqmx.{role}] missing: {what} with topology = "
                              f"{topology!r}")
    wrong = {"direct": ("reference", "interlock"), "outer": ("command", "manifold")}[topology]
    for role in wrong:
        if role in analog or role in digital:
            raise ConfigError(f"{source}: [daqmx.{role}] is not used with topology = "
                              f"{topology!r}")


def _check_one_role_per_line(analog: dict, digital: dict, accels, source: str) -> None:
    seen: dict[str, str] = {}
    for role, phys in [(f"[daqmx.{r}]", c.channel) for r, c in analog.items()] + \
            [(f"[[daqmx.accelerometers]] #{a.index} (sensor {a.sensor!r})", a.channel)
             for a in accels] + [(f"[daqmx.{r}]", d.line) for r, d in digital.items()]:
        key = phys.lower()
        if key in seen:
            raise ConfigError(f"{source}: {role} {phys!r} is already "
                              f"{seen[key]}: two roles on one line")
        seen[key] = role


def _check_lvdt_range(analog: dict, cfg, source: str) -> None:
    """The LVDT input range covers the conditioner's output range."""
    if cfg is None or "lvdt" not in analog:
        return
    lv, tr = analog["lvdt"], cfg.transducer
    if lv.min_v > tr.output_min_v or lv.max_v < tr.output_max_v:
        raise ConfigError(f"{source}: [daqmx.lvdt] min_v/max_v = [{lv.min_v:g}, "
                          f"{lv.max_v:g}] V must cover the conditioner's output "
                          f"[{tr.output_min_v:g}, {tr.output_max_v:g}] V "
                          "([transducer] output_min_v/output_max_v)")


def _timing(table: dict, top: str) -> tuple[float, float, float]:
    """``(watchdog_timeout_s, wait_timeout_s, sample_rate_hz)``, each in its range."""
    timeout = _num(table, "watchdog_timeout_s", top, 0.1)
    if not 0.001 <= timeout <= 10.0:
        raise ConfigError(f"{top} watchdog_timeout_s = {timeout:g} breaks the limit "
                          "[0.001, 10] s")
    wait = _num(table, "wait_timeout_s", top, 1.0)
    if not 0.001 <= wait <= 60.0:
        raise ConfigError(f"{top} wait_timeout_s = {wait:g} breaks the limit [0.001, 60] s")
    rate = _num(table, "sample_rate_hz", top, 0.0)
    if rate != 0.0 and not 100.0 <= rate <= 100_000.0:
        raise ConfigError(f"{top} sample_rate_hz = {rate:g} breaks the limit 0 or "
                          "[100, 100000] Hz")
    return timeout, wait, rate


def parse_channel_map(table: Any, source: str, cfg=None) -> ChannelMap:
    """Validate a ``[daqmx]`` table into a :class:`ChannelMap`.

    Parameters
    ----------
    table
        The parsed TOML table.
    source
        File name for the messages.
    cfg
        The rig configuration (optional): the LVDT input range must cover the
        conditioner's output range.

    Raises
    ------
    ConfigError
        Naming file, table and key.
    """
    top = f"{source}: [daqmx]"
    if not isinstance(table, dict):
        raise ConfigError(f"{top} must be a table")
    topology = _str(table, "topology", top, "direct")
    if topology not in TOPOLOGIES:
        raise ConfigError(f"{top} topology = {topology!r}: use one of {', '.join(TOPOLOGIES)}")
    analog, digital = _roles(table, source, top)
    _check_topology(analog, digital, topology, source)
    accels = _accelerometers(table.get("accelerometers", []), source)
    _check_one_role_per_line(analog, digital, accels, source)
    _check_lvdt_range(analog, cfg, source)
    wd_default = digital["manifold" if topology == "direct" else "interlock"].line \
        if ("manifold" in digital or "interlock" in digital) else ""
    wd_dev = _str(table, "watchdog_device", top, wd_default.split("/", 1)[0] or None)
    timeout, wait, rate = _timing(table, top)
    return ChannelMap(source, topology, wd_dev, timeout,
                      _int(table, "late_trip_count", top, 5, 1, 1000000), wait,
                      _int(table, "block_samples", top, 0, 0, 1000000),
                      _int(table, "buffer_blocks", top, 2, 1, 100), rate, analog, digital,
                      accels)


def read_daqmx_table(path: str | Path) -> dict | None:
    """The raw ``[daqmx]`` table of a rig TOML file (``None`` if it has none); a file
    that cannot be read or is not TOML is refused with its path."""
    p = Path(path)
    try:
        data = tomllib.loads(p.read_text(encoding="utf-8"))
    except OSError as exc:
        raise ConfigError(f"{p}: cannot read configuration ({exc.strerror})") from None
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise ConfigError(f"{p}: not valid TOML: {exc}") from None
    return data.get("daqmx")


def load_channel_map(path: str | Path, cfg=None) -> ChannelMap | None:
    """The ``[daqmx]`` table of a rig TOML file, validated; ``None`` if it has none."""
    table = read_daqmx_table(path)
    return None if table is None else parse_channel_map(table, str(Path(path)), cfg)
