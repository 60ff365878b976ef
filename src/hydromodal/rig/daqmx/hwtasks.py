"""The NI-DAQmx tasks of both backends: creation order, the watchdog, safe shutdown.

Order on opening: the **watchdog task first** (expiration states: command/reference AO
0 V, manifold/interlock DO at its *off* level), then the digital output (written off at
once), the E-stop input, the analogue output, and the analogue input last (its start
starts the sample clock the outputs follow).  On closing: AO 0 V and DO off are written
first, then every task is stopped and closed, the watchdog last; a failure of one step
never skips the next (:meth:`HardwareTasks.close`).
"""

from __future__ import annotations

from typing import Any

from hydromodal.rig.daqmx.channels import Accelerometer, ChannelMap, G
from hydromodal.rig.daqmx.driver import Driver

_TERM = {"diff": "DIFF", "rse": "RSE", "nrse": "NRSE", "pseudo_diff": "PSEUDO_DIFF",
         "default": "DEFAULT"}


def add_inputs(ni: Driver, task, chmap: ChannelMap) -> None:
    """Every analogue input of the map on ``task``, in :meth:`ChannelMap.ai` order.

    Roles and accelerometers behind an external conditioner are voltage channels; an IEPE
    accelerometer is an ``add_ai_accel_chan`` channel with the module's constant-current
    excitation (``ExcitationSource.INTERNAL``, ``iepe_current_ma``), its sensitivity in
    mV/g and the values in m/s^2.
    """
    c = ni.constants
    for ch in chmap.ai():
        term = getattr(c.TerminalConfiguration, _TERM[ch.terminal])
        if isinstance(ch, Accelerometer) and ch.iepe:
            task.ai_channels.add_ai_accel_chan(
                ch.channel, ch.role, terminal_config=term, min_val=-ch.range_g * G,
                max_val=ch.range_g * G, units=c.AccelUnits.METERS_PER_SECOND_SQUARED,
                sensitivity=ch.sensitivity_mv_per_g,
                sensitivity_units=c.AccelSensitivityUnits.MILLIVOLTS_PER_G,
                current_excit_source=c.ExcitationSource.INTERNAL,
                current_excit_val=ch.iepe_current_ma * 1e-3)
        else:
            task.ai_channels.add_ai_voltage_chan(ch.channel, ch.role, terminal_config=term,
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
        self.ao_role = "command" if chmap.topology == "direct" else "reference"
        self.do_role = "manifold" if chmap.topology == "direct" else "interlock"

    # ---- levels ---------------------------------------------------------------------------
    def _level(self, on: bool) -> bool:
        """The line level (True = high) that means ``on`` for the DO role."""
        return on == self.map.digital[self.do_role].level_high

    # ---- opening --------------------------------------------------------------------------
    def _start_watchdog(self) -> None:
        c = self.ni.constants
        ao = self.map.analog[self.ao_role].channel
        do = self.map.digital[self.do_role].line
        wd = self.ni.WatchdogTask(self.map.watchdog_device, "hydromodal-watchdog",
                                  timeout=self.map.watchdog_timeout_s)
        self.watchdog = wd
        wd.cfg_watchdog_ao_expir_states([self.ni.AOExpirationState(
            ao, 0.0, c.WatchdogAOExpirState.VOLTAGE)])
        wd.cfg_watchdog_do_expir_states([self.ni.DOExpirationState(
            do, c.Level.HIGH if self._level(False) else c.Level.LOW)])
        wd.start()

    def _open_digital(self) -> None:
        c = self.ni.constants
        self.do = self.ni.Task("hydromodal-do")
        self.do.do_channels.add_do_chan(self.map.digital[self.do_role].line, self.do_role,
                                        line_grouping=c.LineGrouping.CHAN_PER_LINE)
        self.do.start()
        self.do.write(self._level(False))
        self.di = self.ni.Task("hydromodal-di")
        self.di.di_channels.add_di_chan(self.map.digital["estop"].line, "estop",
                                        line_grouping=c.LineGrouping.CHAN_PER_LINE)
        self.di.start()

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

    def open_direct(self, rate_hz: float) -> None:
        """Watchdog, DO, DI, AO and AI (hardware-timed single point, one sample clock)."""
        c = self.ni.constants
        self._start_watchdog()
        self._open_digital()
        self.ao = self.ni.Task("hydromodal-ao")
        self._add_ao(self.ao)
        self.ao.timing.cfg_samp_clk_timing(
            rate_hz, source=f"/{self._clock_source()}/ai/SampleClock",
            sample_mode=c.AcquisitionType.HW_TIMED_SINGLE_POINT)
        self.ao.start()
        self.ao.write(self.map.analog["command"].to_volts(0.0))
        self.ai = self.ni.Task("hydromodal-ai")
        self._add_ai(self.ai)
        self.ai.timing.cfg_samp_clk_timing(
            rate_hz, sample_mode=c.AcquisitionType.HW_TIMED_SINGLE_POINT)
        self.ai.start()

    def open_outer(self, rate_hz: float, block: int, hold_v: float, ahead: int) -> None:
        """Watchdog, DO, DI, buffered AO (no regeneration, ``ahead`` samples of
        ``hold_v`` queued, started by the AI start trigger) and buffered AI."""
        c = self.ni.constants
        self._start_watchdog()
        self._open_digital()
        buf = max(4 * block, 2 * ahead)
        self.ao = self.ni.Task("hydromodal-ao")
        self._add_ao(self.ao)
        self.ao.timing.cfg_samp_clk_timing(rate_hz, sample_mode=c.AcquisitionType.CONTINUOUS,
                                           samps_per_chan=buf)
        self.ao.out_stream.regen_mode = c.RegenerationMode.DONT_ALLOW_REGENERATION
        self.ao.triggers.start_trigger.cfg_dig_edge_start_trig(
            f"/{self._clock_source()}/ai/StartTrigger")
        self.ao.write([hold_v] * ahead, auto_start=False)
        self.ao.start()
        self.ai = self.ni.Task("hydromodal-ai")
        self._add_ai(self.ai)
        self.ai.timing.cfg_samp_clk_timing(rate_hz, sample_mode=c.AcquisitionType.CONTINUOUS,
                                           samps_per_chan=max(10 * block, 10000))
        self.ai.start()

    # ---- per sample / per block -------------------------------------------------------------
    def read_ai(self, n: int | None = None) -> list:
        """One value per AI channel (``n`` None) or one list of ``n`` per channel."""
        if n is None:
            v = self.ai.read()
        else:
            v = self.ai.read(number_of_samples_per_channel=n, timeout=self.map.wait_timeout_s
                             + n / 1000.0)
        if len(self.map.ai()) == 1:
            v = [v]
        return v

    def read_estop(self) -> bool:
        """E-stop pressed (the line at its pressed level)."""
        return bool(self.di.read()) == self.map.digital["estop"].level_high

    def write_command(self, volts: float) -> None:
        """Direct loop: the servo-amplifier command [V] of this sample."""
        self.ao.write(self.map.analog["command"].to_volts(volts))

    def write_reference(self, volts: list[float]) -> None:
        """Outer loop: the next block of reference volts."""
        ch = self.map.analog["reference"]
        self.ao.write([ch.to_volts(v) for v in volts], auto_start=False)

    def write_manifold(self, on: bool) -> None:
        """Manifold / interlock DO."""
        self.do.write(self._level(on))

    def write_safe(self) -> None:
        """AO 0 V and DO off, each attempted even if the other fails."""
        err = None
        if self.ao is not None and self.map.topology == "direct":
            try:
                self.ao.write(self.map.analog["command"].to_volts(0.0))
            except self.ni.DaqError as exc:
                err = exc
        if self.do is not None:
            try:
                self.do.write(self._level(False))
            except self.ni.DaqError as exc:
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
        """Stop and close every task (inputs, outputs, the watchdog last); never skips one."""
        errors = []
        for name in ("ai", "ao", "di", "do", "watchdog"):
            task = getattr(self, name)
            if task is None:
                continue
            for op in ("stop", "close"):
                try:
                    getattr(task, op)()
                except Exception as exc:  # keep closing the others  # noqa: BLE001
                    errors.append(exc)
            setattr(self, name, None)
        if errors:
            raise errors[0]
