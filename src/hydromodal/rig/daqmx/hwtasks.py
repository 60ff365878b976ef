"""The NI-DAQmx tasks of both backends: creation order, the watchdog, safe shutdown.

Order on opening (:meth:`HardwareTasks.open_direct`, :meth:`~HardwareTasks.open_outer`):

1. the **watchdog task is created** and its expiration states configured
   (:mod:`.guard`: what the watchdog device can force), not started;
2. every I/O task is **created and verified** (channels, timing) and the **committed
   sample-clock rates are read back**: a rate the modules coerced (an NI 9234 runs at
   51.2 kS/s / n) or AI and AO on different rates is refused before anything runs;
3. the **watchdog starts** (a cDAQ chassis refuses it once another task is reserved),
   then each task is **committed** — the slow part, tens of ms each on a cDAQ — with the
   watchdog timer reset after each, so no step of the opening lasts a timeout;
4. the digital output starts and is written off, the E-stop input, the analogue output
   (0 V / the queued hold) and the analogue input last (its start starts the clock the
   outputs follow; the outer loop's streams start at its first block,
   :meth:`HardwareTasks.start_streams`).

The per-sample and per-block calls go through NI's stream readers and writers on
preallocated arrays (``nidaqmx.stream_readers``/``stream_writers``): ``Task.read`` and
``Task.write`` query the channels' attributes on every call.

On closing: AO 0 V and DO off are written first, then every task is stopped and
closed, the watchdog last; a failure — or a Ctrl-C — in one step never skips the next
(:meth:`HardwareTasks.close`, :meth:`~HardwareTasks.write_safe`; the interrupt is raised
again once every step ran).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from hydromodal.errors import RigError
from hydromodal.rig.daqmx.channels import Accelerometer, ChannelMap, G
from hydromodal.rig.daqmx.driver import Driver
from hydromodal.rig.daqmx.guard import Guard

_TERM = {"diff": "DIFF", "rse": "RSE", "nrse": "NRSE", "pseudo_diff": "PSEUDO_DIFF",
         "default": "DEFAULT"}


def add_inputs(ni: Driver, task, chmap: ChannelMap) -> None:
    """Every analogue input of the map on ``task``, in :meth:`ChannelMap.ai` order.

    Roles and accelerometers behind an external conditioner are voltage channels; an IEPE
    accelerometer is an ``add_ai_accel_chan`` channel with the module's constant-current
    excitation (``ExcitationSource.INTERNAL``, ``iepe_current_ma``), its sensitivity in
    mV/g and the values in m/s^2.
    """
    for ch in chmap.ai():
        add_input(ni, task, ch, ch.role)


def add_input(ni: Driver, task, ch, name: str) -> None:
    """One analogue input ``ch`` (a map entry) on ``task``, named ``name`` (see
    :func:`add_inputs`)."""
    c = ni.constants
    term = getattr(c.TerminalConfiguration, _TERM[ch.terminal])
    if isinstance(ch, Accelerometer) and ch.iepe:
        task.ai_channels.add_ai_accel_chan(
            ch.channel, name, terminal_config=term, min_val=-ch.range_g * G,
            max_val=ch.range_g * G, units=c.AccelUnits.METERS_PER_SECOND_SQUARED,
            sensitivity=ch.sensitivity_mv_per_g,
            sensitivity_units=c.AccelSensitivityUnits.MILLIVOLTS_PER_G,
            current_excit_source=c.ExcitationSource.INTERNAL,
            current_excit_val=ch.iepe_current_ma * 1e-3)
    else:
        task.ai_channels.add_ai_voltage_chan(ch.channel, name, terminal_config=term,
                                             min_val=ch.min_v, max_val=ch.max_v)


class HardwareTasks:
    """The tasks of one rig and the calls on them (same code on the fake and on NI)."""

    def __init__(self, driver: Driver, chmap: ChannelMap) -> None:
        self.ni, self.map = driver, chmap
        self.watchdog: Any = None
        self.do: Any = None
        self.di: Any = None
        self.ao: Any = None
        self.ai: Any = None
        self.guard: Guard | None = None
        self.ao_role = "command" if chmap.topology == "direct" else "reference"
        self.do_role = "manifold" if chmap.topology == "direct" else "interlock"
        #: DO roles of the DO task, in its channel order
        self.do_roles = tuple(r for r in (self.do_role, "amp_enable") if r in chmap.digital)
        self._do_on = dict.fromkeys(self.do_roles, False)
        self.rates: dict[str, float] = {}  #: committed sample-clock rates read back
        self.streams_started = False
        self.written = 0  #: outer loop: reference samples written
        self._ai_reader = self._ao_writer = self._di_reader = None
        self._ai_buf = np.zeros(0)
        self._di_buf = np.zeros(1, dtype=bool)
        self._estop_high = chmap.digital["estop"].level_high
        self._cmd = (1.0, 0.0)

    # ---- levels ---------------------------------------------------------------------------
    def _level(self, on: bool, role: str | None = None) -> bool:
        """The line level (True = high) that means ``on`` for a DO role."""
        return on == self.map.digital[role or self.do_role].level_high

    # ---- opening --------------------------------------------------------------------------
    def _create_watchdog(self, guard: Guard) -> None:
        c = self.ni.constants
        self.guard = guard
        wd = self.ni.WatchdogTask(self.map.watchdog_device, "hydromodal-watchdog",
                                  timeout=self.map.watchdog_timeout_s)
        self.watchdog = wd
        if guard.ao_state == "0 V":
            wd.cfg_watchdog_ao_expir_states([self.ni.AOExpirationState(
                guard.ao, 0.0, c.WatchdogAOExpirState.VOLTAGE)])
        elif guard.ao_state == "no change":
            wd.cfg_watchdog_ao_expir_states([self.ni.AOExpirationState(
                guard.ao, 0.0, c.WatchdogAOExpirState.NO_CHANGE)])
        wd.cfg_watchdog_do_expir_states([self.ni.DOExpirationState(
            self.map.digital[r].line, c.Level.HIGH if self._level(False, r) else c.Level.LOW)
            for r in guard.do_roles])

    def _create_digital(self) -> None:
        c = self.ni.constants
        self.do = self.ni.Task("hydromodal-do")
        for r in self.do_roles:
            self.do.do_channels.add_do_chan(self.map.digital[r].line, r,
                                            line_grouping=c.LineGrouping.CHAN_PER_LINE)
        self.di = self.ni.Task("hydromodal-di")
        self.di.di_channels.add_di_chan(self.map.digital["estop"].line, "estop",
                                        line_grouping=c.LineGrouping.CHAN_PER_LINE)

    def _add_ai(self, task) -> None:
        add_inputs(self.ni, task, self.map)

    def _add_ao(self, task) -> None:
        ch = self.map.analog[self.ao_role]
        task.ao_channels.add_ao_voltage_chan(ch.channel, ch.role, min_val=ch.min_v,
                                             max_val=ch.max_v)

    def _clock_source(self) -> str:
        dev = self.map.analog["lvdt"].channel.split("/", 1)[0]
        if self.map.topology == "outer" and "Mod" in dev:
            dev = dev.split("Mod", 1)[0]  # the cDAQ chassis routes the AI signals
        return dev

    def _check_rates(self, rate_hz: float) -> None:
        """Verify AI and AO and read back their committed rates: both must be the rate
        asked for (the controller's), else the loop would run on two clocks."""
        c = self.ni.constants
        for name in ("ai", "ao"):
            task = getattr(self, name)
            task.control(c.TaskMode.TASK_VERIFY)
            self.rates[name] = float(task.timing.samp_clk_rate)
        for name, r in self.rates.items():
            if abs(r - rate_hz) > 1e-6 * rate_hz:
                mods = ", ".join(sorted({ch.channel.split("/", 1)[0] for ch in (
                    self.map.ai() if name == "ai" else [self.map.analog[self.ao_role]])}))
                raise RigError(
                    f"{self.map.source}: the {name.upper()} task ({mods}) commits "
                    f"{r:g} S/s for the {rate_hz:g} S/s asked (the module coerces its "
                    f"rate; an NI 9234 runs at 51.2 kS/s / n): set [controller] rate_hz "
                    f"and [daqmx] sample_rate_hz to {r:g}, so that AI, AO and the "
                    "controller share one clock")

    def _start_watchdog_and_commit(self) -> None:
        """Start the watchdog, then commit every task, resetting the timer after each."""
        c = self.ni.constants
        self.watchdog.start()
        for name in ("do", "di", "ao", "ai"):
            getattr(self, name).control(c.TaskMode.TASK_COMMIT)
            self.watchdog.reset_timer()

    def _start_digital(self) -> None:
        self.do.start()
        self.write_digital()
        self.di.start()

    def make_streams(self, block: int | None = None) -> None:
        """NI's stream reader/writers on the AI, DI and AO tasks and the preallocated AI
        array (one sample per channel, or ``block`` samples); the arrays' shapes are
        right by construction, so the readers do not query the channel count per call
        (``verify_array_shape = False``)."""
        n = len(self.map.ai())
        self._ai_reader = self.ni.AnalogMultiChannelReader(self.ai.in_stream)
        self._di_reader = self.ni.DigitalSingleChannelReader(self.di.in_stream)
        self._ao_writer = self.ni.AnalogSingleChannelWriter(self.ao.out_stream)
        for s in (self._ai_reader, self._di_reader, self._ao_writer):
            s.verify_array_shape = False
        self._ai_buf = np.zeros(n) if block is None else np.zeros((n, max(block, 1)))
        self._di_buf = np.zeros(1, dtype=bool)
        if "command" in self.map.analog:
            ch = self.map.analog["command"]
            self._cmd = (1.0 / ch.scale, ch.offset_v)

    def _late_to_warnings(self, task) -> None:
        if self.ni.convert_late_errors_to_warnings is not None:
            self.ni.convert_late_errors_to_warnings(task)

    def open_direct(self, rate_hz: float, guard: Guard) -> None:
        """Watchdog, DO, DI, AO and AI (hardware-timed single point, one sample clock)."""
        c = self.ni.constants
        self._create_watchdog(guard)
        self._create_digital()
        self.ao = self.ni.Task("hydromodal-ao")
        self._add_ao(self.ao)
        self.ao.timing.cfg_samp_clk_timing(
            rate_hz, source=f"/{self._clock_source()}/ai/SampleClock",
            sample_mode=c.AcquisitionType.HW_TIMED_SINGLE_POINT)
        self.ai = self.ni.Task("hydromodal-ai")
        self._add_ai(self.ai)
        self.ai.timing.cfg_samp_clk_timing(
            rate_hz, sample_mode=c.AcquisitionType.HW_TIMED_SINGLE_POINT)
        self._late_to_warnings(self.ai)
        self._check_rates(rate_hz)
        self._start_watchdog_and_commit()
        self.make_streams()
        self._start_digital()
        self.ao.start()
        self.write_command(0.0)
        self.ai.start()
        self.watchdog.reset_timer()
        self.streams_started = True

    def open_outer(self, rate_hz: float, block: int, hold_v: float, ahead: int,
                   guard: Guard) -> None:
        """Watchdog, DO, DI, buffered AO (no regeneration, ``ahead`` samples of
        ``hold_v`` queued, started by the AI start trigger) and buffered AI; the streams
        start at the first block (:meth:`start_streams`), not here: the controller's
        set-up between opening and the first block would drain the queue."""
        c = self.ni.constants
        self._create_watchdog(guard)
        self._create_digital()
        buf = max(4 * block, 2 * ahead)
        self.ao = self.ni.Task("hydromodal-ao")
        self._add_ao(self.ao)
        self.ao.timing.cfg_samp_clk_timing(rate_hz, sample_mode=c.AcquisitionType.CONTINUOUS,
                                           samps_per_chan=buf)
        self.ao.out_stream.regen_mode = c.RegenerationMode.DONT_ALLOW_REGENERATION
        self.ao.triggers.start_trigger.cfg_dig_edge_start_trig(
            f"/{self._clock_source()}/ai/StartTrigger")
        self.ai = self.ni.Task("hydromodal-ai")
        self._add_ai(self.ai)
        self.ai.timing.cfg_samp_clk_timing(rate_hz, sample_mode=c.AcquisitionType.CONTINUOUS,
                                           samps_per_chan=max(10 * block, 10000))
        self._check_rates(rate_hz)
        self._start_watchdog_and_commit()
        self.make_streams(block)
        self._start_digital()
        self._ao_writer.write_many_sample(np.full(ahead, float(hold_v)))
        self.written = ahead
        self.watchdog.reset_timer()

    def start_streams(self) -> None:
        """Outer loop: the AO (armed on the AI start trigger), then the AI."""
        if self.streams_started:
            return
        self.ao.start()
        self.ai.start()
        self.streams_started = True
        self.watchdog.reset_timer()

    # ---- per sample / per block -------------------------------------------------------------
    def read_ai(self, n: int | None = None):
        """One value per AI channel (``n`` None) or one row of ``n`` per channel (the
        stream reader's preallocated array: valid until the next read)."""
        if n is None:
            self._ai_reader.read_one_sample(self._ai_buf, self.map.wait_timeout_s)
            return self._ai_buf
        if self._ai_buf.shape[1] < n:
            self._ai_buf = np.zeros((self._ai_buf.shape[0], n))
        buf = self._ai_buf[:, :n] if self._ai_buf.shape[1] != n else self._ai_buf
        if not buf.flags.c_contiguous:
            buf = np.ascontiguousarray(buf)
        self._ai_reader.read_many_sample(buf, n, timeout=self.map.wait_timeout_s + n / 1000.0)
        return buf

    def read_estop(self) -> bool:
        """E-stop pressed (the line at its pressed level)."""
        self._di_reader.read_one_sample_multi_line(self._di_buf, self.map.wait_timeout_s)
        return bool(self._di_buf[0]) == self._estop_high

    def write_command(self, volts: float) -> None:
        """Direct loop: the servo-amplifier command [V] of this sample."""
        k, off = self._cmd
        self._ao_writer.write_one_sample(volts * k + off)

    def write_reference(self, volts) -> None:
        """Outer loop: the next block of reference volts."""
        ch = self.map.analog["reference"]
        data = np.asarray(volts, float) / ch.scale + ch.offset_v
        self._ao_writer.write_many_sample(data)
        self.written += data.size

    def queued(self) -> int:
        """Outer loop: reference samples written and not yet generated."""
        return self.written - int(self.ao.out_stream.total_samp_per_chan_generated)

    def write_digital(self) -> None:
        """The DO task's lines at the levels of :attr:`_do_on`."""
        vals = [self._level(self._do_on[r], r) for r in self.do_roles]
        self.do.write(vals if len(vals) > 1 else vals[0])

    def write_manifold(self, on: bool) -> None:
        """Manifold / interlock DO."""
        self._do_on[self.do_role] = on
        self.write_digital()

    def write_amp_enable(self, on: bool) -> None:
        """The servo-amplifier enable (if the map has one)."""
        if "amp_enable" in self._do_on and self._do_on["amp_enable"] != on:
            self._do_on["amp_enable"] = on
            self.write_digital()

    def write_safe(self) -> None:
        """AO 0 V (direct) and every DO off, each attempted even if another fails or a
        Ctrl-C arrives (raised again at the end)."""
        err: BaseException | None = None
        if self.ao is not None and self.map.topology == "direct" and \
                self._ao_writer is not None:
            try:
                self.write_command(0.0)
            except BaseException as exc:  # noqa: BLE001 (the DO must still go off)
                err = exc
        if self.do is not None:
            self._do_on = dict.fromkeys(self.do_roles, False)
            try:
                self.write_digital()
            except BaseException as exc:  # noqa: BLE001
                err = err or exc
        if err is not None:
            raise err

    def reset_watchdog(self) -> None:
        """Reset the watchdog timer."""
        if self.watchdog is not None:
            self.watchdog.reset_timer()

    def watchdog_expired(self) -> bool:
        """The watchdog timer has expired (outputs forced to the expiration states)."""
        return bool(self.watchdog is not None and self.watchdog.expired)

    def clear_watchdog(self) -> None:
        """Unlock the outputs after an expiry."""
        if self.watchdog is not None:
            self.watchdog.clear_expiration()

    # ---- closing ----------------------------------------------------------------------------
    def close(self) -> None:
        """Stop and close every task (inputs, outputs, the watchdog last); never skips
        one, not for an error and not for a Ctrl-C (the first is raised at the end)."""
        errors: list[BaseException] = []
        for name in ("ai", "ao", "di", "do", "watchdog"):
            task = getattr(self, name)
            if task is None:
                continue
            for op in ("stop", "close"):
                try:
                    getattr(task, op)()
                except BaseException as exc:  # keep closing the others  # noqa: BLE001
                    errors.append(exc)
            setattr(self, name, None)
        self._ai_reader = self._ao_writer = self._di_reader = None
        self.streams_started = False
        if errors:
            raise errors[0]
