"""Outer loop: an external servo controller closes the position loop; hydromodal streams
its reference and runs generator, compensator, sequencer and limits per block.

On a cDAQ chassis (C Series modules support no hardware-timed single point): the
reference is buffered analogue output without regeneration, started by the analogue
input's start trigger so both share the sample clock; LVDT, supply pressure, load cell
and accelerometers are buffered analogue input.  Each block (:meth:`OuterLoopRig.run_block`):
read the block just acquired, run the compiled tick over it (the same tick as the
direct loop: reference generation, amplitude compensation, the limits on the measured
position; its PID output is not used), and queue the block of references it produced.
The queue holds ``buffer_blocks`` blocks, so the generated reference *lags* the recorded
``reference`` row by ``buffer_blocks x block`` (the following-error limit is relative,
2 x amplitude, and allows this lag; docs/hardware.md).  The interlock DO enables the
external controller; the watchdog forces the interlock low (and the amplifier enable,
if the map has one) and leaves the reference as it is (``NO_CHANGE``: 0 V would be a
position command the moment the interlock drops).  The streams start at the first block,
not at opening (the set-up between would drain the queue); the queue is watched after
every block (:attr:`OuterLoopRig.min_queued`), and an underflow, which NI-DAQmx reports
on the AO task, stops the streams.  Before the loop closes, arming waits out the IEPE
inputs' AC-coupling settling, holding the reference.
"""

from __future__ import annotations

import math

import numpy as np

from hydromodal.control.params import controller_params
from hydromodal.control.tick import tick
from hydromodal.errors import RigError
from hydromodal.rig.base import Block, Measurement, record_sample
from hydromodal.rig.daqmx.channels import ChannelMap
from hydromodal.rig.daqmx.common import DaqmxRig
from hydromodal.rig.daqmx.direct import WD_WRITE_CODES, arm_problem
from hydromodal.rig.daqmx.driver import Driver
from hydromodal.rig.daqmx.guard import Guard


class OuterLoopRig(DaqmxRig):
    """Block rig streaming the position reference to an external servo controller
    (parameters of :class:`~hydromodal.rig.daqmx.common.DaqmxRig`, ``topology =
    "outer"``)."""

    topology = "outer"

    @property
    def expiry_outputs(self) -> str:
        """What the watchdog's expiration states do (the guard of this map and device)."""
        return self.guard.text(self.map) if self.guard else "the interlock low"

    def __init__(self, cfg, chmap: ChannelMap, driver: Driver, fault_sink=None,
                 fault_kinds: tuple[str, ...] = (), structure=None) -> None:
        super().__init__(cfg, chmap, driver, fault_sink, fault_kinds, structure)
        self.block = chmap.block_samples or max(1, round(0.01 * self.rate_hz))
        self._scale_cp = controller_params(cfg, runtime=True)  # eq. 2.10 for the reference
        self.k = 0  #: samples acquired
        self._interlock = False
        self.lag_samples = chmap.buffer_blocks * self.block
        self.stopped: str | None = None  #: why the streams stopped (a driver error)
        self.min_queued: int | None = None  #: fewest reference samples queued after a block
        self._k_streams = 0  #: rig sample at which the streams started
        self._ref_v = 0.0  #: the last reference queued [conditioner V]

    # ---- lifecycle ----------------------------------------------------------------------
    def _warm_up(self) -> None:
        """Load the compiled tick and record once (numba's cache: ~0.2 s) before any
        stream exists: a first block that compiles would drain the reference queue."""
        from hydromodal.control.params import controller_state

        cs, cp = controller_state(), controller_params(self.cfg, runtime=True)
        out = np.full((len(self.record_fields), 1), math.nan)
        for wave in (None, np.zeros(4)):
            u = tick(cs, cp, 0.0, 0.0, self.dt, True, wave, math.nan)
            record_sample(out, 0, 0.0, cs, u, math.nan, 0.0, 0.0, math.nan, math.nan,
                          math.nan, math.nan)

    def _open_tasks(self, guard: Guard) -> None:
        self._warm_up()
        self._ref_v = self._hold_volts()
        self.hw.open_outer(self.rate_hz, self.block, self._ref_v, self.lag_samples, guard)
        self.stopped = None

    def _after_reset(self) -> None:
        self._interlock = False
        self.__dict__.pop("_last", None)  # measured again on the reopened streams

    def _start_streams(self) -> None:
        if not self.hw.streams_started:
            self.hw.start_streams()
            self._k_streams = self.k

    def _driven(self) -> bool:
        return self.armed or self._interlock

    def _now_s(self) -> float:
        return self.k * self.dt

    def _hold_volts(self) -> float:
        """Reference volts holding the position measured now (read on demand)."""
        probe = self.ni.Task("hydromodal-probe")
        try:
            c = self.ni.constants
            ch = self.map.analog["lvdt"]
            probe.ai_channels.add_ai_voltage_chan(
                ch.channel, "lvdt", terminal_config=getattr(
                    c.TerminalConfiguration, ch.terminal.upper()),
                min_val=ch.min_v, max_val=ch.max_v)
            v = ch.to_si(float(probe.read()))
        finally:
            probe.close()
        return v if math.isfinite(v) else 0.0

    def _measure_now(self) -> Measurement:
        self._start_streams()
        vals = self.hw.read_ai(1)
        return self._measurement([v[0] for v in vals], self.hw.read_estop(), self.k * self.dt)

    def _measurement(self, vals, estop: bool, t: float) -> Measurement:
        mp = self.map.analog
        lv = mp["lvdt"].to_si(vals[self._idx["lvdt"]])
        ps = (mp["supply_pressure"].to_si(vals[self._idx["supply_pressure"]])
              if "supply_pressure" in self._idx else self.cfg.hydraulics.supply_pressure_pa)
        return Measurement(t, lv, ps, self.dt, math.nan, self._interlock, estop)

    def arm(self) -> None:
        """Refuse unless LVDT, supply pressure and E-stop are sound (one block read)."""
        self._open_for_arming()
        self.armed = False
        problem = arm_problem(self.cfg, self._last if hasattr(self, "_last")
                              else self._measure_now())
        if problem:
            raise RigError(f"servovalve ON refused: {problem}")
        self._settle_iepe()
        self.hw.write_amp_enable(True)
        self.armed = True

    def _settle_iepe(self) -> None:
        """Wait out the IEPE inputs' AC-coupling settling since the streams started
        (:meth:`~hydromodal.rig.daqmx.common.DaqmxRig.iepe_settle_s`): blocks are read
        and dropped while the reference holds its last value."""
        settle = self.iepe_settle_s()
        self._start_streams()
        while self.stopped is None and (self.k - self._k_streams) * self.dt < settle:
            try:
                vals = self.hw.read_ai(self.block)
                estop = self.hw.read_estop()
                self.hw.write_reference(np.full(self.block, self._ref_v))
            except self.ni.DaqError as exc:
                self.stopped = f"{str(exc).splitlines()[0]} (code {exc.error_code})"
                raise RigError(f"servovalve ON refused: the streams stopped while the IEPE "
                               f"inputs settled: {self.stopped}") from None
            self.k += self.block
            self.hw.reset_watchdog()
            self._last = self._measurement([v[-1] for v in vals], estop, self.k * self.dt)
        if settle > 0:
            problem = arm_problem(self.cfg, self._last)
            if problem:
                raise RigError(f"servovalve ON refused: {problem}")

    def safe(self) -> None:
        """Interlock low and the reference queue ended at the held position."""
        if self.is_open:
            try:
                self.hw.write_safe()
            except self.ni.DaqError:
                pass
            self._interlock = False
        self.armed = False

    def close(self) -> None:
        """Safe outputs, every task stopped and closed (watchdog last), then 0 V."""
        super().close()
        self._zero_reference()

    def _zero_reference(self) -> None:
        """An on-demand 0 V on the reference once its stream is closed."""
        try:
            t = self.ni.Task("hydromodal-ao-zero")
        except Exception:  # noqa: BLE001 (no driver: nothing to zero)
            return
        try:
            ch = self.map.analog["reference"]
            t.ao_channels.add_ao_voltage_chan(ch.channel, "reference", min_val=ch.min_v,
                                              max_val=ch.max_v)
            t.write(ch.to_volts(0.0))
        except self.ni.DaqError:
            pass
        finally:
            t.close()

    # ---- samples ----------------------------------------------------------------------------
    def read(self) -> Measurement:  # pragma: no cover (a block rig)
        raise RigError("the outer-loop rig runs whole blocks (run_block)")

    def write(self, command_v: float, manifold_on: bool) -> None:
        """Only the interlock (the reference is streamed per block)."""
        if manifold_on != self._interlock:
            self.hw.write_manifold(manifold_on)
            self._interlock = manifold_on

    def run_block(self, cs: np.ndarray, cp: np.ndarray, n: int,
                  wave: np.ndarray | None = None) -> Block:
        """Acquire ``n`` samples, run the tick over them, queue ``n`` references."""
        block = self.new_block(np.full((len(self.record_fields), n), math.nan))
        out = block.view(np.ndarray)  # the compiled writer takes a plain array
        vals, estop, line = None, True, False
        if self.stopped is None:
            try:
                self._start_streams()
                vals = self.hw.read_ai(n)
                estop = line = self.hw.read_estop()
            except self.ni.DaqError as exc:
                self.stopped = f"{str(exc).splitlines()[0]} (code {exc.error_code})"
                self._trip("daq-error", f"acquisition stopped: {self.stopped}; the streams "
                           "stay stopped until the rig is opened again")
        if self._deliver_trip(line_pressed=line):
            estop = True  # the rig's own trip enters the tick through the E-stop input
        for j in range(n):
            t = (self.k + j) * self.dt
            if vals is None:
                m = Measurement(t, math.nan, math.nan, self.dt, math.nan, False, True)
            else:
                m = self._measurement([v[j] for v in vals], estop, t)
            self._last = m
            u = tick(cs, cp, m.lvdt_v, m.supply_pa, m.cycle_s, m.estop_pressed, wave,
                     m.valve_current_a)
            record_sample(out, j, t, cs, u, m.valve_current_a, m.supply_pa,
                          float(self._interlock), math.nan, math.nan, math.nan, math.nan)
        acq = self._scale_cp.acq  # eq. 2.10: the reference in conditioner volts
        refs = acq.lv_min + acq.kw * (block["reference"] - acq.xmin)
        block["command"] = refs
        if vals is not None:
            for r, (i, ch) in enumerate(self._extra):  # load cell, accelerometers
                block.extra[r] = ch.to_si(np.asarray(vals[i], float))
        self.k += n
        if self.stopped is not None:
            return block
        try:
            self.hw.write_reference(refs)
            self._ref_v = float(refs[-1])
            self.write(0.0, bool(cs.manifold))
            q = self.hw.queued()
            self.min_queued = q if self.min_queued is None else min(self.min_queued, q)
        except self.ni.DaqError as exc:
            if exc.error_code in WD_WRITE_CODES:
                self._watchdog_tripped()
            else:
                self.stopped = f"{str(exc).splitlines()[0]} (code {exc.error_code})"
                self._trip("daq-error", f"reference stream stopped: {self.stopped}")
        return block

    # ---- trips and events -------------------------------------------------------------------
    def _trip(self, kind: str, message: str) -> None:
        self._hold_trip(kind, message)
        self.safe()

    def timing_summary(self) -> dict:
        """Samples and the reference lag."""
        return {"samples": self.k, "block": self.block,
                "reference_lag_ms": self.lag_samples * self.dt * 1e3,
                "min_queued_ms": None if self.min_queued is None
                else self.min_queued * self.dt * 1e3}
