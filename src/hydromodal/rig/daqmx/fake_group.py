"""The fake NI-DAQmx devices with several exciters behind their terminals (issue 22,
``--rig daqmx-twin`` for a group; docs/model-notes.md §44).

:class:`FakeGroupHardware` is :class:`~hydromodal.rig.daqmx.fake.FakeHardware` (the same
devices, tasks, sample clock, watchdog, lateness and host stalls) whose terminals are
wired to a :class:`~hydromodal.rig.simulated_group.SimulatedRigGroup` through a
:class:`~hydromodal.rig.daqmx.group_map.GroupChannelMap`: every input and output is
keyed by ``(exciter, role)``, several exciters' channels on one fake device.  At each
sample clock every exciter's latched command and manifold reach its
:class:`~hydromodal.rig.simulated_group.TwinPort`, the group takes one step of all of
them on the one structure (:meth:`SimulatedRigGroup.step`, the per-sample path of the
twin, in the order of its compiled block loop) and every port's sensors are read back.

A channel that several exciters share (``supply_pressure``, ``estop``: one hydraulic
power unit, one E-stop chain) carries one value: the lowest supply pressure of the
exciters sharing the transducer (a drop anywhere on the one line shows), and the E-stop
line reads pressed when any of the exciters sharing it has its ``estop`` fault due.
The accelerometers are the structure's, read once (the first exciter's map lists
them).  Hardware faults (``late``, ``host-stall``) are the one clock's, whichever
exciter they are given for.
"""

from __future__ import annotations

import math

from hydromodal.config import RigConfig
from hydromodal.faults import HW_FAULTS
from hydromodal.rig.daqmx.channels import ChannelMap
from hydromodal.rig.daqmx.fake import DEFAULT_DEVICES, FakeHardware


class FakeGroupHardware(FakeHardware):
    """The fake devices with the twin of several exciters on one structure behind them.

    Parameters
    ----------
    cfgs
        One configuration per exciter, or one for all (each exciter's twin).
    gmap
        The validated group map (:func:`~hydromodal.rig.daqmx.group_map.parse_group_map`):
        also the wiring of each exciter's twin to the terminals.
    structure
        The structure with one exciter point per exciter of ``gmap``.
    model, faults
        As :class:`~hydromodal.rig.simulated_group.SimulatedRigGroup`'s: ``faults`` is
        ``{exciter: [(kind, time_s[, value]), ...]}``; the hardware's kinds
        (:data:`~hydromodal.faults.HW_FAULTS`) go to the one clock.
    devices, pace, clock, commit_s
        As :class:`~hydromodal.rig.daqmx.fake.FakeHardware`'s.
    """

    def __init__(self, cfgs, gmap, structure, model: str = "nonlinear",
                 faults: dict | None = None, devices=DEFAULT_DEVICES, pace: bool = False,
                 clock: str = "samples", commit_s: float = 0.0) -> None:
        from hydromodal.rig.simulated_group import SimulatedRigGroup

        nx = len(gmap.names)
        cfgs = [cfgs] * nx if isinstance(cfgs, RigConfig) else list(cfgs)
        self._init_bus(cfgs[0], gmap.maps[0], gmap.maps, devices, pace, clock, commit_s)
        self.gmap = gmap
        faults = faults or {}
        twin_faults = {who: [f for f in fs if f[0] not in HW_FAULTS]
                       for who, fs in faults.items()}
        hw_faults = [f for fs in faults.values() for f in fs if f[0] in HW_FAULTS]
        self.group = SimulatedRigGroup(cfgs, structure, model, twin_faults)
        self.twin = self.group
        self.structure = structure
        #: physical input -> every ``(exciter index, role, map entry)`` wired to it
        self._gwire: dict[str, list[tuple[int, str, object]]] = {}
        for k, m in enumerate(gmap.maps):
            for r, c in m.analog.items():
                if r not in ("command", "reference"):
                    self._gwire.setdefault(c.channel, []).append((k, r, c))
        #: E-stop line -> the exciters whose chain it is
        self._estop_of: dict[str, list[int]] = {}
        for k, m in enumerate(gmap.maps):
            self._estop_of.setdefault(m.digital["estop"].line, []).append(k)
        self._wire_structure(gmap.maps[0], structure)
        self.ms = [p.read() for p in self.group.ports]
        self._sense()
        self._init_delays(hw_faults)

    # ---- faults -----------------------------------------------------------------------
    def inject(self, kind: str, time_s: float, value: float | None = None,
               exciter: str | int = 0) -> None:
        """A hardware fault of the one clock (``late``, ``host-stall``), or a twin fault
        of one exciter (as :meth:`SimulatedRigGroup.inject`)."""
        if kind in HW_FAULTS:
            super().inject(kind, time_s, value)
        else:
            self.group.inject(exciter, kind, time_s, value)

    def settle_after_manifold_s(self, k: int) -> float:
        """Exciter ``k``'s twin: how long after its manifold opens (its delay)."""
        return self.group.ports[k].settle_after_manifold_s()

    # ---- the wire ---------------------------------------------------------------------
    def _sense(self) -> None:
        """The accelerometers at the state now (one set: the structure's)."""
        if self.acc.size:
            self.acc[:] = self.ms[0].extra[1:]

    def _si(self, k: int, role: str) -> float:
        m = self.ms[k]
        if role == "lvdt":
            return m.lvdt_v
        if role == "supply_pressure":
            return m.supply_pa
        if role == "valve_current":
            return m.valve_current_a
        return m.extra[0]  # the load cell: the force into the structure

    def input_volts(self, phys: str) -> float:
        """What the exciters' twins put on an analogue input terminal now [V]."""
        wires = self._gwire.get(phys)
        if wires is None:  # an accelerometer, or an unwired input
            return super().input_volts(phys)
        _, role, c = wires[0]
        vals = [self._si(k, r) for k, r, _ in wires]
        si = min(vals) if role == "supply_pressure" else vals[0]
        v = c.to_volts(si)
        return min(max(v, c.min_v), c.max_v) if math.isfinite(v) else v

    def input_line(self, phys: str) -> bool:
        """An E-stop line: pressed when any exciter on its chain has its E-stop due."""
        ks = self._estop_of.get(phys)
        if not ks:
            return False
        d = self.gmap.maps[ks[0]].digital["estop"]
        pressed = any(self.ms[k].estop_pressed for k in ks)
        return pressed == d.level_high

    def _out_si(self, m: ChannelMap, role: str) -> float:
        c = m.analog.get(role)
        return 0.0 if c is None else c.to_si(self.outputs.get(c.channel, 0.0))

    def _out_on(self, m: ChannelMap, role: str) -> bool:
        d = m.digital.get(role)
        return False if d is None else (self.outputs.get(d.line, 0.0) > 0.5) == d.level_high

    # ---- the sample clock -------------------------------------------------------------
    def step(self) -> None:
        """One sample clock: every exciter's latched command (0 with its amplifier
        disabled) and manifold to its port, one step of the group, every port read."""
        g = self.group
        for m, p in zip(self.gmap.maps, g.ports, strict=True):
            u, man = self._out_si(m, "command"), self._out_on(m, "manifold")
            if "amp_enable" in m.digital and not self._out_on(m, "amp_enable"):
                u = 0.0  # the amplifier is disabled (or the relay cuts the command)
            p.write(u, man)
        g.step()
        self.k += 1
        self.ms = [p.read() for p in g.ports]
        self._sense()
        for p, h in self._history.items():
            h.append(self._acceleration(p))
        if not self.wall:
            for wd in self.watchdogs:
                wd.check(self)
