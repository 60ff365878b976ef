"""Several exciters on one NI-DAQmx card: the direct loop of a lockstep group (issue 22,
docs/model-notes.md §44).

One X Series card (e.g. a PCIe-6363: four AO, so up to four exciters) runs every
exciter of a :class:`~hydromodal.rig.daqmx.group_map.GroupChannelMap` on **one set of
tasks**, since the card has one AI and one AO timing engine and one watchdog timer:

* one **AI task** with every exciter's inputs (LVDT, supply pressure, valve current, load
  cell; a shared transducer once) and the structure's accelerometers, hardware-timed
  single point: its sample clock is the group's one clock;
* one **AO task** with every exciter's command, hardware-timed single point on the AI's
  sample clock (``/Dev1/ai/SampleClock``), started before the AI: the AI's start is the
  outputs' start (NI-DAQmx refuses a start trigger on a hardware-timed single-point AO,
  -200812: the shared sample clock is the shared start);
* one **DO task** with every exciter's manifold and amplifier-enable lines, one **DI
  task** with the E-stop lines (a shared chain once);
* one **watchdog task** on the card whose expiration states take every exciter's guarded
  lines (each exciter's guard decided as for one exciter,
  :func:`~hydromodal.rig.daqmx.guard.watchdog_guard`): a host that stops stops every
  exciter.

Each sample (:meth:`DaqmxRigGroup.run_block`): wait for the sample clock, read the AI
and DI tasks once, every exciter's tick and the group trip in one compiled call
(:func:`tick_group`: the order of the twin's lockstep loop), then every command in one
AO write and the manifolds that changed.  Each exciter's safety stays its own (its
tick's checks, its arming refusals); a trip of any stops all in the tick it happens
in (:func:`~hydromodal.control.tick.group_trip`).  What the rig notices itself (the
watchdog expired, late samples) is the one clock's: it enters every exciter's tick
through its E-stop input in the same sample and every exciter's trip is named after
it.  Each exciter is a :class:`DaqmxPort` (a :class:`~hydromodal.rig.base.Rig`) that its
controller arms and makes safe; only the group runs blocks.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass

import numpy as np
from numba import njit

from hydromodal.config import RigConfig
from hydromodal.control.tick import group_trip, tick
from hydromodal.errors import ConfigError, RigError
from hydromodal.rig.base import N_RECORD, Block, Measurement, Rig, RigGroup, record_sample
from hydromodal.rig.daqmx.channels import Accelerometer
from hydromodal.rig.daqmx.common import check_capabilities
from hydromodal.rig.daqmx.direct import WD_WRITE_CODES, arm_problem
from hydromodal.rig.daqmx.driver import Driver, device_table
from hydromodal.rig.daqmx.group_map import GroupChannelMap
from hydromodal.rig.daqmx.guard import Guard
from hydromodal.rig.daqmx.hwtasks import HardwareTasks, add_input
from hydromodal.rig.daqmx.products import product
from hydromodal.rig.daqmx.timing import LATE_CODES

#: the DO roles of each exciter on the direct loop, in the DO task's order
_DO_ROLES = ("manifold", "amp_enable")


@njit(cache=True, error_model="numpy")
def tick_group(css, cps, lv, ps, cycle, estop, cur, man, t, waves, wave_len, extra, out,
               j):
    """One sample of every exciter on hardware: each exciter's tick (``css[k]``,
    ``cps[k]``, its inputs ``lv[k]`` [V], ``ps[k]`` [Pa], ``estop[k]``, ``cur[k]`` [A],
    its wave ``waves[k, :wave_len[k]]``), then the group trip, then column ``j`` of every
    exciter's block ``out[k]`` (the plant's truth rows NaN; the rig's ``extra[k]`` rows
    after :data:`~hydromodal.rig.base.RECORD_FIELDS`).  The commands to write are then
    ``css[k].u`` and ``css[k].manifold``."""
    nx = css.shape[0]
    for k in range(nx):
        tick(css[k], cps[k], lv[k], ps[k], cycle, estop[k], waves[k, :wave_len[k]],
             cur[k])
    group_trip(css)
    nan = math.nan
    for k in range(nx):
        record_sample(out[k], j, t, css[k], css[k].u, cur[k], ps[k], man[k], nan, nan,
                      nan, nan)
        for i in range(extra.shape[1]):
            out[k, N_RECORD + i, j] = extra[k, i]


def conversion_table(entries) -> tuple[np.ndarray, ...]:
    """The arrays :func:`convert` takes for ``entries`` (``(AI index, map entry)`` or
    ``None``: not measured, NaN)."""
    idx = np.array([-1 if e is None else e[0] for e in entries], np.int64)
    acc = np.array([e is not None and isinstance(e[1], Accelerometer) for e in entries])
    off, sc, pol, div = (np.zeros(len(entries)) for _ in range(4))
    for i, e in enumerate(entries):
        if e is None:
            continue
        ch = e[1]
        if acc[i]:
            pol[i], div[i] = ch.polarity, 1.0 if ch.iepe else ch.volts_per_m_s2
        else:
            off[i], sc[i] = ch.offset_v, ch.scale
    return idx, off, sc, pol, div, acc


@njit(cache=True, error_model="numpy")
def convert(vals, idx, off, sc, pol, div, acc, out):
    """``out[i]``: the AI task's value ``vals[idx[i]]`` in SI, as the map entry's
    ``to_si`` computes it (an analogue role ``(v - offset_v) * scale``, an accelerometer
    ``polarity * v / (V per m/s^2)``, 1 for IEPE); NaN where ``idx[i] < 0``."""
    for i in range(idx.size):
        j = idx[i]
        if j < 0:
            out[i] = math.nan
        elif acc[i]:
            out[i] = pol[i] * vals[j] / div[i]
        else:
            out[i] = (vals[j] - off[i]) * sc[i]


@dataclass(frozen=True)
class GroupGuard:
    """The one watchdog's expiration states: every exciter's guard (:class:`Guard`)."""

    device: str
    product_type: str
    guards: tuple[Guard, ...]

    def text(self, gmap: GroupChannelMap) -> str:
        """One sentence per exciter, for the trip message and ``hardware check``."""
        return "; ".join(f"{n}: {g.text(m)}" for n, g, m in
                         zip(gmap.names, self.guards, gmap.maps, strict=True))


class GroupTasks(HardwareTasks):
    """The tasks of a group on one card (order and shutdown of
    :class:`~hydromodal.rig.daqmx.hwtasks.HardwareTasks`, :meth:`open_direct`): one
    task per kind with every exciter's channels, named ``<exciter>.<role>``."""

    def __init__(self, driver: Driver, gmap: GroupChannelMap) -> None:
        super().__init__(driver, gmap.maps[0])
        self.gmap = gmap
        names, maps = gmap.names, gmap.maps
        #: ``(exciter index, role, line)`` of the DO task's channels
        self.do_lines = [(k, r, m.digital[r]) for k, m in enumerate(maps)
                         for r in _DO_ROLES if r in m.digital]
        self._gdo = {(k, r): False for k, r, _ in self.do_lines}
        #: the E-stop lines of the DI task (a shared chain once) and each exciter's
        self.estop_lines: list = []
        self.estop_index: list[int] = []
        for m in maps:
            d = m.digital["estop"]
            if d not in self.estop_lines:
                self.estop_lines.append(d)
            self.estop_index.append(self.estop_lines.index(d))
        #: ``(channel name, map entry)`` of the AI task, and each exciter's role -> index
        self.ai_entries: list[tuple[str, object]] = []
        self.ai_index: list[dict[str, int]] = []
        seen: dict[str, int] = {}
        for n, m in zip(names, maps, strict=True):
            idx = {}
            for c in m.ai():
                key = c.channel.lower()
                if key not in seen:
                    seen[key] = len(self.ai_entries)
                    self.ai_entries.append((f"{n}.{c.role}", c))
                idx[c.role] = seen[key]
            self.ai_index.append(idx)
        cmds = [m.analog["command"] for m in maps]
        self._gain = np.array([1.0 / c.scale for c in cmds])
        self._off = np.array([c.offset_v for c in cmds])
        self._ao_buf = np.zeros(len(maps))
        self._u = np.zeros(len(maps))  #: the commands last written [V]
        self._di_multi = np.zeros(len(self.estop_lines), dtype=bool)
        self._estop_high = np.array([d.level_high for d in self.estop_lines])

    # ---- opening ------------------------------------------------------------------------
    def _create_watchdog(self, guard: GroupGuard) -> None:
        c = self.ni.constants
        self.guard = guard
        wd = self.ni.WatchdogTask(guard.device, "hydromodal-watchdog",
                                  timeout=self.map.watchdog_timeout_s)
        self.watchdog = wd
        ao = [self.ni.AOExpirationState(g.ao, 0.0, c.WatchdogAOExpirState.VOLTAGE)
              for g in guard.guards if g.ao_state == "0 V"]
        if ao:
            wd.cfg_watchdog_ao_expir_states(ao)
        lines = []
        for m, g in zip(self.gmap.maps, guard.guards, strict=True):
            for r in g.do_roles:
                d = m.digital[r]
                lines.append(self.ni.DOExpirationState(
                    d.line, c.Level.HIGH if not d.level_high else c.Level.LOW))
        wd.cfg_watchdog_do_expir_states(lines)

    def _create_digital(self) -> None:
        c = self.ni.constants
        names = self.gmap.names
        self.do = self.ni.Task("hydromodal-do")
        for k, r, d in self.do_lines:
            self.do.do_channels.add_do_chan(d.line, f"{names[k]}.{r}",
                                            line_grouping=c.LineGrouping.CHAN_PER_LINE)
        self.di = self.ni.Task("hydromodal-di")
        for i, d in enumerate(self.estop_lines):
            self.di.di_channels.add_di_chan(d.line, f"estop{i}",
                                            line_grouping=c.LineGrouping.CHAN_PER_LINE)

    def _add_ai(self, task) -> None:
        for name, ch in self.ai_entries:
            add_input(self.ni, task, ch, name)

    def _add_ao(self, task) -> None:
        for n, m in zip(self.gmap.names, self.gmap.maps, strict=True):
            ch = m.analog["command"]
            task.ao_channels.add_ao_voltage_chan(ch.channel, f"{n}.command",
                                                 min_val=ch.min_v, max_val=ch.max_v)

    def make_streams(self, block: int | None = None) -> None:
        """The AI reader (one value per channel), the AO writer of every command and the
        E-stop lines' reader, on preallocated arrays."""
        self._ai_reader = self.ni.AnalogMultiChannelReader(self.ai.in_stream)
        self._ao_writer = self.ni.AnalogMultiChannelWriter(self.ao.out_stream)
        self._di_reader = self.ni.DigitalMultiChannelReader(self.di.in_stream)
        for s in (self._ai_reader, self._ao_writer, self._di_reader):
            s.verify_array_shape = False
        self._ai_buf = np.zeros(len(self.ai_entries))

    # ---- per sample ---------------------------------------------------------------------
    def read_estops(self) -> np.ndarray:
        """Each E-stop line pressed (the DI task's order)."""
        self._di_reader.read_one_sample_one_line(self._di_multi, self.map.wait_timeout_s)
        return self._di_multi == self._estop_high

    def write_commands(self, volts) -> None:
        """Every exciter's servo-amplifier command [V] of this sample, one write."""
        self._u[:] = volts
        np.multiply(volts, self._gain, out=self._ao_buf)
        self._ao_buf += self._off
        self._ao_writer.write_one_sample(self._ao_buf)

    def write_command(self, volts: float) -> None:
        """The same command [V] on every exciter (0 V at opening and on the way out)."""
        self.write_commands(np.full(len(self._ao_buf), float(volts)))

    def _glevel(self, on: bool, k: int, role: str) -> bool:
        return on == self.gmap.maps[k].digital[role].level_high

    def write_digital(self) -> None:
        vals = [self._glevel(self._gdo[(k, r)], k, r) for k, r, _ in self.do_lines]
        self.do.write(vals if len(vals) > 1 else vals[0])

    def write_manifold(self, k: int, on: bool) -> None:
        """Exciter ``k``'s manifold DO."""
        self._gdo[(k, "manifold")] = on
        self.write_digital()

    def write_amp_enable(self, k: int, on: bool) -> None:
        """Exciter ``k``'s servo-amplifier enable (if its map has one)."""
        key = (k, "amp_enable")
        if key in self._gdo and self._gdo[key] != on:
            self._gdo[key] = on
            self.write_digital()

    def write_safe_one(self, k: int) -> None:
        """Exciter ``k``'s command 0 V (the others' as last written) and its DO lines
        off."""
        u = self._u.copy()
        u[k] = 0.0
        try:
            self.write_commands(u)
        finally:
            for key in self._gdo:
                if key[0] == k:
                    self._gdo[key] = False
            self.write_digital()

    def write_safe(self) -> None:
        """Every AO 0 V and every DO off, each attempted even if the other fails or a
        Ctrl-C arrives (raised again at the end)."""
        err: BaseException | None = None
        if self.ao is not None and self._ao_writer is not None:
            try:
                self.write_command(0.0)
            except BaseException as exc:  # noqa: BLE001 (the DO must still go off)
                err = exc
        if self.do is not None:
            self._gdo = dict.fromkeys(self._gdo, False)
            try:
                self.write_digital()
            except BaseException as exc:  # noqa: BLE001
                err = err or exc
        if err is not None:
            raise err


def group_guard(gmap: GroupChannelMap, devices: dict) -> GroupGuard:
    """Every exciter's capabilities and guard (:func:`check_capabilities`, each
    exciter's map named in its messages) under the one watchdog of the first map.

    Raises
    ------
    ConfigError
        An exciter's map the card cannot run or guard.
    """
    guards = tuple(check_capabilities(m, devices) for m in gmap.maps)
    wd = gmap.maps[0].watchdog_device
    return GroupGuard(wd, devices[wd]["product_type"], guards)


def check_group_map(gmap: GroupChannelMap, structure) -> None:
    """What the group rig runs: the direct loop, and every exciter's load cell (the
    group block's ``<exciter>.force``) besides the structure's sensors.

    Raises
    ------
    ConfigError
        Naming the file, the exciter and the table.
    """
    if gmap.maps[0].topology != "direct":
        raise ConfigError(f"{gmap.source}: [daqmx] topology = {gmap.maps[0].topology!r}: "
                          "several exciters run on the direct loop (one X Series card, "
                          "hardware-timed single point) only so far (docs/model-notes.md "
                          "§44)")
    gmap.maps[0].check_structure(structure, "a test of several exciters")
    for n, m in zip(gmap.names[1:], gmap.maps[1:], strict=True):
        if "load_cell" not in m.analog:
            raise ConfigError(f"{gmap.source}: [daqmx.exciters.{n}.load_cell] missing: "
                              f"exciter {n!r}'s force into the structure is recorded "
                              f"({n}.force)")


class DaqmxRigGroup(RigGroup):
    """The exciters of ``gmap`` on one NI-DAQmx card, one sample clock (see the module
    docstring).

    Parameters
    ----------
    cfgs
        One configuration per exciter (its conditioner range, supply window), or one for
        all; one controller rate for all, ``[daqmx] sample_rate_hz`` if given.
    gmap
        The validated group map (:func:`~hydromodal.rig.daqmx.group_map.parse_group_map`).
    driver
        :func:`~hydromodal.rig.daqmx.driver.real_driver` or the fake's.
    structure
        The structure: one exciter point per exciter of ``gmap``.
    fault_sink, fault_kinds
        The fake hardware (``--rig daqmx-twin``) and the kinds it takes.
    """

    clocked = True

    def __init__(self, cfgs, gmap: GroupChannelMap, driver: Driver, structure,
                 fault_sink=None, fault_kinds: tuple[str, ...] = ()) -> None:
        names = tuple(structure.exciter_points)
        if tuple(gmap.names) != names:
            raise ConfigError(f"{gmap.source}: a map of exciters {', '.join(gmap.names)} "
                              f"for structure {structure.name!r} ({', '.join(names)})")
        nx = len(names)
        cfgs = [cfgs] * nx if isinstance(cfgs, RigConfig) else list(cfgs)
        if len(cfgs) != nx:
            raise ConfigError(f"structure {structure.name!r} has {nx} exciter points but "
                              f"{len(cfgs)} configurations were given")
        check_group_map(gmap, structure)
        m0 = gmap.maps[0]
        self.rate_hz = m0.sample_rate_hz or cfgs[0].controller.rate_hz
        for n, c in zip(names, cfgs, strict=True):
            if abs(self.rate_hz - c.controller.rate_hz) > 1e-9:
                raise RigError(f"{gmap.source}: exciter {n!r}: [controller] rate_hz = "
                               f"{c.controller.rate_hz:g} must equal the card's one sample "
                               f"clock, {self.rate_hz:g} Hz")
        self.names, self.cfgs, self.map, self.ni = names, cfgs, gmap, driver
        self.structure = structure
        self.dt = 1.0 / self.rate_hz
        self._sink, self.fault_kinds = fault_sink, fault_kinds
        self.hw = GroupTasks(driver, gmap)
        self.devices: dict = {}
        self.guard: GroupGuard | None = None
        self.sensor_fields = tuple(f"acc_{s}" for s in structure.sensor_names)
        self.extra_fields = ("force", *self.sensor_fields)
        self.extra_units = ("N", *["m/s^2"] * len(self.sensor_fields))
        ix = self.hw.ai_index
        by = [{c.role: c for c in m.ai()} for m in gmap.maps]
        #: per exciter, ``(AI index, map entry)`` of its LVDT, supply, valve current
        self._own = [[(ix[k][r], by[k][r]) if r in ix[k] else None
                      for r in ("lvdt", "supply_pressure", "valve_current")]
                     for k in range(nx)]
        #: per exciter, ``(AI index, map entry)`` of each recorded extra row
        self._extra = [[(ix[k]["load_cell"], by[k]["load_cell"])] +
                       [(ix[0][f], by[0][f]) for f in self.sensor_fields]
                       for k in range(nx)]
        # every value of a sample from the AI task's in one compiled pass: LVDT, supply,
        # valve current of each exciter, then each exciter's extra rows
        rows = [e[0] for e in self._own] + [e[1] for e in self._own] + \
            [e[2] for e in self._own] + [e for ex in self._extra for e in ex]
        self._conv = conversion_table(rows)
        self._si = np.zeros(len(rows))
        self._lv, self._ps, self._cur = (self._si[i * nx:(i + 1) * nx] for i in range(3))
        self._est = np.zeros(nx, dtype=bool)
        self._est_idx = np.array(self.hw.estop_index)
        self._man = np.zeros(nx)  #: each manifold DO as commanded (the recorded row)
        self._ex = self._si[3 * nx:].reshape(nx, len(self.extra_fields))
        self._vals = None
        self.samples = 0
        self.late_total = self.late_run = self.max_late_run = 0
        self._k = -1
        self._k0 = -1
        self.watchdog_expired = False
        self._needs_reset = False
        self._events: list[tuple[str, str, float]] = []
        self._trip_pending: tuple[str, str, float] | None = None
        #: the per-sample path: each port's command and manifold of this sample
        self._pending_u, self._pending_man = np.zeros(nx), np.zeros(nx, bool)
        self._sample_t = (0.0, self.dt)
        self.ports = tuple(DaqmxPort(self, k) for k in range(nx))

    # ---- lifecycle ----------------------------------------------------------------------
    def open(self) -> None:
        """Every exciter's map against the devices and their capabilities, then the
        tasks (watchdog first, the AI last)."""
        if self.is_open:
            return
        self.devices = device_table(self.ni)
        for m in self.map.maps:
            m.check_devices(self.devices)
        self.guard = group_guard(self.map, self.devices)
        try:
            self.hw.open_direct(self.rate_hz, self.guard)
            self._k0 = self._k
        except self.ni.DaqError as exc:
            self.hw.close()
            raise RigError(f"NI-DAQmx refused the tasks of the exciters "
                           f"{', '.join(self.names)}: {str(exc).splitlines()[0]} (code "
                           f"{exc.error_code})") from None
        except BaseException:
            self.hw.close()
            raise
        self.is_open = True
        for p in self.ports:
            p.is_open = True

    def close(self) -> None:
        """Every output safe, then every task closed (the watchdog last); a cDAQ-style
        device locked by an expiry is reset last."""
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
                for p in self.ports:
                    p.is_open = False
                if locked:
                    self.ni.Device(self.guard.device).reset_device()
                    self._needs_reset = self.watchdog_expired = False

    def safe(self) -> None:
        """0 V on every command and every DO off now (also when the watchdog locked the
        outputs: its expiration states hold them)."""
        if self.is_open:
            try:
                self.hw.write_safe()
            except self.ni.DaqError as exc:
                if exc.error_code not in WD_WRITE_CODES:
                    raise
                self._watchdog_tripped()
            self._man[:] = 0.0
        for p in self.ports:
            p.armed = False

    def service(self) -> None:
        """Once per lockstep block: reset the one watchdog timer; notice an expiry."""
        if not self.is_open:
            return
        if self.hw.watchdog_expired():
            self._watchdog_tripped()
        else:
            self.hw.reset_watchdog()

    def _locks(self) -> bool:
        p = product(self.devices.get(self.map.maps[0].watchdog_device, {}).get(
            "product_type", ""))
        return bool(p is not None and p.locks_on_expiry)

    def _driven(self) -> bool:
        return any(p.armed for p in self.ports) or bool(self._man.any())

    def _now_s(self) -> float:
        return max(self._k, 0) * self.dt

    def _watchdog_tripped(self) -> None:
        if self.watchdog_expired or self._needs_reset:
            return
        if not self._driven():
            self._needs_reset = self._locks()
            if not self._needs_reset:
                self.hw.clear_watchdog()
            self._events.append(("watchdog", "watchdog expired while disarmed (outputs "
                                 "already 0 V and off)", self._now_s()))
            return
        self.watchdog_expired = True
        text = self.guard.text(self.map) if self.guard else "every output safe"
        self._trip("watchdog", f"DAQmx watchdog expired (timeout "
                   f"{self.map.maps[0].watchdog_timeout_s * 1e3:g} ms without a reset): "
                   f"the device forced {text}")

    def _open_for_arming(self) -> None:
        """Open if need be; clear an expiry left from before (an event)."""
        if not self.is_open:
            self.open()
        if self._needs_reset or self.watchdog_expired or self.hw.watchdog_expired():
            if self._locks():
                try:
                    self.hw.close()
                except self.ni.DaqError:
                    pass
                self.is_open = False
                self.ni.Device(self.guard.device).reset_device()
                self.open()
            else:
                self.hw.clear_watchdog()
            self._events.append(("watchdog", "watchdog expiration cleared on arming",
                                 self._now_s()))
            self.watchdog_expired = self._needs_reset = False

    def pop_events(self) -> list[tuple[str, str, float]]:
        ev, self._events = self._events, []
        return ev

    # ---- the rig's own trips --------------------------------------------------------------
    def _trip(self, kind: str, message: str) -> None:
        """Stop every exciter: outputs safe now, the cause pending for the next sample,
        which carries it into every exciter's tick (its E-stop input)."""
        ev = (kind, message, self._now_s())
        self._events.append(ev)
        if self._trip_pending is None:
            self._trip_pending = ev
        try:
            self.hw.write_safe()
        except self.ni.DaqError:
            pass  # locked by the watchdog: the expiration states hold the outputs safe
        self._man[:] = 0.0

    def _deliver_trip(self) -> None:
        """As a sample is read: a pending trip sets every exciter's E-stop input and
        becomes each port's :meth:`DaqmxPort.trip_cause` (an exciter whose own E-stop
        line reads pressed keeps the E-stop, the cause an event)."""
        ev, self._trip_pending = self._trip_pending, None
        if ev is None:
            return
        shown = False
        for k, p in enumerate(self.ports):
            if p._delivered is None and not self._est[k]:
                p._delivered = ev
                shown = True
            self._est[k] = True
        if shown and ev in self._events:
            self._events.remove(ev)

    def _late(self) -> None:
        self.late_total += 1
        self.late_run += 1
        self.max_late_run = max(self.max_late_run, self.late_run)
        n = self.map.maps[0].late_trip_count
        if self.late_run == n:
            self._trip("late-samples", f"{n} late samples in a row (sample clock "
                       f"{self.rate_hz:g} Hz): every exciter stopped, AO 0 V, manifolds "
                       "closed")

    # ---- samples --------------------------------------------------------------------------
    def _sample(self, wait: bool) -> tuple[float, float]:
        """Every exciter's inputs of one sample (the AI and DI tasks read once) into
        the group's arrays; ``wait``: first wait for the next sample clock (counted).
        Returns ``(time_s, cycle_s)``."""
        ni, hw = self.ni, self.hw
        late = False
        if wait:
            late = ni.wait_for_next_sample_clock(hw.ai, self.map.maps[0].wait_timeout_s)
        try:
            if late:
                with warnings.catch_warnings():
                    warnings.simplefilter("ignore", ni.DaqWarning)
                    vals = hw.read_ai()
            else:
                vals = hw.read_ai()
            self._vals = vals
        except ni.DaqError as exc:
            if exc.error_code not in LATE_CODES or self._vals is None:
                raise
            late = wait
            vals = self._vals
        lines = hw.read_estops()
        cycle = self.dt
        if wait:
            k_prev = self._k
            if late:
                k_hw = int(hw.ai.in_stream.total_samp_per_chan_acquired) - 1
                self._k = max(k_hw, k_prev + 2)
                self._late()
                if hw.watchdog_expired():
                    self._watchdog_tripped()
            else:
                self._k = k_prev + 1
                self.late_run = 0
            if k_prev >= 0:
                cycle = self.dt * (self._k - k_prev)
        convert(vals, *self._conv, self._si)
        self._est[:] = lines[self._est_idx]
        if wait:
            self._deliver_trip()
        return self._now_s(), cycle

    def measurement(self, k: int, t: float, cycle: float) -> Measurement:
        """Exciter ``k``'s inputs of the last sample read."""
        return Measurement(t, float(self._lv[k]), float(self._ps[k]), cycle,
                           float(self._cur[k]), bool(self._man[k]), bool(self._est[k]),
                           tuple(map(float, self._ex[k])))

    def _write(self, u: np.ndarray, man: np.ndarray) -> None:
        """Every command [V] in one AO write; each manifold DO when it changes."""
        hw = self.hw
        try:
            hw.write_commands(u)
            for k in range(len(self.names)):
                on = bool(man[k])
                if on != bool(self._man[k]):
                    hw.write_manifold(k, on)
                    self._man[k] = 1.0 if on else 0.0
        except self.ni.DaqError as exc:
            if exc.error_code in WD_WRITE_CODES:
                self._watchdog_tripped()
                return
            if exc.error_code in LATE_CODES:
                return
            raise

    def run_block(self, css: np.ndarray, cps: np.ndarray, n: int, waves: np.ndarray,
                  wave_len: np.ndarray) -> list[Block]:
        """``n`` hardware-timed samples of every exciter (see the module docstring)."""
        nx = len(self.names)
        if css.shape != (nx,) or cps.shape != (nx,):
            raise ValueError(f"one controller state and settings row per exciter ({nx})")
        out = np.full((nx, len(self.record_fields), n), math.nan)
        for j in range(n):
            t, cycle = self._sample(wait=True)
            self.samples += 1
            tick_group(css, cps, self._lv, self._ps, cycle, self._est, self._cur,
                       self._man, t, waves, wave_len, self._ex, out, j)
            self._write(css["u"], css["manifold"])
        return [Block(out[k], self.record_fields) for k in range(nx)]

    def step(self) -> None:
        """The per-sample path: every port's command and manifold of this sample, in one
        AO write (the next sample clock applies them)."""
        self._write(self._pending_u, self._pending_man)

    def safe_one(self, k: int) -> None:
        """Exciter ``k`` alone safe: its command 0 V (the others' as last written) and
        its manifold and amplifier enable off."""
        hw = self.hw
        if self.is_open and hw.ao is not None:
            try:
                hw.write_safe_one(k)
            except self.ni.DaqError as exc:
                if exc.error_code not in WD_WRITE_CODES:
                    raise
                self._watchdog_tripped()
        self._man[k] = 0.0
        self.ports[k].armed = False

    def timing_summary(self) -> dict:
        """Late-sample counters of the one clock."""
        return {"samples": self.samples, "late_samples": self.late_total,
                "max_late_in_a_row": self.max_late_run,
                "late_trip_count": self.map.maps[0].late_trip_count}


class DaqmxPort(Rig):
    """One exciter of a :class:`DaqmxRigGroup`: the rig its controller arms and makes
    safe (its own arming refusals: LVDT, supply pressure, E-stop).  It runs no block
    alone (the group does); its faults go to the fake hardware, on that exciter."""

    clocked = True

    def __init__(self, group: DaqmxRigGroup, k: int) -> None:
        self.group, self.k = group, k
        self.name = group.names[k]
        self.cfg = group.cfgs[k]
        self.rate_hz = group.rate_hz
        self.extra_fields = group.extra_fields
        self.extra_units = group.extra_units
        self.fault_kinds = group.fault_kinds
        self._delivered: tuple[str, str, float] | None = None

    def open(self) -> None:
        self.group.open()
        self.is_open = True

    def arm(self) -> None:
        """Refuse to close this exciter's loop unless its LVDT, supply pressure and
        E-stop are sound; then its amplifier enable."""
        g = self.group
        g._open_for_arming()
        t, cycle = g._sample(wait=False)
        problem = arm_problem(self.cfg, g.measurement(self.k, t, cycle))
        if problem:
            raise RigError(f"servovalve ON refused: {problem}")
        g.hw.write_amp_enable(self.k, True)
        g.late_run = 0
        self.armed = True

    def read(self) -> Measurement:
        """The per-sample path: the first port waits for the clock and reads every
        exciter's inputs; the others take theirs of the same sample."""
        g = self.group
        if self.k == 0:
            g._sample_t = g._sample(wait=True)
            g.samples += 1
        return g.measurement(self.k, *g._sample_t)

    def write(self, command_v: float, manifold_on: bool) -> None:
        """Per sample: this exciter's command; the last port writes them all."""
        g = self.group
        g._pending_u[self.k] = command_v
        g._pending_man[self.k] = manifold_on

    def run_block(self, cs, cp, n, wave=None):
        raise RigError(f"exciter {self.name!r} is one of a lockstep group: run it through "
                       "its ControllerGroup, never alone")

    def safe(self) -> None:
        """This exciter's command 0 V, its manifold and amplifier enable off (no time
        passes; the group's other exciters as they were)."""
        self.group.safe_one(self.k)

    def settle_after_manifold_s(self) -> float:
        sink = self.group._sink
        return sink.settle_after_manifold_s(self.k) if sink is not None else 0.3

    def pop_events(self) -> list[tuple[str, str, float]]:
        """The group's events go to the first exciter's controller (once)."""
        return self.group.pop_events() if self.k == 0 else []

    def trip_cause(self) -> tuple[str, str, float] | None:
        cause, self._delivered = self._delivered, None
        return cause

    def timing_summary(self) -> dict:
        return self.group.timing_summary()

    def inject(self, kind: str, time_s: float, value: float | None = None) -> None:
        """Schedule a fault on the fake hardware, on this exciter (``--rig daqmx-twin``)."""
        sink = self.group._sink
        if sink is None or kind not in self.fault_kinds:
            return super().inject(kind, time_s, value)
        sink.inject(kind, time_s, value, exciter=self.k)


#: the bundled X Series example's free channels for further exciters of ``--rig
#: daqmx-twin`` without a map: per exciter (LVDT, valve current, load cell) AIs, the AO,
#: and the (manifold, amplifier enable) DO lines of the PCIe-6363
_TWIN_AI = ((8, 9, 10), (11, 12, 13), (14, 15, 24))
_TWIN_DO = ((3, 4), (5, 6), (7, 9))


def twin_group_table(structure) -> dict:
    """The ``[daqmx]`` table of ``--rig daqmx-twin`` for the exciters of ``structure``
    without a map: the bundled X Series example for the first exciter point (its
    accelerometers :func:`~hydromodal.rig.daqmx.twin_accelerometers`' channels), and for
    each further one its LVDT, valve current, load cell, command ``Dev1/ao<k>``,
    manifold and amplifier enable on free channels and lines of the same card (the
    supply pressure and the E-stop chain shared).  Up to four exciters (the card's four
    AO).

    Raises
    ------
    ConfigError
        More than four exciter points, or more sensors than the example has channels.
    """
    import tomllib

    from hydromodal.rig.daqmx import _TWIN_ACCEL_CHANNELS, EXAMPLE_MAPS

    names = structure.exciter_points
    if len(names) > 1 + len(_TWIN_AI):
        raise ConfigError(f"structure {structure.name!r}: {len(names)} exciter points, but "
                          f"the example card (PCIe-6363) has {1 + len(_TWIN_AI)} AO: write "
                          "a [daqmx] map with [daqmx.exciters] (docs/hardware.md)")
    table = tomllib.loads(EXAMPLE_MAPS["direct"].read_text())["daqmx"]
    free = _TWIN_ACCEL_CHANNELS["direct"]
    sensors = structure.sensor_names
    if len(sensors) > len(free):
        raise ConfigError(f"structure {structure.name!r}: {len(sensors)} sensors, but the "
                          f"example map has room for {len(free)} accelerometers: write a "
                          "[daqmx] map (docs/hardware.md)")
    table["accelerometers"] = [
        {"sensor": n, "channel": free[i], "terminal": "diff", "sensitivity_mv_per_g": 100.0,
         "iepe_current_ma": 0.0, "range_g": 50.0} for i, n in enumerate(sensors)]
    ex = {}
    for j, n in enumerate(names[1:]):
        (lv, ic, lc), (man, amp) = _TWIN_AI[j], _TWIN_DO[j]
        ex[n] = {
            "lvdt": {**table["lvdt"], "channel": f"Dev1/ai{lv}"},
            "valve_current": {**table["valve_current"], "channel": f"Dev1/ai{ic}"},
            "load_cell": {**table["load_cell"], "channel": f"Dev1/ai{lc}"},
            "command": {**table["command"], "channel": f"Dev1/ao{j + 1}"},
            "manifold": {**table["manifold"], "line": f"Dev1/port0/line{man}"},
            "amp_enable": {**table["amp_enable"], "line": f"Dev1/port0/line{amp}"},
        }
    table["exciters"] = ex
    return table


def group_map_for(config_path, cfgs, kind: str, structure) -> GroupChannelMap:
    """The group map of the configuration file (``[daqmx]`` with ``[daqmx.exciters]``);
    ``daqmx-twin`` without one falls back on :func:`twin_group_table`.

    Raises
    ------
    ConfigError
        The real driver needs a map and the configuration has none, or the map is bad
        (file, exciter, table, key and limit named).
    """
    from pathlib import Path

    from hydromodal.config.rig import PRESETS, preset_path
    from hydromodal.rig.daqmx.group_map import load_group_map, parse_group_map

    cfg0 = cfgs if isinstance(cfgs, RigConfig) else cfgs[0]
    gmap = None
    if config_path is not None:
        p = preset_path(config_path) if config_path in PRESETS else Path(config_path)
        gmap = None if p is None else load_group_map(p, structure, cfg0)
    if gmap is not None:
        return gmap
    if kind == "daqmx":
        raise ConfigError(f"{config_path or 'the default configuration'}: no [daqmx] channel "
                          f"map: --rig daqmx with the {len(structure.exciter_points)} "
                          f"exciters of {structure.name!r} needs one with "
                          "[daqmx.exciters] (docs/hardware.md, Several exciters)")
    return parse_group_map(twin_group_table(structure),
                           f"{EXAMPLE_NAME} (daqmx-twin, {structure.name})", structure, cfg0)


EXAMPLE_NAME = "rig-daqmx-x-series.toml"


def make_group(kind: str, cfgs, gmap: GroupChannelMap, structure, model: str = "nonlinear",
               faults: dict | None = None, pace: bool = False):
    """The group of ``gmap`` on the real driver (``daqmx``) or the fake with the twin
    of every exciter behind its terminals (``daqmx-twin``; ``faults`` ``{exciter:
    [(kind, time_s[, value]), ...]}`` and ``pace`` act there).

    Returns ``(group, fake_hardware_or_None)``.

    Raises
    ------
    ConfigError
        A map the group rig does not run (:func:`check_group_map`).
    RigError
        Faults asked of the real driver, or an unknown kind.
    """
    from hydromodal.faults import HW_FAULTS, RIG_FAULTS

    check_group_map(gmap, structure)
    if kind == "daqmx":
        if faults:
            raise RigError("--fault acts on the simulated rigs only (--rig sim or daqmx-twin)")
        from hydromodal.rig.daqmx.driver import real_driver

        return DaqmxRigGroup(cfgs, gmap, real_driver(), structure), None
    if kind != "daqmx-twin":
        raise RigError(f"unknown rig {kind!r} (known: sim, daqmx, daqmx-twin)")
    from hydromodal.rig.daqmx.fake import fake_driver
    from hydromodal.rig.daqmx.fake_group import FakeGroupHardware

    hw = FakeGroupHardware(cfgs, gmap, structure, model=model, faults=faults, pace=pace)
    grp = DaqmxRigGroup(cfgs, gmap, fake_driver(hw), structure, fault_sink=hw,
                        fault_kinds=(*RIG_FAULTS, *HW_FAULTS))
    return grp, hw
