"""A fake NI-DAQmx driver with the digital twin wired to its terminals (``--rig daqmx-twin``).

It stands exactly where the ``nidaqmx`` library calls go (NI's own unit tests replace the
library interpreter the same way): the backends receive a
:class:`~hydromodal.rig.daqmx.driver.Driver` whose ``Task``, ``System``, ``WatchdogTask``
and ``wait_for_next_sample_clock`` are the ones below, and run their real code path.

What it models
--------------
* **devices**: a catalogue of products (PCIe-6363 X Series; cDAQ-9178 with NI 9205, 9263,
  9472, 9234, 9421) with their channel and line names, voltage ranges, terminal
  configurations, sample modes (no hardware-timed single point on C Series), maximum
  rates and watchdog support; unknown channels, unsupported ranges, terminal
  configurations and timing are refused with the NI-DAQmx error code;
* **tasks**: channel creation, reservation of a line by one task, timing, start, stop,
  close, on-demand and hardware-timed single-point reads/writes and buffered
  (continuous) input/output without regeneration (an underflow is error -200290);
  outputs keep their last value after a task stops, as real ones do;
* **one clock and one start**: a timed AO follows the AI task (its sample clock or its
  start trigger, on the same device) and is started before it; anything else is refused
  (:meth:`FakeTask._check_sync`: NI-DAQmx's codes where NI-DAQmx refuses);
* **the sample clock**: hardware time advances one period per clock; the latched
  outputs are applied to the twin at each clock and the twin's sensors read back;
  run as fast as possible, or paced to the wall clock (``pace=True``: a host that
  misses a clock is late, and the clocks it missed still happen);
* **lateness and host stalls** (injected): ``late`` makes the next ``value`` (default 1)
  waits late (each missed clock still steps the twin); ``host-stall`` makes the
  hardware run ``value`` seconds (default 0.5 s) with nobody servicing it;
* **the watchdog timer**: expiry when hardware time passes the last reset by the
  timeout; the configured AO/DO expiration states are forced at that clock and the
  outputs stay locked (writes fail with -200678) until ``clear_expiration``;
* **the wiring**: each role of the channel map is a sensor or actuator of the twin;
  volts on the wire follow the map's scaling so that the backend recovers the twin's
  SI values; the E-stop line follows the twin's ``estop`` fault.  The load cell reads
  the actuator's force into what it stands on; given a ``structure``, the twin is the
  exciter on that structure and each accelerometer reads its sensor's acceleration
  (with the sensor's noise), else the load's.  An IEPE channel
  (``add_ai_accel_chan``) is refused by modules without IEPE and with an excitation
  current the module does not supply; its settings are kept in
  :attr:`FakeHardware.iepe`, its readings come back in the units asked for, clipped
  at the module's range.  The outer loop's external servo controller is a PD
  controller on the reference and LVDT volts.

What it cannot model: electrical noise, ADC quantisation and settling, cross-talk,
real driver latency and its jitter, DMA/FIFO timing, device-specific watchdog
restrictions (e.g. which modules accept AO expiration states), the IEPE's AC coupling
and settling, the sensors' own dynamics, or anything about the real C library.
Every call is appended to :attr:`FakeHardware.log` so that tests check the order.
"""

from __future__ import annotations

import math
import time
import warnings
from collections import deque, namedtuple
from enum import Enum
from types import SimpleNamespace
from typing import Any

import numpy as np

from hydromodal.rig.daqmx import HW_FAULTS
from hydromodal.rig.daqmx.channels import Accelerometer, ChannelMap, G
from hydromodal.rig.daqmx.driver import Driver
from hydromodal.rig.daqmx.products import (
    coerced_rate,
    input_delay_s,
    product,
)


# ---- the constants the backends use (values as in nidaqmx.constants) -----------------
class TerminalConfiguration(Enum):
    RSE = 10083
    NRSE = 10078
    DIFF = 10106
    PSEUDO_DIFF = 12529
    DEFAULT = -1


class AcquisitionType(Enum):
    FINITE = 10178
    CONTINUOUS = 10123
    HW_TIMED_SINGLE_POINT = 12522


class LineGrouping(Enum):
    CHAN_PER_LINE = 0
    CHAN_FOR_ALL_LINES = 1


class Level(Enum):
    HIGH = 10192
    LOW = 10214


class WatchdogAOExpirState(Enum):
    VOLTAGE = 10322
    CURRENT = 10134
    NO_CHANGE = 10160


class RegenerationMode(Enum):
    ALLOW_REGENERATION = 10097
    DONT_ALLOW_REGENERATION = 10158


class VoltageUnits(Enum):
    VOLTS = 10348


class Edge(Enum):
    RISING = 10280
    FALLING = 10171


class AccelUnits(Enum):
    G = 10186
    METERS_PER_SECOND_SQUARED = 12470


class AccelSensitivityUnits(Enum):
    MILLIVOLTS_PER_G = 12509
    VOLTS_PER_G = 12510


class ExcitationSource(Enum):
    INTERNAL = 10200
    EXTERNAL = 10167
    NONE = 10230


class UsageTypeAI(Enum):
    VOLTAGE = 10322
    ACCELERATION_ACCELEROMETER_CURRENT_INPUT = 10356


class TaskMode(Enum):
    TASK_START = 0
    TASK_STOP = 1
    TASK_VERIFY = 2
    TASK_COMMIT = 3
    TASK_RESERVE = 4
    TASK_UNRESERVE = 5
    TASK_ABORT = 6


constants = SimpleNamespace(
    TerminalConfiguration=TerminalConfiguration, AcquisitionType=AcquisitionType,
    LineGrouping=LineGrouping, Level=Level, WatchdogAOExpirState=WatchdogAOExpirState,
    RegenerationMode=RegenerationMode, VoltageUnits=VoltageUnits, Edge=Edge,
    AccelUnits=AccelUnits, AccelSensitivityUnits=AccelSensitivityUnits,
    ExcitationSource=ExcitationSource, UsageTypeAI=UsageTypeAI, TaskMode=TaskMode)
AOExpirationState = namedtuple("AOExpirationState",
                               ["physical_channel", "expiration_state", "output_type"])
DOExpirationState = namedtuple("DOExpirationState", ["physical_channel", "expiration_state"])


class FakeDaqError(Exception):
    """Like ``nidaqmx.errors.DaqError``: a message and the NI-DAQmx error code."""

    def __init__(self, message: str, error_code: int, task_name: str = "") -> None:
        super().__init__(f"{message}\nStatus Code: {error_code}")
        self.error_code = error_code
        self.task_name = task_name


class FakeDaqWarning(Warning):
    """Like ``nidaqmx.errors.DaqWarning`` (a positive status code, sent through
    :func:`warnings.warn`): e.g. a late sample once late errors are warnings."""

    def __init__(self, message: str, error_code: int) -> None:
        super().__init__(f"{message}\nStatus Code: {error_code}")
        self.error_code = error_code


# NI-DAQmx error codes the fake raises (nidaqmx.error_codes.DAQmxErrors)
E_NO_CHAN = -200170  # PHYSICAL_CHAN_DOES_NOT_EXIST
E_BAD_VALUE = -200077  # INVALID_ATTRIBUTE_VALUE
E_NO_HWTSP = -200821  # HW_TIMED_SINGLE_POINT_NOT_SUPPORTED_AI
E_RESERVED = -50103  # resource reserved by another task
E_UNDERFLOW = -200290  # GEN_STOPPED_TO_PREVENT_REGEN_OF_OLD_SAMPLES
E_WD_EXPIRED = -200678  # WRITE_FAILED_BECAUSE_WATCHDOG_EXPIRED
E_NO_WD = -200662  # WATCHDOG_TIMER_NOT_SUPPORTED
E_MISSED = -209802  # WAIT_FOR_NEXT_SAMP_CLK_DETECTED_MISSED_SAMP_CLK
E_NOT_RUNNING = -200479  # operation needs a running task
E_TIMEOUT = -200284  # SAMPLES_NOT_YET_AVAILABLE
E_NO_MEAS = -200431  # PHYS_CHAN_MEAS_TYPE (measurement type not supported here)
E_ATTR = -200197  # ATTR_NOT_SUPPORTED
E_CHASSIS_WD = -201478  # CHASSIS_WATCHDOG_TIMER_EXPIRED
E_WD_RESERVE = -201477  # CANT_RESERVE_WATCHDOG_TASK_WHILE_OTHER_TASKS_RESERVED
E_MISSED_3 = -201027  # WAIT_FOR_NEXT_SAMPLE_CLOCK_OR_READ_DETECTED_3_OR_MORE_MISSED_...
E_READ_LATE = -200843  # READ_NOT_COMPLETE_BEFORE_3_SAMP_CLK_EDGES
E_ROUTE_TERM = -89120  # INVALID_ROUTING_SOURCE_TERMINAL_NAME_ROUTING
E_NO_ROUTE = -200395  # NO_COMMON_TRIG_LINE_FOR_TASK_ROUTE
E_TRIG_HWTSP = -200812  # TRIG_WHEN_AOHW_TIMED_SINGLE_PT_SAMP_MODE
#: the AI's terminals an output task may follow (its sample clock, its start trigger)
AI_TERMINALS = ("ai/SampleClock", "ai/StartTrigger")
#: volts of an IEPE sensor's bias step on the AC-coupled input when the excitation
#: comes on (it decays with the coupling's time constant, clipped at the range)
IEPE_BIAS_V = 10.0

_TERM = ("RSE", "NRSE", "DIFF")
#: product -> channels and capabilities
CATALOGUE: dict[str, dict[str, Any]] = {
    "PCIe-6363": {"ai": 32, "ao": 4, "do": [("port0", 32), ("port1", 8), ("port2", 8)],
                  "di": [("port0", 32), ("port1", 8), ("port2", 8)],
                  "ai_ranges": [(-0.1, 0.1), (-0.2, 0.2), (-0.5, 0.5), (-1, 1), (-2, 2),
                                (-5, 5), (-10, 10)],
                  "ao_ranges": [(-5, 5), (-10, 10)], "terminals": _TERM, "hwtsp": True,
                  "max_rate": 1.0e6, "watchdog": True},
    "cDAQ-9178": {"watchdog": True},
    "NI 9205": {"ai": 32, "ai_ranges": [(-0.2, 0.2), (-1, 1), (-5, 5), (-10, 10)],
                "terminals": _TERM, "max_rate": 250e3},
    "NI 9263": {"ao": 4, "ao_ranges": [(-10, 10)], "max_rate": 100e3},
    "NI 9472": {"do": [("port0", 8)]},
    "NI 9421": {"di": [("port0", 8)]},
    # IEPE: 2 mA from the module (or none), pseudo-differential, +/-5 V
    "NI 9234": {"ai": 4, "ai_ranges": [(-5, 5)], "terminals": ("PSEUDO_DIFF",),
                "max_rate": 51.2e3, "iepe_a": (0.002,)},
}
#: the devices a fresh fake system holds (both topologies; 16 IEPE channels in all)
DEFAULT_DEVICES = (("Dev1", "PCIe-6363"), ("cDAQ1", "cDAQ-9178"), ("cDAQ1Mod1", "NI 9205"),
                   ("cDAQ1Mod2", "NI 9263"), ("cDAQ1Mod3", "NI 9472"),
                   ("cDAQ1Mod4", "NI 9234"), ("cDAQ1Mod5", "NI 9421"),
                   ("cDAQ1Mod6", "NI 9234"), ("cDAQ1Mod7", "NI 9234"),
                   ("cDAQ1Mod8", "NI 9234"))


class FakeDevice:
    """One device of the fake system (the attributes ``nidaqmx.system.Device`` has).

    As on NI-DAQmx, the AI/AO range and sample-mode properties of a device without such
    channels (a chassis, a DIO module) are refused with -200197 (attribute not
    supported), not answered with an empty list."""

    _hw: FakeHardware | None = None

    def __init__(self, name: str, product: str) -> None:
        spec = CATALOGUE[product]
        self.name, self.product_type, self.spec = name, product, spec
        self.is_simulated = True
        ch = SimpleNamespace
        self.ai_physical_chans = [ch(name=f"{name}/ai{i}") for i in range(spec.get("ai", 0))]
        self.ao_physical_chans = [ch(name=f"{name}/ao{i}") for i in range(spec.get("ao", 0))]
        self.do_lines = [ch(name=f"{name}/{p}/line{i}") for p, n in spec.get("do", [])
                         for i in range(n)]
        self.di_lines = [ch(name=f"{name}/{p}/line{i}") for p, n in spec.get("di", [])
                         for i in range(n)]
        self._ai_rngs = [v for r in spec.get("ai_ranges", []) for v in r]
        self._ao_rngs = [v for r in spec.get("ao_ranges", []) for v in r]
        modes = [AcquisitionType.FINITE, AcquisitionType.CONTINUOUS]
        if spec.get("hwtsp"):
            modes.append(AcquisitionType.HW_TIMED_SINGLE_POINT)
        self._modes = modes
        self._meas = [UsageTypeAI.VOLTAGE] + (
            [UsageTypeAI.ACCELERATION_ACCELEROMETER_CURRENT_INPUT] if spec.get("iepe_a")
            else [])
        self.hw: FakeHardware | None = None
        self.resets = 0

    def _need(self, kind: str, what: str) -> None:
        if not getattr(self, f"{kind}_physical_chans"):
            raise FakeDaqError(f"Specified property is not supported by the device or is "
                               f"not applicable to the task: {what} ({self.name}, "
                               f"{self.product_type})", E_ATTR)

    @property
    def ai_voltage_rngs(self):
        self._need("ai", "AI.VoltageRngs")
        return list(self._ai_rngs)

    @property
    def ao_voltage_rngs(self):
        self._need("ao", "AO.VoltageRngs")
        return list(self._ao_rngs)

    @property
    def ai_samp_modes(self):
        self._need("ai", "AI.SampModes")
        return list(self._modes)

    @property
    def ao_samp_modes(self):
        self._need("ao", "AO.SampModes")
        return list(self._modes)

    @property
    def ai_meas_types(self):
        self._need("ai", "AI.SupportedMeasTypes")
        return list(self._meas)

    def reset_device(self) -> None:
        """``Device.reset_device``: aborts its (and its modules') tasks, outputs to their
        power-up state (0 V, low), a chassis watchdog expiry cleared."""
        self.resets += 1
        if self.hw is not None:
            self.hw.reset(self.name)


class FakeHardware:
    """The fake devices, their outputs, the sample clock and the twin behind the wiring.

    Parameters
    ----------
    cfg
        Rig configuration (the twin's plant, and the outer loop's external controller).
    chmap
        The channel map: it is also the wiring of the twin to the terminals.
    model, faults
        Passed to the twin (``SimulatedRig``); hardware faults (:data:`HW_FAULTS`) go
        to :meth:`inject`.
    devices
        ``(name, product)`` pairs (:data:`DEFAULT_DEVICES`).
    pace
        Pace the sample clock to the wall clock (lateness then comes from the host).
    structure
        Stand the twin's exciter on this structure (``SimulatedRig(structure=)``): the
        load cell and the accelerometers of the map read its force and its sensors.
    clock
        ``"samples"`` (default): hardware time advances only when the host waits or
        reads (fast, deterministic).  ``"wall"``: as on a device, the sample clock of the
        buffered streams runs on ``perf_counter`` from the AI start (the AO drains its
        queue and underflows whether the host reads or not), the watchdog timer counts
        wall-clock seconds from its start/reset (also while tasks are being created),
        and hardware-timed single point is paced (``pace``).
    commit_s
        Wall-clock seconds each task's commit takes (explicit, or implied by its start):
        creating tasks on a real cDAQ takes tens of milliseconds each.
    """

    def __init__(self, cfg, chmap: ChannelMap, model: str = "nonlinear", faults=(),
                 devices=DEFAULT_DEVICES, pace: bool = False, structure=None,
                 clock: str = "samples", commit_s: float = 0.0) -> None:
        from hydromodal.rig.simulated import SimulatedRig

        self._init_bus(cfg, chmap, (chmap,), devices, pace, clock, commit_s)
        twin_faults = [f for f in faults if f[0] not in HW_FAULTS]
        self.twin = SimulatedRig(cfg, model, twin_faults, structure=structure)
        self.structure = structure
        # the wiring: physical input -> role and its channel-map entry
        self._wire.update({c.channel: (r, c) for r, c in chmap.analog.items()})
        self._wire_structure(chmap, structure)
        self._noise_rng = np.random.default_rng(cfg.simulated_rig.seed + 1)
        self.m = self.twin.read()
        self._sense()
        self._x_prev = [self.twin.position_m] * 2
        self._init_delays(faults)

    def _init_bus(self, cfg, chmap: ChannelMap, maps, devices, pace: bool, clock: str,
                  commit_s: float) -> None:
        """The devices, their outputs (every map's), the clock, the watchdogs: what does
        not depend on the twin behind the terminals."""
        if clock not in ("samples", "wall"):
            raise ValueError(f"clock {clock!r}: samples or wall")
        self.cfg, self.chmap = cfg, chmap
        self.wall = clock == "wall"
        self.pace = pace or self.wall
        self.commit_s = float(commit_s)
        self.devices = {n: FakeDevice(n, p) for n, p in devices}
        for d in self.devices.values():
            d.hw = self
        #: IEPE channel settings as created: physical channel -> excitation, sensitivity
        self.iepe: dict[str, dict[str, Any]] = {}
        self._wire: dict[str, tuple[str, Any]] = {}
        self.rate = chmap.sample_rate_hz or cfg.controller.rate_hz
        self.dt = 1.0 / self.rate
        self.log: list[tuple] = []  #: every call but the per-sample reads/writes
        self.counts = {"read": 0, "write": 0, "wait": 0, "attr_queries": 0}
        self.outputs: dict[str, float] = {}  #: physical AO channel/DO line -> value
        for m in maps:
            for r, c in m.analog.items():
                if r in ("command", "reference"):
                    self.outputs[c.channel] = 0.0
            for d in m.digital.values():
                if d.role != "estop":
                    self.outputs[d.line] = 0.0
        self.reserved: dict[str, str] = {}
        self.k = 0  #: sample clocks since the clock started
        self.clock_running = False
        self._t_wall0 = 0.0
        self.watchdogs: list[FakeWatchdogTask] = []
        self.expirations: list[dict] = []  #: hardware time and outputs at each expiry
        self._late_pending = 0
        self._stalls: list[tuple[float, float]] = []
        self._lates: list[tuple[float, int]] = []
        self.ao_fifo: deque = deque()
        self.underflow = False
        self.ao_generated = 0  #: samples the buffered AO has generated
        self._ai_buffer: deque = deque()  #: wall clock: AI columns acquired, not yet read
        self._ai_task: FakeTask | None = None  #: the running buffered AI task
        self.locked_devices: set[str] = set()  #: chassis locked by a watchdog expiry
        self._ext = {"d": 0.0, "e_prev": 0.0}
        #: IEPE channel -> hardware sample index at which its excitation came on
        self._iepe_on: dict[str, int] = {}
        self._iepe_settled: set[str] = set()  #: excitation on, the bias step gone
        self.tasks: list[FakeTask] = []  #: every task created (for resets)

    def _wire_structure(self, chmap: ChannelMap, structure) -> None:
        """The accelerometers' wiring to the structure's sensors."""
        self._wire.update({a.channel: (a.role, a) for a in chmap.accelerometers})
        names = structure.sensor_names if structure is not None else []
        self._sensor = {a.channel: names.index(a.sensor) for a in chmap.accelerometers
                        if a.sensor in names}
        self._measure_structure = "load_cell" in chmap.analog or bool(chmap.accelerometers)
        self.acc = np.zeros(len(names))
        self.force_n = 0.0

    def _init_delays(self, faults) -> None:
        """The accelerometers' input delays (at the twin's state now), the hardware
        faults, the first compiled step off the wall clock."""
        chmap = self.chmap
        # delta-sigma input delay (NI 9234: 38.4 / fs + 3 us) of each accelerometer on
        # such a module, at the rate the module commits for the fake's clock
        self.input_delay_s: dict[str, float] = {}
        for a in chmap.accelerometers:
            dev = self.devices.get(a.channel.split("/", 1)[0])
            if dev is not None:
                d = input_delay_s(dev.product_type, coerced_rate(dev.product_type,
                                                                 self.rate))
                if d > 0.0:
                    self.input_delay_s[a.channel] = d
        depth = 2 + max([math.ceil(d / self.dt) for d in self.input_delay_s.values()],
                        default=0)
        self._history = {p: deque(maxlen=depth) for p in self.input_delay_s}
        for p, h in self._history.items():
            h.extend([self._acceleration(p)] * h.maxlen)
        for f in faults:
            if f[0] in HW_FAULTS:
                self.inject(*f)
        if self.wall:  # the twin's first step compiles: not on the wall clock of a test
            self.step()
            self.k = 0

    # ---- faults ---------------------------------------------------------------------
    def inject(self, kind: str, time_s: float, value: float | None = None) -> None:
        """``host-stall`` (value: seconds, default 0.5) or ``late`` (value: count)."""
        if kind == "host-stall":
            self._stalls.append((time_s, 0.5 if value is None else float(value)))
        elif kind == "late":
            self._lates.append((time_s, 1 if value is None else max(1, int(value))))
        else:
            self.twin.inject(kind, time_s, value)

    @property
    def time_s(self) -> float:
        """Hardware time [s] (sample clocks x period)."""
        return self.k * self.dt

    # ---- the wire -------------------------------------------------------------------
    def find_device(self, phys: str, kind: str) -> FakeDevice:
        dev = self.devices.get(phys.split("/", 1)[0])
        names = [] if dev is None else [c.name for c in getattr(dev, {
            "ai": "ai_physical_chans", "ao": "ao_physical_chans", "do": "do_lines",
            "di": "di_lines"}[kind])]
        if dev is None or phys not in names:
            raise FakeDaqError(f"Physical channel specified does not exist on this device: "
                               f"{phys}", E_NO_CHAN)
        return dev

    def _sense(self) -> None:
        """Load cell and accelerometers at the twin's state now (one clock)."""
        if not self._measure_structure:
            return
        t = self.twin
        if t.field_on:  # field conditions (issue 19): the twin's own measurement chain
            vals = t.structure_reading()
            self.force_n = vals[0]
            self.acc[:] = vals[1:]
            return
        self.force_n, self.acc[:] = t.structure_truth()  # the plant's modal accelerations
        if t.noise.size and t.noise.any():
            self.acc += t.noise * self._noise_rng.standard_normal(t.noise.size)

    def _role_of(self, phys: str) -> str | None:
        if phys in self._wire:
            return self._wire[phys][0]
        for r, d in self.chmap.digital.items():
            if d.line == phys:
                return r
        return None

    def _acceleration(self, phys: str) -> float:
        """The acceleration an accelerometer's sensor sees now [m/s^2]: its sensor on the
        structure, or (no structure) the load: d2x/dt2 of the twin's position."""
        k = self._sensor.get(phys)
        if k is not None:
            return float(self.acc[k])
        x0, x1 = self._x_prev
        return (self.twin.position_m - 2 * x1 + x0) / (self.dt * self.dt)

    def input_volts(self, phys: str) -> float:
        """What the twin puts on an analogue input terminal now [V]."""
        wire = self._wire.get(phys)
        if wire is None:
            return 0.0  # an unwired input
        role, c = wire
        if isinstance(c, Accelerometer):  # the sensor's output, polarity of its axis
            v = c.polarity * self._delayed_acceleration(phys) * c.volts_per_m_s2
            lo, hi = c.min_v, c.max_v
        else:
            m = self.m
            si = {"lvdt": m.lvdt_v, "supply_pressure": m.supply_pa,
                  "valve_current": m.valve_current_a, "load_cell": self.force_n}[role]
            v = c.to_volts(si)
            lo, hi = c.min_v, c.max_v
        return min(max(v, lo), hi) if math.isfinite(v) else v

    def input_accel(self, phys: str, kw: dict) -> float:
        """An IEPE channel's reading: the sensor's volts on the module's input (clipped at
        its range), scaled by the driver with the channel's sensitivity to its units."""
        plan = kw.get("_plan")
        if plan is None:  # once per channel: polarity, volts per g, range, units
            wire = self._wire.get(phys)
            pol = 0.0 if wire is None else (
                wire[1].polarity if isinstance(wire[1], Accelerometer) else 1.0)
            v_per_g = kw["sensitivity"] * (1e-3 if kw["sensitivity_units"] is
                                           AccelSensitivityUnits.MILLIVOLTS_PER_G else 1.0)
            unit = G if kw["units"] is AccelUnits.METERS_PER_SECOND_SQUARED else 1.0
            plan = kw["_plan"] = (pol, v_per_g / G, *kw["module_range_v"], unit / v_per_g)
        pol, v_per_a, lo, hi, back = plan
        a = pol * self._delayed_acceleration(phys) if pol else 0.0
        bias = self._iepe_bias(phys) if phys in self._iepe_on else 0.0
        return min(max(a * v_per_a + bias, lo), hi) * back

    def _delayed_acceleration(self, phys: str) -> float:
        """The acceleration as a delta-sigma module returns it: ``input_delay_s`` late
        (linear interpolation between the clocks; its error at 10 Hz and 5 kS/s is
        below 1e-5 of the amplitude)."""
        h = self._history.get(phys)
        if h is None:
            return self._acceleration(phys)
        d = self.input_delay_s[phys] / self.dt
        i = int(d)
        f = d - i
        x0 = h[-1 - i]
        return x0 + f * (h[-2 - i] - x0)

    def _iepe_bias(self, phys: str) -> float:
        """What is left of the IEPE bias step on an AC-coupled input [V]: it decays with
        the coupling's time constant from the clock at which the excitation came on
        (hardware time; on-demand reads of an untimed task see none)."""
        k_on = self._iepe_on.get(phys)
        if k_on is None:
            return 0.0
        p = product(self.devices[phys.split("/", 1)[0]].product_type)
        if p is None or not p.iepe_ac_cutoff_hz:
            return 0.0
        x = (self.k - k_on) * self.dt * 2.0 * math.pi * p.iepe_ac_cutoff_hz
        if x > 40.0:  # e^-40 of the bias: nothing left; not asked again
            del self._iepe_on[phys]
            self._iepe_settled.add(phys)
            return 0.0
        return IEPE_BIAS_V * math.exp(-x)

    def input_line(self, phys: str) -> bool:
        """Digital input level (True = high)."""
        d = self.chmap.digital.get(self._role_of(phys) or "")
        if d is None or d.role != "estop":
            return False
        pressed = bool(self.m.estop_pressed)
        return pressed == d.level_high

    def _output_si(self, role: str) -> float:
        c = self.chmap.analog.get(role)
        return 0.0 if c is None else c.to_si(self.outputs.get(c.channel, 0.0))

    def _output_on(self, role: str) -> bool:
        d = self.chmap.digital.get(role)
        return False if d is None else (self.outputs.get(d.line, 0.0) > 0.5) == d.level_high

    def _external_controller(self) -> float:
        """The outer loop's servo controller: PD on reference and LVDT volts [V]."""
        if not self._output_on("interlock") or (
                "amp_enable" in self.chmap.digital and not self._output_on("amp_enable")):
            self._ext["d"] = 0.0
            return 0.0
        c = self.cfg.controller
        e = self._output_si("reference") - self.m.lvdt_v
        tf = c.td_s / c.derivative_filter_n
        a = self.dt / (tf + self.dt) if tf > 0 else 1.0
        de = (e - self._ext["e_prev"]) / self.dt
        self._ext["e_prev"] = e
        self._ext["d"] += a * (de - self._ext["d"])
        u = c.kp * (e + c.td_s * self._ext["d"])
        return min(max(u, self.cfg.daq.ao_min_v), self.cfg.daq.ao_max_v)

    # ---- the sample clock -------------------------------------------------------------
    def start_clock(self) -> None:
        if not self.clock_running:
            self.clock_running = True
            self._t_wall0 = time.perf_counter() - self.k * self.dt

    def step(self) -> None:
        """One sample clock: outputs to the twin, twin one period on, sensors read."""
        if self.chmap.topology == "outer":
            if self.ao_fifo:
                ch = self.chmap.analog["reference"].channel
                if not self._locked(ch):
                    self.outputs[ch] = self.ao_fifo.popleft()
                else:
                    self.ao_fifo.popleft()
            elif self.clock_running and self._buffered_ao:
                self.underflow = True  # reported on the AO task (its next write)
            u, man = self._external_controller(), self._output_on("interlock")
        else:
            u, man = self._output_si("command"), self._output_on("manifold")
            if "amp_enable" in self.chmap.digital and not self._output_on("amp_enable"):
                u = 0.0  # the amplifier is disabled (or the relay cuts the command)
        self._x_prev = [self._x_prev[1], self.twin.position_m]
        self.twin.write(u, man)
        self.k += 1
        self.m = self.twin.read()
        self._sense()
        for p, h in self._history.items():
            h.append(self._acceleration(p))
        if self.chmap.topology == "outer" and self.ao_fifo is not None and \
                self._buffered_ao and not self.underflow:
            self.ao_generated += 1
        if not self.wall:
            for wd in self.watchdogs:
                wd.check(self)

    _buffered_ao = False

    def chassis_of(self, phys: str) -> str:
        """The device that owns ``phys`` (a module's chassis, else the device)."""
        dev = phys.split("/", 1)[0]
        return dev.split("Mod", 1)[0] if "Mod" in dev else dev

    def _locked(self, phys: str) -> bool:
        return self.chassis_of(phys) in self.locked_devices or any(
            wd._expired and phys in wd.states for wd in self.watchdogs)

    def check_chassis(self, phys_list, name: str) -> None:
        """Any operation on a chassis locked by its expired watchdog is refused."""
        for p in phys_list:
            if self.chassis_of(p) in self.locked_devices:
                raise FakeDaqError(f"The chassis watchdog timer expired: reset "
                                   f"{self.chassis_of(p)} (Device.reset_device) before any "
                                   "other operation", E_CHASSIS_WD, name)

    def poll(self) -> None:
        """Wall clock (``clock="wall"``): the watchdog timers and the buffered streams
        catch up with ``perf_counter`` (called at every driver call)."""
        if not self.wall:
            return
        now = time.perf_counter()
        for wd in list(self.watchdogs):
            wd.check_wall(self, now)
        t = self._ai_task
        if t is not None and t.running and self.clock_running:
            due = int((now - self._t_wall0) / self.dt)
            while self.k < due:
                self.step()
                self._ai_buffer.append(t._values_now())

    def reset(self, name: str) -> None:
        """``Device.reset_device`` of ``name``: tasks on it aborted, outputs to 0 V/low,
        its watchdog disarmed and a chassis lock released."""
        self.log.append(("reset_device", name))
        for t in self.tasks:
            if any(self.chassis_of(p) == name or p.split("/", 1)[0] == name
                   for _, p, _, _ in t.channels):
                t.running = t.committed = False
                for _, p, _, _ in t.channels:
                    self.reserved.pop(p, None)
                    self._iepe_on.pop(p, None)
                    self._iepe_settled.discard(p)
        for p in self.outputs:
            if self.chassis_of(p) == name or p.split("/", 1)[0] == name:
                self.outputs[p] = 0.0
        for wd in list(self.watchdogs):
            if wd.device == name:
                wd.running = wd._expired = False
                self.watchdogs.remove(wd)
        self.locked_devices.discard(name)
        self.ao_fifo.clear()
        self.underflow = False
        self._buffered_ao = False
        self._ai_task = None
        self.clock_running = False

    def stall_if_due(self) -> bool:
        """Run an injected host stall that is due: the hardware alone for its length."""
        t = self.time_s
        for s in list(self._stalls):
            if t >= s[0] - 0.5 * self.dt:
                self._stalls.remove(s)
                self.log.append(("host-stall", t, s[1]))
                for _ in range(max(1, round(s[1] / self.dt))):
                    self.step()
                return True
        return False

    def wait_for_next_sample_clock(self, task, timeout_s: float) -> bool:
        """The fake ``DAQmxWaitForNextSampleClock``: True when the host was late."""
        self.counts["wait"] += 1
        self.poll()
        task.missed = 0
        if not (task.running and task.mode is AcquisitionType.HW_TIMED_SINGLE_POINT):
            raise FakeDaqError("Wait for next sample clock needs a running hardware-timed "
                               "single-point task", E_NOT_RUNNING, task.name)
        if task.first_wait:
            task.first_wait = False
            return False
        t = self.time_s
        k0 = self.k
        if self.stall_if_due():
            self.step()
            task.missed = self.k - k0 - 1
            return True
        for lt in list(self._lates):
            if t >= lt[0] - 0.5 * self.dt:
                self._lates.remove(lt)
                self._late_pending += lt[1]
        if self._late_pending > 0:
            self._late_pending -= 1
            self.step()  # the clock the host missed
            self.step()
            task.missed = 1
            return True
        if self.pace:
            due = self._t_wall0 + (self.k + 1) * self.dt
            now = time.perf_counter()
            if now > due + self.dt:  # at least one clock missed
                while self._t_wall0 + (self.k + 1) * self.dt <= now:
                    self.step()
                task.missed = max(self.k - k0 - 1, 1)
                return True
            while True:  # as the driver's wait does, let other threads run meanwhile
                left = due - time.perf_counter()
                if left <= 0:
                    break
                time.sleep(left - 3e-4 if left > 1e-3 else 0)
        self.step()
        return False


class _Channels:
    def __init__(self, task: FakeTask, kind: str) -> None:
        self.task, self.kind = task, kind

    def _add(self, phys: str, name: str, **kw) -> None:
        t, hw = self.task, self.task.hw
        for p in [x.strip() for x in phys.split(",") if x.strip()]:
            dev = hw.find_device(p, self.kind)
            if self.kind in ("ai", "ao"):
                lo, hi = kw["min_val"], kw["max_val"]
                rngs = dev.spec.get(f"{self.kind}_ranges", [])
                if not any(a <= lo + 1e-9 and hi <= b + 1e-9 for a, b in rngs):
                    raise FakeDaqError(f"Requested range [{lo}, {hi}] V not supported by "
                                       f"{dev.product_type} ({p})", E_BAD_VALUE, t.name)
            term = kw.get("terminal_config")
            if term is not None and term is not TerminalConfiguration.DEFAULT \
                    and term.name not in dev.spec.get("terminals", ()):
                raise FakeDaqError(f"Terminal configuration {term.name} not supported by "
                                   f"{dev.product_type} ({p})", E_BAD_VALUE, t.name)
            t.channels.append((self.kind, p, name, kw))
        hw.log.append(("add_chan", t.name, self.kind, phys))


class _AIChannels(_Channels):
    def add_ai_voltage_chan(self, physical_channel, name_to_assign_to_channel="",
                            terminal_config=TerminalConfiguration.DEFAULT, min_val=-5.0,
                            max_val=5.0, units=VoltageUnits.VOLTS, custom_scale_name=""):
        self._add(physical_channel, name_to_assign_to_channel,
                  terminal_config=terminal_config, min_val=min_val, max_val=max_val)

    def add_ai_accel_chan(self, physical_channel, name_to_assign_to_channel="",
                          terminal_config=TerminalConfiguration.DEFAULT, min_val=-5.0,
                          max_val=5.0, units=AccelUnits.G, sensitivity=1000.0,
                          sensitivity_units=AccelSensitivityUnits.MILLIVOLTS_PER_G,
                          current_excit_source=ExcitationSource.INTERNAL,
                          current_excit_val=0.004, custom_scale_name=""):
        """An accelerometer channel (IEPE when the excitation is internal)."""
        t, hw = self.task, self.task.hw
        v_per_g = sensitivity * (1e-3 if sensitivity_units is
                                 AccelSensitivityUnits.MILLIVOLTS_PER_G else 1.0)
        if not v_per_g > 0:
            raise FakeDaqError(f"sensitivity {sensitivity} must be above 0", E_BAD_VALUE,
                               t.name)
        to_g = 1.0 / G if units is AccelUnits.METERS_PER_SECOND_SQUARED else 1.0
        for p in [x.strip() for x in physical_channel.split(",") if x.strip()]:
            dev = hw.find_device(p, "ai")
            if UsageTypeAI.ACCELERATION_ACCELEROMETER_CURRENT_INPUT not in dev.ai_meas_types:
                raise FakeDaqError(f"Measurement type not supported by {dev.product_type} "
                                   f"({p}): acceleration with an accelerometer", E_NO_MEAS,
                                   t.name)
            if current_excit_source is ExcitationSource.INTERNAL and not any(
                    abs(current_excit_val - a) < 1e-9 for a in dev.spec.get("iepe_a", ())):
                raise FakeDaqError(f"Excitation current {current_excit_val} A not supported "
                                   f"by {dev.product_type} ({p}; offers "
                                   f"{dev.spec.get('iepe_a', ())} A)", E_BAD_VALUE, t.name)
            rngs = dev.spec.get("ai_ranges", [])
            lo, hi = min_val * to_g * v_per_g, max_val * to_g * v_per_g  # volts
            rng = next(((a, b) for a, b in rngs if a <= lo + 1e-9 and hi <= b + 1e-9), None)
            if rng is None:
                raise FakeDaqError(f"Requested range [{min_val}, {max_val}] {units.name} "
                                   f"({lo:g}..{hi:g} V) not supported by {dev.product_type} "
                                   f"({p})", E_BAD_VALUE, t.name)
            if terminal_config is not TerminalConfiguration.DEFAULT and \
                    terminal_config.name not in dev.spec.get("terminals", ()):
                raise FakeDaqError(f"Terminal configuration {terminal_config.name} not "
                                   f"supported by {dev.product_type} ({p})", E_BAD_VALUE,
                                   t.name)
            kw = {"accel": True, "units": units, "sensitivity": sensitivity,
                  "sensitivity_units": sensitivity_units, "module_range_v": rng,
                  "min_val": min_val, "max_val": max_val}
            t.channels.append(("ai", p, name_to_assign_to_channel, kw))
            hw.iepe[p] = {"excitation_source": current_excit_source.name,
                          "current_a": current_excit_val, "sensitivity": sensitivity,
                          "sensitivity_units": sensitivity_units.name, "units": units.name,
                          "terminal": terminal_config.name, "min_val": min_val,
                          "max_val": max_val}
        hw.log.append(("add_chan", t.name, "ai-accel", physical_channel))


class _AOChannels(_Channels):
    def add_ao_voltage_chan(self, physical_channel, name_to_assign_to_channel="",
                            min_val=-10.0, max_val=10.0, units=VoltageUnits.VOLTS,
                            custom_scale_name=""):
        self._add(physical_channel, name_to_assign_to_channel, min_val=min_val,
                  max_val=max_val)


class _DOChannels(_Channels):
    def add_do_chan(self, lines, name_to_assign_to_lines="",
                    line_grouping=LineGrouping.CHAN_FOR_ALL_LINES):
        self._add(lines, name_to_assign_to_lines)


class _DIChannels(_Channels):
    def add_di_chan(self, lines, name_to_assign_to_lines="",
                    line_grouping=LineGrouping.CHAN_FOR_ALL_LINES):
        self._add(lines, name_to_assign_to_lines)


class _Timing:
    def __init__(self, task: FakeTask) -> None:
        self.task = task

    def cfg_samp_clk_timing(self, rate, source="", active_edge=Edge.RISING,
                            sample_mode=AcquisitionType.FINITE, samps_per_chan=1000):
        """Timing as NI-DAQmx takes it: a delta-sigma module's rate is coerced to its
        next rate at or above the request (NI 9234: 51.2 kS/s / n), read back through
        :attr:`samp_clk_rate`."""
        t, hw = self.task, self.task.hw
        committed = float(rate)
        for kind, p, _, _ in t.channels:
            dev = hw.find_device(p, kind)
            if sample_mode is AcquisitionType.HW_TIMED_SINGLE_POINT and \
                    not dev.spec.get("hwtsp"):
                raise FakeDaqError(f"Hardware-timed single-point sample mode is not "
                                   f"supported by {dev.product_type} ({p})", E_NO_HWTSP,
                                   t.name)
            if rate > dev.spec.get("max_rate", 1e7):
                raise FakeDaqError(f"Sample clock rate {rate:g} above the maximum of "
                                   f"{dev.product_type}", E_BAD_VALUE, t.name)
            committed = max(committed, coerced_rate(dev.product_type, rate))
        t.mode, t.rate, t.buffer = sample_mode, committed, samps_per_chan
        t.clock_source = source
        hw.log.append(("timing", t.name, sample_mode.name, rate, source))

    @property
    def samp_clk_rate(self) -> float:
        """The committed sample-clock rate [S/s] (after coercion)."""
        return self.task.rate


class _Stream:
    def __init__(self, task: FakeTask) -> None:
        self.task = task
        self.regen_mode = RegenerationMode.ALLOW_REGENERATION

    @property
    def total_samp_per_chan_acquired(self) -> int:
        self.task.hw.poll()
        return self.task.hw.k + 1 if self.task.running else 0

    @property
    def total_samp_per_chan_generated(self) -> int:
        """Buffered AO: samples generated so far."""
        self.task.hw.poll()
        return self.task.hw.ao_generated

    @property
    def num_chans(self) -> int:
        return len(self.task.channels)


class _StartTrigger:
    def __init__(self, task: FakeTask) -> None:
        self.task = task

    def cfg_dig_edge_start_trig(self, trigger_source, trigger_edge=Edge.RISING):
        self.task.start_trigger = trigger_source
        self.task.hw.log.append(("start_trigger", self.task.name, trigger_source))


class FakeTask:
    """The subset of ``nidaqmx.Task`` the backends use.

    ``read``/``write`` count what ``nidaqmx.Task.read``/``write`` query of the channels
    on every call (``counts["attr_queries"]``: channel names, channel type, and each AI
    channel's measurement type); the stream readers and writers below do not.
    """

    _hw: FakeHardware | None = None  # set on the per-hardware subclass

    def __init__(self, new_task_name: str = "") -> None:
        self.hw = self._hw
        self.hw.poll()
        self.name = new_task_name or f"_unnamedTask<{len(self.hw.log)}>"
        self.channels: list[tuple] = []
        self.mode: AcquisitionType | None = None
        self.rate = 0.0
        self.buffer = 0
        self.running = False
        self.committed = False
        self.closed = False
        self.first_wait = True
        self.missed = 0  #: sample clocks the last wait found missed
        self.late_warnings = False  #: ConvertLateErrorsToWarnings
        self.clock_source = ""  #: the sample clock's source terminal ("": its own)
        self.start_trigger = ""  #: the digital start trigger's source ("": none)
        self.ai_channels, self.ao_channels = _AIChannels(self, "ai"), _AOChannels(self, "ao")
        self.do_channels, self.di_channels = _DOChannels(self, "do"), _DIChannels(self, "di")
        self.timing = _Timing(self)
        self.in_stream = self.out_stream = _Stream(self)
        self.triggers = SimpleNamespace(start_trigger=_StartTrigger(self))
        self.hw.tasks.append(self)
        self.hw.log.append(("task", self.name))

    @property
    def channel_names(self) -> list[str]:
        return [c[2] or c[1] for c in self.channels]

    def _phys(self) -> list[str]:
        return [c[1] for c in self.channels]

    def control(self, action) -> None:
        """``Task.control``: TASK_VERIFY checks, TASK_COMMIT reserves and programs the
        hardware (``commit_s`` of wall time)."""
        self.hw.poll()
        if action is TaskMode.TASK_COMMIT:
            self._commit()
        elif action is TaskMode.TASK_VERIFY:
            self.hw.check_chassis(self._phys(), self.name)
            self._check_sync(starting=False)
        else:
            raise FakeDaqError(f"the fake models TASK_VERIFY and TASK_COMMIT only, not "
                               f"{action.name}", E_BAD_VALUE, self.name)
        self.hw.log.append(("control", self.name, action.name))

    def _commit(self) -> None:
        hw = self.hw
        hw.check_chassis(self._phys(), self.name)
        for p in self._phys():
            if hw.reserved.get(p, self.name) != self.name:
                raise FakeDaqError(f"{p} is reserved by task {hw.reserved[p]}", E_RESERVED,
                                   self.name)
        if self.committed:
            return
        if hw.commit_s > 0:
            time.sleep(hw.commit_s)
        for p in self._phys():
            hw.reserved[p] = self.name
        self.committed = True
        hw.poll()

    def _ai_running(self) -> bool:
        """A timed AI task runs: the one sample clock has started."""
        return any(t.running and t.mode is not None and not t.closed and
                   any(c[0] == "ai" for c in t.channels) for t in self.hw.tasks)

    def _check_sync(self, starting: bool) -> None:
        """One sample clock and one start for the inputs and the outputs, as the fake
        models a card or chassis (its one clock is the AI task's).

        A timed AO task follows the AI: its sample clock is the AI's
        (``/<dev>/ai/SampleClock``, hardware-timed single point) or its start trigger is
        the AI's (``/<dev>/ai/StartTrigger``, buffered), on the device or chassis of its
        channels, and it is started before the AI (armed).  As NI-DAQmx refuses: a
        terminal that is no device's (-89120), a route to another device (-200395), a
        start trigger on a hardware-timed single-point AO (-200812), at verifying and at
        starting.  The fake's own refusals (-200077), at starting: an AO on a clock of its
        own (NI-DAQmx would run it, unsynchronised with the inputs) or started after the
        AI (it would miss the start and its first clocks).
        """
        kinds = {c[0] for c in self.channels}
        if self.mode is None or "ao" not in kinds:
            return
        hw = self.hw
        if self.start_trigger and self.mode is AcquisitionType.HW_TIMED_SINGLE_POINT:
            raise FakeDaqError("Triggers are not supported for analog output tasks in "
                               "hardware-timed single-point sample mode", E_TRIG_HWTSP,
                               self.name)
        follows = []
        for term in (self.clock_source, self.start_trigger):
            if not term:
                continue
            dev, _, sig = term.strip("/").partition("/")
            if dev not in hw.devices or sig not in AI_TERMINALS:
                raise FakeDaqError(f"Source terminal to be routed could not be found on "
                                   f"the device: {term}", E_ROUTE_TERM, self.name)
            away = [p for p in self._phys() if hw.chassis_of(p) != dev]
            if away:
                raise FakeDaqError(f"No registered trigger lines could be found between "
                                   f"the devices in the route: {term} -> {away[0]}",
                                   E_NO_ROUTE, self.name)
            follows.append(term)
        if not starting:  # verified: the fake's own refusals come at the start
            return
        if not follows:
            raise FakeDaqError("the fake runs one sample clock, the AI task's: a timed AO "
                               "task takes the AI's sample clock (/<dev>/ai/SampleClock) or "
                               "its start trigger (/<dev>/ai/StartTrigger); on its own "
                               "clock NI-DAQmx would run it unsynchronised with the inputs",
                               E_BAD_VALUE, self.name)
        if self._ai_running():
            raise FakeDaqError(f"AO task started after the AI task it follows "
                               f"({', '.join(follows)}): it missed the start and the first "
                               "sample clocks (start the outputs first, the AI last)",
                               E_BAD_VALUE, self.name)

    def start(self) -> None:
        hw = self.hw
        hw.poll()
        self._check_sync(starting=True)
        self._commit()
        kinds = {c[0] for c in self.channels}
        if self.mode is not None and abs(self.rate - hw.rate) > 1e-9 * hw.rate:
            raise FakeDaqError(f"the fake runs one sample clock, at {hw.rate:g} Hz (the "
                               f"twin's rate), not {self.rate:g}", E_BAD_VALUE, self.name)
        self.running = True
        self.first_wait = True
        if self.mode is not None and kinds & {"ai"}:
            hw.start_clock()
            for _kind, p, _, kw in self.channels:
                if "accel" in kw and p not in hw._iepe_on and p not in hw._iepe_settled:
                    hw._iepe_on[p] = hw.k  # the excitation comes on
            if self.mode is AcquisitionType.CONTINUOUS:
                hw._ai_task = self
        if self.mode is AcquisitionType.CONTINUOUS and "ao" in kinds:
            hw._buffered_ao = True
        hw.log.append(("start", self.name))

    def stop(self) -> None:
        self.running = False
        if self.hw._ai_task is self:
            self.hw._ai_task = None
        self.hw.log.append(("stop", self.name))

    def close(self) -> None:
        if self.closed:
            return
        self.running = False
        if self.hw._ai_task is self:
            self.hw._ai_task = None
        self.closed = True
        self.committed = False
        for _, p, _, _ in self.channels:
            if self.hw.reserved.get(p) == self.name:
                del self.hw.reserved[p]
            self.hw._iepe_on.pop(p, None)
            self.hw._iepe_settled.discard(p)
        self.hw.log.append(("close", self.name))

    def is_task_done(self) -> bool:
        """Buffered AO: an underflow stopped the generation (raised, as NI-DAQmx does)."""
        self.hw.poll()
        self._check_underflow()
        return not self.running

    def __enter__(self) -> FakeTask:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def _values_now(self) -> list:
        hw = self.hw
        return [(hw.input_accel(p, kw) if "accel" in kw else hw.input_volts(p)) if k == "ai"
                else hw.input_line(p) for k, p, _, kw in self.channels]

    def _check_underflow(self) -> None:
        if self.hw.underflow and any(c[0] == "ao" for c in self.channels) and \
                self.mode is AcquisitionType.CONTINUOUS:
            raise FakeDaqError("Generation stopped to prevent regeneration of old samples "
                               "(AO underflow)", E_UNDERFLOW, self.name)

    def _late_status(self) -> None:
        """A read after a late wait: the late error (-209802; -201027 for three or more
        missed clocks), or its warning once late errors are converted."""
        missed, self.missed = self.missed, 0
        if not missed or self.mode is not AcquisitionType.HW_TIMED_SINGLE_POINT:
            return
        code = E_MISSED_3 if missed >= 3 else E_MISSED
        msg = f"DAQmx Read detected {missed} missed sample clock(s)"
        if self.late_warnings:
            warnings.warn(FakeDaqWarning(msg, -code), stacklevel=3)
        else:
            raise FakeDaqError(msg, code, self.name)

    def _read(self, n: int | None) -> list:
        """Per channel one value (``n`` None) or a list of ``n``."""
        hw = self.hw
        hw.counts["read"] += 1
        if self.closed:
            raise FakeDaqError("task closed", E_NOT_RUNNING, self.name)
        hw.check_chassis(self._phys(), self.name)
        if self.mode is AcquisitionType.CONTINUOUS and self.running:
            n = 1 if n is None else n
            cols = []
            if hw.wall:
                deadline = time.perf_counter() + 10.0
                while True:
                    hw.poll()
                    if len(hw._ai_buffer) >= n:
                        break
                    if time.perf_counter() > deadline:
                        raise FakeDaqError("samples not yet available", E_TIMEOUT,
                                           self.name)
                    time.sleep(max(0.0, (n - len(hw._ai_buffer)) * hw.dt * 0.9))
                cols = [hw._ai_buffer.popleft() for _ in range(n)]
            else:
                hw.stall_if_due()
                for _ in range(n):
                    hw.step()
                    cols.append(self._values_now())
            return [list(r) for r in zip(*cols, strict=True)] if cols else \
                [[] for _ in self.channels]
        self._late_status()
        vals = self._values_now()
        return vals if n is None else [[v] for v in vals]

    def read(self, number_of_samples_per_channel=None, timeout=10.0):
        self.hw.counts["attr_queries"] += 2 + sum(c[0] == "ai" for c in self.channels)
        vals = self._read(number_of_samples_per_channel)
        return vals if len(vals) > 1 else vals[0]

    def _write(self, vals: list) -> int:
        hw = self.hw
        hw.counts["write"] += 1
        hw.poll()
        if self.closed:
            raise FakeDaqError("task closed", E_NOT_RUNNING, self.name)
        chans = self._phys()
        hw.check_chassis(chans, self.name)
        if self.mode is AcquisitionType.CONTINUOUS:
            if self.out_stream.regen_mode is not RegenerationMode.DONT_ALLOW_REGENERATION:
                raise FakeDaqError("the fake models buffered output without regeneration "
                                   "only", E_BAD_VALUE, self.name)
            self._check_underflow()
            if any(hw._locked(p) for p in chans):
                raise FakeDaqError("Write failed because the watchdog timer expired",
                                   E_WD_EXPIRED, self.name)
            hw.ao_fifo.extend(float(v) for v in vals)
            return len(vals)
        if len(vals) != len(chans):
            raise FakeDaqError(f"{len(vals)} values for {len(chans)} channels", E_BAD_VALUE,
                               self.name)
        for p, v in zip(chans, vals, strict=True):
            if hw._locked(p):
                raise FakeDaqError("Write failed because the watchdog timer expired",
                                   E_WD_EXPIRED, self.name)
            if hw.outputs.get(p) != float(v):
                hw.log.append(("write", self.name, p, float(v)))  # changes only
            hw.outputs[p] = float(v)
        return 1

    def write(self, data, auto_start=None, timeout=10.0) -> int:
        self.hw.counts["attr_queries"] += 2
        if self.mode is AcquisitionType.CONTINUOUS:
            return self._write(list(data))
        return self._write(list(data) if isinstance(data, list | tuple) else [data])


# ---- nidaqmx.stream_readers / stream_writers: preallocated arrays, no attribute query --
class AnalogMultiChannelReader:
    """``nidaqmx.stream_readers.AnalogMultiChannelReader`` (the calls the backends use)."""

    def __init__(self, task_in_stream) -> None:
        self._task = task_in_stream.task
        self.verify_array_shape = True

    def read_one_sample(self, data, timeout=10):
        data[:] = self._task._read(None)

    def read_many_sample(self, data, number_of_samples_per_channel=-1, timeout=10.0):
        n = number_of_samples_per_channel
        data[:, :n] = np.asarray(self._task._read(n), float)
        return n


class AnalogSingleChannelWriter:
    """``nidaqmx.stream_writers.AnalogSingleChannelWriter``."""

    def __init__(self, task_out_stream, auto_start=None) -> None:
        self._task = task_out_stream.task
        self.verify_array_shape = True

    def write_one_sample(self, data, timeout=10):
        return self._task._write([data])

    def write_many_sample(self, data, timeout=10.0):
        return self._task._write(list(data))


class DigitalSingleChannelReader:
    """``nidaqmx.stream_readers.DigitalSingleChannelReader``."""

    def __init__(self, task_in_stream) -> None:
        self._task = task_in_stream.task
        self.verify_array_shape = True

    def read_one_sample_one_line(self, timeout=10):
        return bool(self._task._read(None)[0])

    def read_one_sample_multi_line(self, data, timeout=10):
        data[:] = bool(self._task._read(None)[0])


class AnalogMultiChannelWriter:
    """``nidaqmx.stream_writers.AnalogMultiChannelWriter``: one value per channel."""

    def __init__(self, task_out_stream, auto_start=None) -> None:
        self._task = task_out_stream.task
        self.verify_array_shape = True

    def write_one_sample(self, data, timeout=10):
        return self._task._write([float(v) for v in data])


class DigitalMultiChannelReader:
    """``nidaqmx.stream_readers.DigitalMultiChannelReader``: one line per channel."""

    def __init__(self, task_in_stream) -> None:
        self._task = task_in_stream.task
        self.verify_array_shape = True

    def read_one_sample_one_line(self, data, timeout=10):
        data[:] = [bool(v) for v in self._task._read(None)]


class DigitalSingleChannelWriter:
    """``nidaqmx.stream_writers.DigitalSingleChannelWriter``."""

    def __init__(self, task_out_stream, auto_start=None) -> None:
        self._task = task_out_stream.task
        self.verify_array_shape = True

    def write_one_sample_one_line(self, data, timeout=10):
        return self._task._write([float(bool(data))])


class FakeWatchdogTask:
    """The subset of ``nidaqmx.system.watchdog.WatchdogTask`` the backends use.

    As NI documents: an X Series watchdog sets DIO lines only (AO expiration states are
    refused, -200197); a cDAQ chassis watchdog cannot start while another task on the
    chassis is reserved (-201477), and after an expiry the chassis refuses every
    operation (-201478) until ``Device.reset_device``.  ``NO_CHANGE`` leaves an AO as it
    is, unlocked.  On the wall clock (``clock="wall"``) the timer counts seconds of
    ``perf_counter``, from its start or last reset.
    """

    _hw: FakeHardware | None = None

    def __init__(self, device_name: str, task_name: str = "", timeout: float = 10) -> None:
        hw = self.hw = self._hw
        hw.poll()
        dev = hw.devices.get(device_name)
        if dev is None or not dev.spec.get("watchdog"):
            raise FakeDaqError(f"Watchdog timer not supported by {device_name}", E_NO_WD)
        self.device, self.name, self.timeout = device_name, task_name or "watchdog", timeout
        self.product = product(dev.product_type)
        self.states: dict[str, float] = {}
        self.no_change: set[str] = set()
        self.running = False
        self._expired = False
        self.last_reset = 0.0
        self.last_reset_wall = 0.0
        hw.log.append(("watchdog", self.name, device_name, timeout))

    def _own(self, phys: str) -> None:
        dev = phys.split("/", 1)[0]
        if not (dev == self.device or dev.startswith(self.device + "Mod")):
            raise FakeDaqError(f"{phys} is not on the watchdog's device {self.device}",
                               E_BAD_VALUE, self.name)

    def cfg_watchdog_ao_expir_states(self, expiration_states) -> None:
        if self.product is not None and not self.product.watchdog_ao:
            raise FakeDaqError(f"Specified property is not supported by the device: AO "
                               f"expiration states ({self.device}, {self.product.family}: "
                               "the watchdog sets DIO and PFI lines only)", E_ATTR,
                               self.name)
        for e in expiration_states:
            self._own(e.physical_channel)
            self.hw.find_device(e.physical_channel, "ao")
            if e.output_type is WatchdogAOExpirState.NO_CHANGE:
                self.no_change.add(e.physical_channel)
            else:
                self.states[e.physical_channel] = float(e.expiration_state)
        self.hw.log.append(("watchdog_ao_states", self.name,
                            tuple(e.physical_channel for e in expiration_states)))

    def cfg_watchdog_do_expir_states(self, expiration_states) -> None:
        for e in expiration_states:
            self._own(e.physical_channel)
            self.hw.find_device(e.physical_channel, "do")
            self.states[e.physical_channel] = 1.0 if e.expiration_state is Level.HIGH else 0.0
        self.hw.log.append(("watchdog_do_states", self.name,
                            tuple(e.physical_channel for e in expiration_states)))

    def start(self) -> None:
        hw = self.hw
        hw.poll()
        hw.check_chassis([self.device + "/x"], self.name)
        if self.product is not None and self.product.locks_on_expiry:
            busy = sorted({hw.reserved[p] for p in hw.reserved
                           if hw.chassis_of(p) == self.device})
            if busy:
                raise FakeDaqError(f"The watchdog task cannot be reserved while other tasks "
                                   f"on {self.device} are reserved ({', '.join(busy)})",
                                   E_WD_RESERVE, self.name)
        self.running = True
        self.last_reset = hw.time_s
        self.last_reset_wall = time.perf_counter()
        hw.watchdogs.append(self)
        hw.log.append(("start", self.name))

    def reset_timer(self) -> None:
        self.hw.poll()  # an expiry that already happened stays
        self.last_reset = self.hw.time_s
        self.last_reset_wall = time.perf_counter()

    @property
    def expired(self) -> bool:
        self.hw.poll()
        return self._expired

    def clear_expiration(self) -> None:
        if self._expired and self.product is not None and self.product.locks_on_expiry:
            raise FakeDaqError(f"The chassis watchdog timer expired: {self.device} must be "
                               "reset (Device.reset_device)", E_CHASSIS_WD, self.name)
        self._expired = False
        self.last_reset = self.hw.time_s
        self.last_reset_wall = time.perf_counter()
        self.hw.log.append(("clear_expiration", self.name))

    def _expire(self, hw: FakeHardware) -> None:
        self._expired = True
        for p, v in self.states.items():
            hw.outputs[p] = v
        if self.product is not None and self.product.locks_on_expiry:
            hw.locked_devices.add(self.device)
        hw.expirations.append({"time_s": hw.time_s, "last_reset_s": self.last_reset,
                               "outputs": dict(hw.outputs), "wall": hw.wall})
        hw.log.append(("watchdog_expired", self.name, hw.time_s))

    def check(self, hw: FakeHardware) -> None:
        """At each sample clock: expire when the timer ran out."""
        if self.running and not self._expired and \
                hw.time_s - self.last_reset > self.timeout + 1e-12:
            self._expire(hw)

    def check_wall(self, hw: FakeHardware, now: float) -> None:
        """Wall clock: expire when ``timeout`` seconds passed since the last reset."""
        if self.running and not self._expired and now - self.last_reset_wall > self.timeout:
            self._expire(hw)

    def stop(self) -> None:
        self.running = False
        self.hw.log.append(("stop", self.name))

    def close(self) -> None:
        self.running = False
        if self in self.hw.watchdogs:
            self.hw.watchdogs.remove(self)
        self.hw.log.append(("close", self.name))


def convert_late_errors_to_warnings(task) -> None:
    """The fake ``DAQmxSetRealTimeConvLateErrorsToWarnings(task, True)``."""
    task.late_warnings = True
    task.hw.log.append(("late_to_warnings", task.name))


def fake_driver(hw: FakeHardware) -> Driver:
    """A :class:`Driver` whose calls land on ``hw``."""
    task_cls = type("Task", (FakeTask,), {"_hw": hw})
    wd_cls = type("WatchdogTask", (FakeWatchdogTask,), {"_hw": hw})
    system = SimpleNamespace(local=lambda: SimpleNamespace(
        devices=list(hw.devices.values()), driver_version="fake (hydromodal daqmx-twin)"))

    def device(name: str) -> FakeDevice:
        if name not in hw.devices:
            raise FakeDaqError(f"Device cannot be accessed: {name}", -200220)
        return hw.devices[name]

    return Driver("fake NI-DAQmx (daqmx-twin)", task_cls, system, wd_cls, AOExpirationState,
                  DOExpirationState, constants, FakeDaqError, hw.wait_for_next_sample_clock,
                  Device=device, AnalogMultiChannelReader=AnalogMultiChannelReader,
                  AnalogSingleChannelWriter=AnalogSingleChannelWriter,
                  DigitalSingleChannelReader=DigitalSingleChannelReader,
                  DigitalSingleChannelWriter=DigitalSingleChannelWriter,
                  AnalogMultiChannelWriter=AnalogMultiChannelWriter,
                  DigitalMultiChannelReader=DigitalMultiChannelReader,
                  convert_late_errors_to_warnings=convert_late_errors_to_warnings,
                  DaqWarning=FakeDaqWarning)
