"""Direct loop: hydromodal closes the position loop on hardware-timed single-point I/O.

One X Series device (e.g. PCIe-6363) samples the LVDT conditioner, the supply pressure
(and optionally a load cell and the valve-current shunt) and updates the servo-amplifier
command on the same sample clock (``HW_TIMED_SINGLE_POINT``); the manifold/HPU enable is
a digital output, the hardware E-stop a digital input.  Each sample: wait for the next
sample clock (``DAQmxWaitForNextSampleClock``), read, the compiled tick (in the runner),
write.  Late samples are counted; ``late_trip_count`` in a row trip.  A DAQmx watchdog
task, started before any other task, forces AO 0 V and DO low if the host stops
resetting it (once per block, in :meth:`DirectRig.service`).
"""

from __future__ import annotations

import math

from hydromodal.errors import RigError
from hydromodal.rig.base import Measurement, Rig
from hydromodal.rig.daqmx.channels import ChannelMap
from hydromodal.rig.daqmx.driver import Driver, device_table
from hydromodal.rig.daqmx.hwtasks import HardwareTasks

#: error code of a write refused because the watchdog expired
WD_WRITE_CODES = frozenset({-200678, -201434, -201478})


class DirectRig(Rig):
    """Rig on an NI-DAQmx device with hardware-timed single-point I/O.

    Parameters
    ----------
    cfg
        Rig configuration (controller rate, conditioner range, supply window).
    chmap
        Validated channel map with ``topology = "direct"``.
    driver
        :func:`~hydromodal.rig.daqmx.driver.real_driver` or the fake's.
    fault_sink
        Where :meth:`inject` sends faults (the fake hardware); ``None`` on hardware.
    fault_kinds
        The kinds ``fault_sink`` accepts.
    """

    clocked = True

    def __init__(self, cfg, chmap: ChannelMap, driver: Driver, fault_sink=None,
                 fault_kinds: tuple[str, ...] = ()) -> None:
        if chmap.topology != "direct":
            raise RigError(f"{chmap.source}: [daqmx] topology = {chmap.topology!r}: the "
                           "direct-loop rig needs \"direct\"")
        self.cfg, self.map, self.ni = cfg, chmap, driver
        self.rate_hz = chmap.sample_rate_hz or cfg.controller.rate_hz
        if abs(self.rate_hz - cfg.controller.rate_hz) > 1e-9:
            raise RigError(f"{chmap.source}: [daqmx] sample_rate_hz = {self.rate_hz:g} must "
                           f"equal [controller] rate_hz = {cfg.controller.rate_hz:g}")
        self.dt = 1.0 / self.rate_hz
        self._sink = fault_sink
        self.fault_kinds = fault_kinds
        self.hw = HardwareTasks(driver, chmap)
        self.late_total = 0  #: late samples since open
        self.late_run = 0  #: late samples in a row now
        self.max_late_run = 0
        self.samples = 0
        self._k = -1  # hardware sample index of the last read
        self._trip_pending: str | None = None
        self._events: list[tuple[str, str, float]] = []
        self._last_u = 0.0
        self._manifold = False
        self.watchdog_expired = False
        ai = chmap.ai()
        self._idx = {c.role: i for i, c in enumerate(ai)}
        self._ai_map = ai

    # ---- lifecycle ----------------------------------------------------------------------
    def open(self) -> None:
        """Check the map against the devices, then watchdog first, then the I/O tasks."""
        if self.is_open:
            return
        self.map.check_devices(device_table(self.ni))
        try:
            self.hw.open_direct(self.rate_hz)
        except self.ni.DaqError as exc:
            self.hw.close()
            raise RigError(f"NI-DAQmx refused the direct-loop tasks: "
                           f"{str(exc).splitlines()[0]} (code {exc.error_code})") from None
        self.is_open = True

    def arm(self) -> None:
        """Refuse to close the loop unless LVDT, supply pressure and E-stop are sound."""
        if not self.is_open:
            self.open()
        if self.watchdog_expired or self.hw.watchdog_expired():
            self.hw.clear_watchdog()
            self.watchdog_expired = False
            self._event("watchdog", "watchdog expiration cleared on arming")
        m = self._sample(wait=False)
        problem = arm_problem(self.cfg, m)
        if problem:
            raise RigError(f"servovalve ON refused: {problem}")
        self.late_run = 0
        self.armed = True

    def service(self) -> None:
        """Once per block: reset the watchdog timer; notice an expiry."""
        if not self.is_open:
            return
        if self.hw.watchdog_expired():
            self._watchdog_tripped()
        else:
            self.hw.reset_watchdog()

    def safe(self) -> None:
        """AO 0 V and manifold DO low now (also when the watchdog locked the outputs)."""
        if self.is_open:
            try:
                self.hw.write_safe()
            except self.ni.DaqError as exc:
                if exc.error_code not in WD_WRITE_CODES:
                    raise
                self._watchdog_tripped()  # locked: the expiration states hold them safe
            self._last_u, self._manifold = 0.0, False
        self.armed = False

    def close(self) -> None:
        """Safe outputs, then every task stopped and closed (watchdog last)."""
        try:
            if self.is_open:
                self.safe()
        finally:
            self.hw.close()
            self.is_open = False

    # ---- samples --------------------------------------------------------------------------
    def _sample(self, wait: bool) -> Measurement:
        """Read every input; ``wait``: first wait for the next sample clock (counted)."""
        late = False
        if wait:
            late = self.ni.wait_for_next_sample_clock(self.hw.ai, self.map.wait_timeout_s)
        vals = self.hw.read_ai()
        estop = self.hw.read_estop()
        cycle = self.dt
        if wait:
            k_prev = self._k
            if late:
                k_hw = int(self.hw.ai.in_stream.total_samp_per_chan_acquired) - 1
                self._k = max(k_hw, k_prev + 2)
                self._late()
            else:
                self._k = k_prev + 1
                self.late_run = 0
            if k_prev >= 0:
                cycle = self.dt * (self._k - k_prev)
        mp = self.map.analog
        lv = mp["lvdt"].to_si(vals[self._idx["lvdt"]])
        ps = mp["supply_pressure"].to_si(vals[self._idx["supply_pressure"]])
        cur = (mp["valve_current"].to_si(vals[self._idx["valve_current"]])
               if "valve_current" in self._idx else math.nan)
        if "load_cell" in self._idx:
            self.force_n = mp["load_cell"].to_si(vals[self._idx["load_cell"]])
        if wait and self._trip_pending is not None:
            estop = True  # the rig's own trip enters the tick through the E-stop input
            self._trip_pending = None
        return Measurement(max(self._k, 0) * self.dt, lv, ps, cycle, cur, self._manifold,
                           estop)

    force_n = math.nan  #: last load-cell reading [N] (not recorded on this path)

    def read(self) -> Measurement:
        """Wait for the next sample clock and read every input."""
        self.samples += 1
        return self._sample(wait=True)

    def write(self, command_v: float, manifold_on: bool) -> None:
        """Command volts on the AO (every sample), the manifold DO when it changes."""
        try:
            self.hw.write_command(command_v)
            if manifold_on != self._manifold:
                self.hw.write_manifold(manifold_on)
                self._manifold = manifold_on
        except self.ni.DaqError as exc:
            if exc.error_code in WD_WRITE_CODES:
                self._watchdog_tripped()
                return
            raise
        self._last_u = command_v

    # ---- trips and events -----------------------------------------------------------------
    def _late(self) -> None:
        self.late_total += 1
        self.late_run += 1
        self.max_late_run = max(self.max_late_run, self.late_run)
        n = self.map.late_trip_count
        if self.late_run == n:
            self._trip("late-samples", f"{n} late samples in a row (sample clock "
                       f"{self.rate_hz:g} Hz): loop stopped, AO 0 V, manifold closed")

    def _watchdog_tripped(self) -> None:
        if self.watchdog_expired:
            return
        if not self.armed and not self._manifold:  # nothing was driven: clear, no trip
            self.hw.clear_watchdog()
            self._events.append(("watchdog", "watchdog expired while disarmed (outputs "
                                 "already 0 V and off): cleared", max(self._k, 0) * self.dt))
            return
        self.watchdog_expired = True
        self._trip("watchdog", f"DAQmx watchdog expired (timeout "
                   f"{self.map.watchdog_timeout_s * 1e3:g} ms without a reset): the device "
                   "forced AO 0 V and DO low")

    def _trip(self, kind: str, message: str) -> None:
        self._trip_pending = kind
        self._event(kind, message)
        try:
            self.hw.write_safe()
        except self.ni.DaqError:
            pass  # locked by the watchdog: the expiration states hold the outputs safe
        self._manifold = False

    def _event(self, kind: str, message: str) -> None:
        self._events.append((kind, message, max(self._k, 0) * self.dt))

    def pop_events(self) -> list[tuple[str, str, float]]:
        """Events since the last call: ``(kind, message, hardware time)``."""
        ev, self._events = self._events, []
        return ev

    def timing_summary(self) -> dict:
        """Late-sample counters."""
        return {"samples": self.samples, "late_samples": self.late_total,
                "max_late_in_a_row": self.max_late_run,
                "late_trip_count": self.map.late_trip_count}

    # ---- faults (the fake only) -----------------------------------------------------------
    def inject(self, kind: str, time_s: float, value: float | None = None) -> None:
        """Schedule a fault on the fake hardware (``--rig daqmx-twin``)."""
        if self._sink is None or kind not in self.fault_kinds:
            return super().inject(kind, time_s, value)
        self._sink.inject(kind, time_s, value)


def arm_problem(cfg, m: Measurement) -> str | None:
    """Why the loop must not close with this reading, or ``None``."""
    tr, hy = cfg.transducer, cfg.hydraulics
    margin = cfg.safety.lvdt_rail_margin_v
    if not math.isfinite(m.lvdt_v):
        return "LVDT reading is not a number (acquisition or conditioner fault)"
    if not tr.output_min_v + margin < m.lvdt_v < tr.output_max_v - margin:
        return (f"LVDT reads {m.lvdt_v:.3f} V, outside the conditioner range "
                f"[{tr.output_min_v:g}, {tr.output_max_v:g}] V less {margin:g} V at each rail "
                "(wire broken or sensor off)")
    if not hy.supply_pressure_min_pa <= m.supply_pa <= hy.supply_pressure_max_pa:
        return (f"supply pressure {m.supply_pa * 1e-6:.2f} MPa outside the window "
                f"[{hy.supply_pressure_min_pa * 1e-6:g}, {hy.supply_pressure_max_pa * 1e-6:g}]"
                " MPa")
    if m.estop_pressed:
        return "the hardware E-stop is pressed"
    return None
