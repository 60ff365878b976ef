"""Direct loop: hydromodal closes the position loop on hardware-timed single-point I/O.

One X Series device (e.g. PCIe-6363) samples the LVDT conditioner, the supply pressure
(and optionally the valve-current shunt, a load cell and accelerometers behind external
IEPE conditioners — recorded as ``force`` and ``acc_<sensor>``) and updates the servo-amplifier
command on the same sample clock (``HW_TIMED_SINGLE_POINT``); the manifold/HPU enable is
a digital output, the hardware E-stop a digital input.  Each sample: wait for the next
sample clock (``DAQmxWaitForNextSampleClock``), read, the compiled tick (in the runner),
write.  Late samples are counted; ``late_trip_count`` in a row trip (late errors are
converted to warnings on the AI task; a late code that still comes back from Read or
Write is counted, not raised).  A DAQmx watchdog task forces the command safe if the
host stops resetting it (once per block, in :meth:`DirectRig.service`): AO 0 V where
the device sets AO expiration states, else the servo-amplifier enable DO
(``[daqmx.amp_enable]``) low — an X Series watchdog sets DIO lines only — and the
manifold DO low.  The per-sample calls use NI's stream reader and writer.
"""

from __future__ import annotations

import math
import warnings

from hydromodal.errors import RigError
from hydromodal.rig.base import Measurement
from hydromodal.rig.daqmx.channels import ChannelMap
from hydromodal.rig.daqmx.common import DaqmxRig
from hydromodal.rig.daqmx.driver import Driver
from hydromodal.rig.daqmx.guard import Guard
from hydromodal.rig.daqmx.timing import LATE_CODES

#: error code of a write refused because the watchdog expired
WD_WRITE_CODES = frozenset({-200678, -201434, -201478})


class DirectRig(DaqmxRig):
    """Rig on an NI-DAQmx device with hardware-timed single-point I/O (parameters of
    :class:`~hydromodal.rig.daqmx.common.DaqmxRig`, ``topology = "direct"``)."""

    topology = "direct"

    @property
    def expiry_outputs(self) -> str:
        """What the watchdog's expiration states do (the guard of this map and device)."""
        return self.guard.text(self.map) if self.guard else "AO 0 V and DO low"

    def __init__(self, cfg, chmap: ChannelMap, driver: Driver, fault_sink=None,
                 fault_kinds: tuple[str, ...] = (), structure=None) -> None:
        super().__init__(cfg, chmap, driver, fault_sink, fault_kinds, structure)
        self.late_total = 0  #: late samples since open
        self.late_run = 0  #: late samples in a row now
        self.max_late_run = 0
        self.samples = 0
        self._k = -1  # hardware sample index of the last read
        self._last_u = 0.0
        self._manifold = False
        self._vals = None  # the last AI values (held over a late read that failed)

    # ---- lifecycle ----------------------------------------------------------------------
    def _open_tasks(self, guard: Guard) -> None:
        self.hw.open_direct(self.rate_hz, guard)
        self._k0 = self._k

    def _after_reset(self) -> None:
        self._manifold = False
        self._last_u = 0.0

    def _driven(self) -> bool:
        return self.armed or self._manifold

    def _now_s(self) -> float:
        return max(self._k, 0) * self.dt

    def arm(self) -> None:
        """Refuse to close the loop unless LVDT, supply pressure and E-stop are sound."""
        self._open_for_arming()
        m = self._sample(wait=False)
        problem = arm_problem(self.cfg, m)
        if problem:
            raise RigError(f"servovalve ON refused: {problem}")
        self._settle_iepe()
        self.hw.write_amp_enable(True)
        self.late_run = 0
        self.armed = True

    def _settle_iepe(self) -> None:
        """Wait out the IEPE inputs' AC-coupling settling (none on an X Series, whose
        accelerometers have external conditioners): clocked samples, command 0 V."""
        settle = self.iepe_settle_s()
        while settle > 0 and (self._k - getattr(self, "_k0", -1)) * self.dt < settle:
            self._sample(wait=True)
            self.hw.write_command(0.0)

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

    # ---- samples --------------------------------------------------------------------------
    def _sample(self, wait: bool) -> Measurement:
        """Read every input; ``wait``: first wait for the next sample clock (counted)."""
        late = False
        if wait:
            late = self.ni.wait_for_next_sample_clock(self.hw.ai, self.map.wait_timeout_s)
        try:
            if late:  # a late warning (converted late error) comes with this read
                with warnings.catch_warnings():
                    warnings.simplefilter("ignore", self.ni.DaqWarning)
                    vals = self.hw.read_ai()
            else:
                vals = self.hw.read_ai()
            self._vals = vals
        except self.ni.DaqError as exc:
            if exc.error_code not in LATE_CODES or self._vals is None:
                raise
            late = wait  # the read reported the missed clocks: hold the last inputs
            vals = self._vals
        estop = self.hw.read_estop()
        cycle = self.dt
        if wait:
            k_prev = self._k
            if late:
                k_hw = int(self.hw.ai.in_stream.total_samp_per_chan_acquired) - 1
                self._k = max(k_hw, k_prev + 2)
                self._late()
                if self.hw.watchdog_expired():  # the host was away longer than its timeout
                    self._watchdog_tripped()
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
        extra = tuple([ch.to_si(vals[i]) for i, ch in self._extra])
        if wait and self._deliver_trip(line_pressed=estop):
            estop = True  # the rig's own trip enters the tick through the E-stop input
        return Measurement(self._now_s(), lv, ps, cycle, cur, self._manifold,
                           estop, extra)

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
            if exc.error_code in LATE_CODES:  # counted by the wait; the value is written
                self._last_u = command_v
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

    def _trip(self, kind: str, message: str) -> None:
        self._hold_trip(kind, message)
        try:
            self.hw.write_safe()
        except self.ni.DaqError:
            pass  # locked by the watchdog: the expiration states hold the outputs safe
        self._manifold = False

    def timing_summary(self) -> dict:
        """Late-sample counters."""
        return {"samples": self.samples, "late_samples": self.late_total,
                "max_late_in_a_row": self.max_late_run,
                "late_trip_count": self.map.late_trip_count}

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
