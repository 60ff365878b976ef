"""What both NI-DAQmx rigs share: the channel map and driver, opening the tasks behind the
device and capability checks, the watchdog serviced once per block (and a cDAQ chassis
reset after an expiry), the modules' input delays, events and injected faults."""

from __future__ import annotations

from hydromodal.errors import ConfigError, RigError
from hydromodal.rig.base import Rig
from hydromodal.rig.daqmx.channels import ChannelMap
from hydromodal.rig.daqmx.driver import Driver, device_table
from hydromodal.rig.daqmx.guard import Guard, watchdog_guard
from hydromodal.rig.daqmx.hwtasks import HardwareTasks
from hydromodal.rig.daqmx.products import coerced_rate, iepe_settle_s, input_delay_s, product


def check_capabilities(chmap: ChannelMap, devices: dict) -> Guard:
    """What the loop needs of the devices, beyond the channel names (the map's
    :meth:`~ChannelMap.check_devices`): hardware-timed single point on the direct loop's
    AI and AO devices, a watchdog on the watchdog device, and how it guards the command
    (:func:`~hydromodal.rig.daqmx.guard.watchdog_guard`).

    Raises
    ------
    ConfigError
        Naming the map entry and the device.
    """
    if chmap.topology == "direct":
        ins = {c.channel.split("/", 1)[0] for c in chmap.ai()}
        out = chmap.analog["command"].channel.split("/", 1)[0]
        for dev, kind, what in [(d, "hwtsp_ai", "AI") for d in sorted(ins)] + \
                [(out, "hwtsp_ao", "AO")]:
            if not devices[dev].get(kind, True):
                modes = devices[dev].get(f"{kind[6:]}_samp_modes", [])
                raise ConfigError(f"{chmap.source}: [daqmx] topology = \"direct\" needs "
                                  f"hardware-timed single point on the {what} of {dev} "
                                  f"({devices[dev]['product_type']} offers "
                                  f"{', '.join(modes) or 'none'}): use an X Series "
                                  "device, or topology = \"outer\"")
    wd = devices[chmap.watchdog_device]
    p = product(wd["product_type"])
    if p is not None and not p.watchdog:
        raise ConfigError(f"{chmap.source}: [daqmx] watchdog_device = "
                          f"{chmap.watchdog_device!r}: a {wd['product_type']} has no "
                          "watchdog timer (name the X Series card or the cDAQ chassis)")
    return watchdog_guard(chmap, wd["product_type"])


class DaqmxRig(Rig):
    """Base of :class:`~hydromodal.rig.daqmx.direct.DirectRig` and
    :class:`~hydromodal.rig.daqmx.outer.OuterLoopRig`.

    Parameters
    ----------
    cfg
        Rig configuration (controller rate, conditioner range, supply window).
    chmap
        Validated channel map whose ``topology`` is the subclass's :attr:`topology`.
    driver
        :func:`~hydromodal.rig.daqmx.driver.real_driver` or the fake's.
    fault_sink
        Where :meth:`inject` sends faults (the fake hardware); ``None`` on hardware.
    fault_kinds
        The kinds ``fault_sink`` accepts.
    structure
        The structure under test (``ema run``): the map must measure its force and every
        sensor (:meth:`~hydromodal.rig.daqmx.channels.ChannelMap.check_structure`); the
        recorded rows after ``RECORD_FIELDS`` are then ``force`` and ``acc_<sensor>`` in
        the structure's sensor order, as on the simulated structure rig.
    """

    clocked = True
    #: ``[daqmx] topology`` this rig runs
    topology = ""
    #: what the watchdog's expiration states do, for the trip message
    expiry_outputs = ""

    def __init__(self, cfg, chmap: ChannelMap, driver: Driver, fault_sink=None,
                 fault_kinds: tuple[str, ...] = (), structure=None) -> None:
        if chmap.topology != self.topology:
            raise RigError(f"{chmap.source}: [daqmx] topology = {chmap.topology!r}: the "
                           f"{self.topology}-loop rig needs \"{self.topology}\"")
        self.cfg, self.map, self.ni = cfg, chmap, driver
        self.rate_hz = chmap.sample_rate_hz or cfg.controller.rate_hz
        if abs(self.rate_hz - cfg.controller.rate_hz) > 1e-9:
            raise RigError(f"{chmap.source}: [daqmx] sample_rate_hz = {self.rate_hz:g} must "
                           f"equal [controller] rate_hz = {cfg.controller.rate_hz:g}")
        self.dt = 1.0 / self.rate_hz
        self._sink, self.fault_kinds = fault_sink, fault_kinds
        self.hw = HardwareTasks(driver, chmap)
        self._events: list[tuple[str, str, float]] = []
        #: the rig's own trip, waiting for the next sample to carry it into the tick
        self._trip_pending: tuple[str, str, float] | None = None
        self._trip_delivered: tuple[str, str, float] | None = None
        self.watchdog_expired = False
        self._needs_reset = False  #: a cDAQ chassis locked by an expiry waits for a reset
        self.devices: dict = {}
        self.guard: Guard | None = None
        if structure is not None:
            chmap.check_structure(structure)
        self.structure = structure
        ai = chmap.ai()
        self._idx = {c.role: i for i, c in enumerate(ai)}  # role -> AI task channel
        by_role = {c.role: c for c in ai}
        roles = chmap.extra_roles(structure)
        #: ``(AI channel index, map entry)`` of each recorded extra row
        self._extra = [(self._idx[r], by_role[r]) for r in roles]
        self.extra_fields = tuple("force" if r == "load_cell" else r for r in roles)
        self.extra_units = tuple("N" if r == "load_cell" else "m/s^2" for r in roles)

    # ---- to be provided by the topology ----------------------------------------------------
    def _open_tasks(self, guard: Guard) -> None:
        """Create and start the tasks (watchdog first)."""
        raise NotImplementedError

    def _driven(self) -> bool:
        """Is anything being driven (armed, or the manifold/interlock on)?"""
        raise NotImplementedError

    def _now_s(self) -> float:
        """Hardware time of the last sample [s]."""
        raise NotImplementedError

    def _trip(self, kind: str, message: str) -> None:
        """Stop the loop: outputs safe, the trip pending for the tick."""
        raise NotImplementedError

    # ---- lifecycle ---------------------------------------------------------------------------
    def open(self) -> None:
        """Check the map and the capabilities against the devices, then the tasks."""
        if self.is_open:
            return
        self.devices = device_table(self.ni)
        self.map.check_devices(self.devices)
        self.guard = check_capabilities(self.map, self.devices)
        try:
            self._open_tasks(self.guard)
        except self.ni.DaqError as exc:
            self.hw.close()
            raise RigError(f"NI-DAQmx refused the {self.topology}-loop tasks: "
                           f"{str(exc).splitlines()[0]} (code {exc.error_code})") from None
        except BaseException:
            self.hw.close()
            raise
        self.is_open = True

    def close(self) -> None:
        """Safe outputs, then every task stopped and closed (watchdog last); a Ctrl-C
        during the safe writes does not skip the closing (it is raised after).  A cDAQ
        chassis locked by an expiry is reset last (its outputs to their power-up 0 V /
        low): nothing else reaches them until then."""
        locked = False
        try:
            if self.is_open:
                locked = self._locks() and (self.watchdog_expired or self._needs_reset
                                            or self.hw.watchdog_expired())
                self.safe()
        finally:
            try:
                self.hw.close()
            finally:
                self.is_open = False
                if locked:
                    self.ni.Device(self.map.watchdog_device).reset_device()
                    self._needs_reset = self.watchdog_expired = False
                    self._after_reset()

    # ---- what the modules do to the signals ---------------------------------------------------
    def _product_of(self, phys: str) -> str:
        dev = phys.split("/", 1)[0]
        d = self.devices.get(dev)
        if d is None:
            try:
                d = device_table(self.ni).get(dev)
            except RigError:
                d = None
        return d["product_type"] if d else ""

    def input_delay_s(self) -> tuple[float, ...]:
        """The documented input delay of each :attr:`extra_fields` row at the committed
        rate [s] (NI 9234: 38.4 / fs + 3 us; 0 for SAR modules such as the NI 9205 and the
        X Series; see :mod:`hydromodal.rig.daqmx.products`)."""
        rate = self.hw.rates.get("ai", self.rate_hz)
        out = []
        for _, ch in self._extra:
            p = self._product_of(ch.channel)
            out.append(input_delay_s(p, coerced_rate(p, rate)))
        return tuple(out)

    def iepe_settle_s(self) -> float:
        """How long the IEPE inputs need after their excitation comes on (the AC
        coupling's settling, :data:`~hydromodal.rig.daqmx.products.IEPE_SETTLE_TAU` time
        constants) [s]; 0 without IEPE channels."""
        return max([iepe_settle_s(self._product_of(a.channel))
                    for a in self.map.accelerometers if a.iepe], default=0.0)

    def service(self) -> None:
        """Once per block: reset the watchdog timer; notice an expiry."""
        if not self.is_open:
            return
        if self.hw.watchdog_expired():
            self._watchdog_tripped()
        else:
            self.hw.reset_watchdog()

    # ---- trips and events --------------------------------------------------------------------
    def _locks(self) -> bool:
        """The watchdog device stays locked after an expiry until reset (cDAQ)."""
        p = product(self.devices.get(self.map.watchdog_device, {}).get("product_type", ""))
        return bool(p is not None and p.locks_on_expiry)

    def _watchdog_tripped(self) -> None:
        if self.watchdog_expired or self._needs_reset:
            return
        if not self._driven():  # nothing was driven: clear (or reset at arming), no trip
            if self._locks():
                self._needs_reset = True
                self._events.append(("watchdog", "watchdog expired while disarmed (outputs "
                                     f"already safe): {self.map.watchdog_device} stays "
                                     "locked until a device reset, done at the next "
                                     "arming", self._now_s()))
                return
            self.hw.clear_watchdog()
            self._events.append(("watchdog", "watchdog expired while disarmed (outputs "
                                 "already 0 V and off): cleared", self._now_s()))
            return
        self.watchdog_expired = True
        self._trip("watchdog", f"DAQmx watchdog expired (timeout "
                   f"{self.map.watchdog_timeout_s * 1e3:g} ms without a reset): the device "
                   f"forced {self.expiry_outputs}")

    def _open_for_arming(self) -> None:
        """Open if need be, and recover from a watchdog expiration left from before (an
        event): clear it, or — a cDAQ chassis, locked until reset — close every task,
        reset the chassis (``Device.reset_device``: outputs to their power-up 0 V / low)
        and open the tasks again."""
        if not self.is_open:
            self.open()
        if self._needs_reset or self.watchdog_expired or self.hw.watchdog_expired():
            if self._locks():
                self._reset_and_reopen()
            else:
                self.hw.clear_watchdog()
                self._event("watchdog", "watchdog expiration cleared on arming")
            self.watchdog_expired = False
            self._needs_reset = False

    def _reset_and_reopen(self) -> None:
        dev = self.map.watchdog_device
        try:
            self.hw.close()
        except self.ni.DaqError:
            pass  # tasks on a locked chassis may refuse to stop; the reset aborts them
        self.is_open = False
        self.ni.Device(dev).reset_device()
        self._after_reset()
        self.open()
        self._event("watchdog", f"watchdog expiration: {dev} reset (a cDAQ chassis stays "
                    "locked until reset) and the tasks opened again")

    def _after_reset(self) -> None:
        """The topology's state after a device reset (nothing driven)."""

    def _event(self, kind: str, message: str) -> None:
        self._events.append((kind, message, self._now_s()))

    def _hold_trip(self, kind: str, message: str) -> None:
        """The rig stops the loop itself: the cause is an event and waits for the next
        sample, which enters the tick with the E-stop input set (the tick's latch, like
        every trip); the trip is then named after it (:meth:`trip_cause`)."""
        ev = (kind, message, self._now_s())
        self._events.append(ev)
        if self._trip_pending is None:
            self._trip_pending = ev

    def _deliver_trip(self, line_pressed: bool = False) -> bool:
        """Called as a sample is read: True (set the E-stop input) when a trip is pending.
        Its cause becomes :meth:`trip_cause` of this block instead of an event (unless the
        event was reported already: the trip came after the last sample of a block), and
        unless the operator's E-stop line reads pressed on that sample too: the trip is
        then the E-stop, and the cause stays an event."""
        ev, self._trip_pending = self._trip_pending, None
        if ev is None:
            return False
        if self._trip_delivered is None and not line_pressed:
            self._trip_delivered = ev
            if ev in self._events:
                self._events.remove(ev)
        return True

    def trip_cause(self) -> tuple[str, str, float] | None:
        """The rig's own trip carried into the tick during the last block (see
        :meth:`hydromodal.rig.base.Rig.trip_cause`)."""
        cause, self._trip_delivered = self._trip_delivered, None
        return cause

    def pop_events(self) -> list[tuple[str, str, float]]:
        """Events since the last call: ``(kind, message, hardware time)``."""
        ev, self._events = self._events, []
        return ev

    # ---- faults (the fake only) ----------------------------------------------------------------
    def settle_after_manifold_s(self) -> float:
        """On the fake driver the twin's behind it (its manifold's delay); 0.3 s on
        hardware."""
        twin = getattr(self._sink, "twin", None)
        return twin.settle_after_manifold_s() if twin is not None else 0.3

    def inject(self, kind: str, time_s: float, value: float | None = None) -> None:
        """Schedule a fault on the fake hardware (``--rig daqmx-twin``)."""
        if self._sink is None or kind not in self.fault_kinds:
            return super().inject(kind, time_s, value)
        self._sink.inject(kind, time_s, value)
