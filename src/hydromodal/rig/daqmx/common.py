"""What both NI-DAQmx rigs share: the channel map and driver, opening the tasks behind the
device check, the watchdog serviced once per block, events and injected faults."""

from __future__ import annotations

from hydromodal.errors import RigError
from hydromodal.rig.base import Rig
from hydromodal.rig.daqmx.channels import ChannelMap
from hydromodal.rig.daqmx.driver import Driver, device_table
from hydromodal.rig.daqmx.hwtasks import HardwareTasks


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
    def _open_tasks(self) -> None:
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
        """Check the map against the devices, then the tasks (watchdog first)."""
        if self.is_open:
            return
        self.map.check_devices(device_table(self.ni))
        try:
            self._open_tasks()
        except self.ni.DaqError as exc:
            self.hw.close()
            raise RigError(f"NI-DAQmx refused the {self.topology}-loop tasks: "
                           f"{str(exc).splitlines()[0]} (code {exc.error_code})") from None
        self.is_open = True

    def close(self) -> None:
        """Safe outputs, then every task stopped and closed (watchdog last)."""
        try:
            if self.is_open:
                self.safe()
        finally:
            self.hw.close()
            self.is_open = False

    def service(self) -> None:
        """Once per block: reset the watchdog timer; notice an expiry."""
        if not self.is_open:
            return
        if self.hw.watchdog_expired():
            self._watchdog_tripped()
        else:
            self.hw.reset_watchdog()

    # ---- trips and events --------------------------------------------------------------------
    def _watchdog_tripped(self) -> None:
        if self.watchdog_expired:
            return
        if not self._driven():  # nothing was driven: clear, no trip
            self.hw.clear_watchdog()
            self._events.append(("watchdog", "watchdog expired while disarmed (outputs "
                                 "already 0 V and off): cleared", self._now_s()))
            return
        self.watchdog_expired = True
        self._trip("watchdog", f"DAQmx watchdog expired (timeout "
                   f"{self.map.watchdog_timeout_s * 1e3:g} ms without a reset): the device "
                   f"forced {self.expiry_outputs}")

    def _open_for_arming(self) -> None:
        """Open if need be, and clear a watchdog expiration left from before (an event)."""
        if not self.is_open:
            self.open()
        if self.watchdog_expired or self.hw.watchdog_expired():
            self.hw.clear_watchdog()
            self.watchdog_expired = False
            self._event("watchdog", "watchdog expiration cleared on arming")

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
    def inject(self, kind: str, time_s: float, value: float | None = None) -> None:
        """Schedule a fault on the fake hardware (``--rig daqmx-twin``)."""
        if self._sink is None or kind not in self.fault_kinds:
            return super().inject(kind, time_s, value)
        self._sink.inject(kind, time_s, value)
