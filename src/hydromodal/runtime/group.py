"""Several exciters on one structure, one clock: a group of controllers in lockstep
(issue 22, docs/model-notes.md §41).

A :class:`ControllerGroup` holds one :class:`~hydromodal.runtime.controller.Controller`
per exciter of a :class:`~hydromodal.rig.base.RigGroup` (each with its own gains, signal,
compensator, safety and events) and runs their blocks together: before each block every
controller's commands reach its settings, then the group runs one lockstep block of all
ticks (the rig's :meth:`~hydromodal.rig.base.RigGroup.run_block`), then every controller
reads its block (trips, events, pending openings).  The controllers' state and settings
records are rows of two arrays (:func:`hydromodal.typed.stack_records`) handed to the
compiled loop whole.

What a multi-input test asks of it::

    grp = ControllerGroup(cfg, make_rig_group("sim", cfg, structure))
    grp.close_loop()                                   # every exciter, refused per exciter
    grp.set_signals({"X": Signal("wave", a, 1 / T, waveform=w1),
                     "XB": Signal("wave", a, 1 / T, waveform=w2)})
    grp.start_signals()                                # in the same tick
    blk = grp.record(4 * T)                            # start_capture, advance, stop
    blk["X.force"], blk["XB.command"], blk["acc_A1"]   # named rows, one clock

A sine per exciter with its amplitude and phase: :meth:`ControllerGroup.set_sines`.
A trip of any exciter stops them all in the tick it happens in
(:func:`hydromodal.control.tick.group_trip`); the group notes which exciter tripped.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from hydromodal.config import RigConfig
from hydromodal.config.limits import sine_problems
from hydromodal.control.params import Signal, controller_params, controller_state
from hydromodal.control.safety import TRIP_GROUP, TRIP_NAMES, TRIP_NONE
from hydromodal.control.tick import group_trip, tick
from hydromodal.errors import InputError, RigError
from hydromodal.rig.base import N_RECORD, Block, RigGroup, group_block, record_sample
from hydromodal.runtime.controller import Controller
from hydromodal.runtime.events import Event
from hydromodal.typed import record_rows


@dataclass(frozen=True)
class GroupEvent:
    """An event of one exciter (its controller's), or of the group (``exciter`` None)."""

    exciter: str | None
    event: Event

    def to_json(self) -> dict:
        return {"exciter": self.exciter, **self.event.to_json()}


class ControllerGroup:
    """One controller per exciter of ``rig``, run in lockstep on one clock.

    Parameters
    ----------
    cfgs
        One validated configuration per exciter (its gains, limits, envelope), or one for
        all.
    rig
        The exciters (:func:`hydromodal.rig.factory.make_rig_group`).
    host_faults
        ``{exciter: [(kind, time_s[, value]), ...]}`` of the host's faults
        (``gain-jump``, ``heartbeat``), played on that exciter's settings.
    block_s
        Slow-side period (one lockstep block).
    realtime
        Pace the blocks to the wall clock.
    per_sample
        Run each sample in Python around the ports' ``read``/``write`` and the group's
        :meth:`~hydromodal.rig.base.RigGroup.step` (every exciter's read and tick, the
        group trip, every write, one step: the same order as the compiled block loop),
        the hardware-like path.
    """

    def __init__(self, cfgs: RigConfig | list[RigConfig], rig: RigGroup,
                 host_faults: dict | None = None, block_s: float = 0.01,
                 realtime: bool = False, per_sample: bool = False) -> None:
        names = rig.names
        nx = len(names)
        cfgs = [cfgs] * nx if isinstance(cfgs, RigConfig) else list(cfgs)
        if len(cfgs) != nx:
            raise InputError(f"{nx} exciters ({', '.join(names)}) but {len(cfgs)} "
                             "configurations")
        self.rig = rig
        self.names = names
        self.cfgs = cfgs
        rig.open()
        self.css = np.zeros(nx, controller_state().dtype)
        self.cps = np.zeros(nx, controller_params(cfgs[0], runtime=True).dtype)
        cs_rows, cp_rows = record_rows(self.css), record_rows(self.cps)
        hf = {(names.index(k) if k in names else int(k)): v
              for k, v in (host_faults or {}).items()}
        self.controllers = tuple(
            Controller(cfgs[k], rig.ports[k], host_faults=hf.get(k, ()), block_s=block_s,
                       records=(cs_rows[k], cp_rows[k]))
            for k in range(nx))
        self.block_ticks = self.controllers[0].block_ticks
        self.dt = 1.0 / rig.rate_hz
        self.realtime = realtime
        self.per_sample = per_sample
        self.notes: list[Event] = []
        self._listeners: list[Callable[[Block], None]] = []
        self._capture: list[Block] | None = None
        self._wave_key: tuple | None = None
        self._waves = np.zeros((nx, 1))
        self._wave_len = np.zeros(nx, np.int64)
        self._trip_noted = False
        self._t_wall0: float | None = None
        self._sim_t0 = 0.0
        self.last_block: Block | None = None

    # ---- who ---------------------------------------------------------------------------
    def __getitem__(self, exciter: str | int) -> Controller:
        """The controller of an exciter (name or index)."""
        return self.controllers[self.index(exciter)]

    def index(self, exciter: str | int) -> int:
        if isinstance(exciter, str):
            if exciter not in self.names:
                raise InputError(f"no exciter {exciter!r} (exciters: {', '.join(self.names)})")
            return self.names.index(exciter)
        if not 0 <= int(exciter) < len(self.names):
            raise InputError(f"exciter {exciter} of {len(self.names)}")
        return int(exciter)

    @property
    def force_fields(self) -> tuple[str, ...]:
        """The group block's load-cell rows, one per exciter (``X.force``, ...)."""
        return tuple(f"{n}.force" for n in self.names)

    @property
    def command_fields(self) -> tuple[str, ...]:
        """The group block's command rows [V], one per exciter."""
        return tuple(f"{n}.command" for n in self.names)

    @property
    def sensor_fields(self) -> tuple[str, ...]:
        """The group block's accelerometer rows (``acc_<sensor>``, the structure's
        order)."""
        return tuple(self.rig.sensor_fields)

    # ---- state -------------------------------------------------------------------------
    @property
    def time_s(self) -> float:
        """Controller time [s] (every exciter's: one clock)."""
        return self.controllers[0].time_s

    @property
    def tripped(self) -> dict[str, str | None]:
        """Each exciter's latched trip (``None``: none)."""
        return {n: c.tripped for n, c in zip(self.names, self.controllers, strict=True)}

    @property
    def any_tripped(self) -> bool:
        return any(c.tripped for c in self.controllers)

    @property
    def trip_origin(self) -> tuple[str, str] | None:
        """``(exciter, trip)`` of the exciter whose own trip stopped the group, or
        ``None``."""
        for n, c in zip(self.names, self.controllers, strict=True):
            code = int(c.cs.safety.trip)
            if code not in (TRIP_NONE, TRIP_GROUP):
                return n, c.tripped
        return None

    @property
    def running(self) -> bool:
        """Any exciter's signal runs (including its fade-out)."""
        return any(c.running for c in self.controllers)

    @property
    def moving(self) -> bool:
        return any(c.moving for c in self.controllers)

    @property
    def events(self) -> list[GroupEvent]:
        """Every exciter's events and the group's own, in time order."""
        out = [GroupEvent(n, e) for n, c in zip(self.names, self.controllers, strict=True)
               for e in c.events]
        out += [GroupEvent(None, e) for e in self.notes]
        return sorted(out, key=lambda g: g.event.time_s)

    # ---- refusals before anything moves ------------------------------------------------
    def signal_problems(self, signals: dict) -> list[str]:
        """Every exciter's broken rule for these signals, named by exciter: the stroke
        (:meth:`Signal.validate`) and, for a sine, its configuration's envelope
        (:func:`~hydromodal.config.limits.sine_problems`: frequency, stroke, acceleration,
        critical speed)."""
        out = []
        for who, sig in signals.items():
            k = self.index(who)
            cfg, name = self.cfgs[k], self.names[k]
            try:
                sig.validate(cfg)
            except InputError as exc:
                out.append(f"exciter {name!r}: {exc}")
                continue
            if sig.kind == "sine":
                out += [f"exciter {name!r}: {p}"
                        for p in sine_problems(cfg, sig.frequency_hz, sig.amplitude_m,
                                               sig.offset_m)]
        return out

    def preflight(self, signals: dict | None = None) -> list[str]:
        """The pre-flight of every exciter, named: its present gains on its own linear
        model (:func:`~hydromodal.runtime.preflight.gain_problem`: beyond the ultimate
        gain the loop would oscillate and trip) and, given ``signals``,
        :meth:`signal_problems`.  Empty when every exciter may run them."""
        from hydromodal.runtime.preflight import gain_problem

        out = []
        for n, cfg, c in zip(self.names, self.cfgs, self.controllers, strict=True):
            bad = gain_problem(cfg, *c.gains)
            if bad:
                out.append(f"exciter {n!r}: {bad}")
        return out + (self.signal_problems(signals) if signals else [])

    def set_signals(self, signals: dict) -> None:
        """Signals per exciter ``{name or index: Signal}``, all or none: refused
        (:class:`InputError` naming every exciter's problem) before any is written."""
        bad = self.signal_problems(signals)
        if bad:
            raise InputError("signals refused: " + "; ".join(bad))
        for who, sig in signals.items():
            self[who].set_signal(sig)

    def set_sines(self, frequency_hz: float, amplitudes_m, phases_rad=None,
                  offsets_m=None) -> None:
        """One sine per exciter at one frequency with its own amplitude [m] and start
        phase [rad] (``r_k = A_k sin(2 pi f (t - t0) + phi_k)`` from the tick they start
        in): sequences in :attr:`names` order or dicts by name."""
        nx = len(self.names)

        def per(v, default):
            if v is None:
                return [default] * nx
            if isinstance(v, dict):
                out = [default] * nx
                for k, x in v.items():
                    out[self.index(k)] = x
                return out
            v = list(v)
            if len(v) != nx:
                raise InputError(f"{len(v)} values for {nx} exciters")
            return v

        a, ph, off = per(amplitudes_m, 0.0), per(phases_rad, 0.0), per(offsets_m, 0.0)
        self.set_signals({k: Signal("sine", float(a[k]), float(frequency_hz), float(off[k]),
                                    phase_rad=float(ph[k])) for k in range(nx)})

    def why_cannot_move(self) -> list[str]:
        """Every exciter's reason why a signal may not start now (empty: all can)."""
        return [f"exciter {n!r}: {w}" for n, c in zip(self.names, self.controllers,
                                                     strict=True)
                if (w := c.why_cannot_move()) is not None]

    def start_signals(self) -> None:
        """Start every exciter's signal in the same tick; refused, naming the exciters,
        unless every one can move."""
        bad = self.why_cannot_move()
        if bad:
            raise InputError("start refused: " + "; ".join(bad))
        for c in self.controllers:
            c.start_signal()

    def stop_signals(self) -> None:
        """Stop every signal (sines fade out over whole cycles, waves over their fade)."""
        for c in self.controllers:
            c.stop_signal()

    def start_motion(self) -> None:
        """CONTROL, manifold ON, servovalve ON on every exciter (no motion yet).  Every
        rig is armed first: one refusal (sensor, pressure, E-stop) and no valve opens."""
        bad = [f"exciter {n!r}: trip {c.tripped!r} is latched: reset the group first"
               for n, c in zip(self.names, self.controllers, strict=True) if c.tripped]
        if bad:
            raise InputError("; ".join(bad))
        for n, p in zip(self.names, self.rig.ports, strict=True):
            try:
                p.arm()
            except RigError as exc:
                raise RigError(f"exciter {n!r}: {exc}") from None
        for c in self.controllers:
            c.start_motion()

    def close_loop(self) -> None:
        """The start of a run: 0.1 s at rest, :meth:`start_motion`, then the slowest
        exciter's settle after its manifold opens."""
        self.advance(0.1)
        self.start_motion()
        self.advance(max(p.settle_after_manifold_s() for p in self.rig.ports))

    def estop(self, source: str = "operator") -> None:
        """Emergency stop of every exciter (latched in the next tick)."""
        for c in self.controllers:
            c.estop(source)

    def reset(self) -> None:
        """Release the E-stops and clear the trips of every exciter (CONFIGURE)."""
        for c in self.controllers:
            c.reset()
        self._trip_noted = False

    def shutdown(self) -> None:
        """Stop the signals, wait for them to end, CONFIGURE, every exciter safe."""
        if self.running and not self.any_tripped:
            self.stop_signals()
            self.run_until(lambda g: not g.running, timeout_s=60.0)
        for c in self.controllers:
            c.enter_configure()
        if any(c.opening is not None for c in self.controllers):
            self.run_until(lambda g: all(c.opening is None for c in g.controllers), 60.0)
            for c in self.controllers:
                if c.opening is not None:
                    c._open_configure()
        self.advance(0.1)
        self.rig.safe()

    # ---- running -----------------------------------------------------------------------
    def add_listener(self, fn: Callable[[Block], None]) -> None:
        """Also call ``fn(group_block)`` for every lockstep block."""
        self._listeners.append(fn)

    def start_capture(self) -> None:
        """Keep the blocks from now on (named rows per exciter: :func:`group_block`)."""
        self._capture = []

    def stop_capture(self) -> Block:
        """The captured samples as one :class:`Block` (rows
        :func:`~hydromodal.rig.base.group_fields`)."""
        blocks, self._capture = self._capture or [], None
        if not blocks:
            from hydromodal.rig.base import group_fields

            names = group_fields(self.names, self.rig.extra_fields, self.rig.sensor_fields)
            return Block(np.empty((len(names), 0)), names)
        return Block(np.concatenate(blocks, axis=1), blocks[0].names)

    def record(self, seconds: float) -> Block:
        """Run ``seconds`` and hand back what was recorded (:meth:`start_capture`,
        :meth:`advance`, :meth:`stop_capture`): whole blocks, at least ``seconds``."""
        self.start_capture()
        self.advance(seconds)
        return self.stop_capture()

    def _wave_tables(self) -> tuple[np.ndarray, np.ndarray]:
        """The running waves, one row each (rebuilt only when a waveform changes)."""
        ws = [c.runner.waveform for c in self.controllers]
        key = tuple(id(w) for w in ws)
        if key != self._wave_key:
            n = max([1] + [w.size for w in ws if w is not None])
            self._waves = np.zeros((len(ws), n))
            self._wave_len = np.zeros(len(ws), np.int64)
            for k, w in enumerate(ws):
                if w is not None:
                    self._waves[k, :w.size] = w
                    self._wave_len[k] = w.size
            self._wave_key = key
        return self._waves, self._wave_len

    def _one_block(self) -> Block:
        ctls = self.controllers
        for c in ctls:
            c._before_block()
        said = [c.runner.host_faults.apply(float(c.cs.t), c.cp) for c in ctls]
        self.rig.service()
        for c in ctls:
            c.runner.beat()
        n = self.block_ticks
        waves, wl = self._wave_tables()
        if self.realtime and self._t_wall0 is None:
            self._t_wall0, self._sim_t0 = time.perf_counter(), self.time_s
        w0 = time.perf_counter()
        blocks = (self._per_sample(n) if self.per_sample
                  else self.rig.run_block(self.css, self.cps, n, waves, wl))
        wall = time.perf_counter() - w0
        for c, b, s in zip(ctls, blocks, said, strict=True):
            c.runner.timing.add_block(n, wall)
            c._after_block(b, s)
        self._note_group_trip()
        blk = group_block(self.names, blocks, self.rig.sensor_fields)
        self.last_block = blk
        if self._capture is not None:
            self._capture.append(blk)
        for fn in self._listeners:
            fn(blk)
        if self.realtime:
            due = self._t_wall0 + (self.time_s - self._sim_t0)
            now = time.perf_counter()
            if now < due:
                time.sleep(due - now)
        return blk

    def _per_sample(self, n: int) -> list[Block]:
        """``n`` samples: each exciter's read and tick, the group trip, each exciter's
        write, the group's step; the plant's truth rows NaN (as on hardware)."""
        rig, ctls = self.rig, self.controllers
        blocks = [Block(np.full((len(rig.record_fields), n), math.nan), rig.record_fields)
                  for _ in ctls]
        outs = [b.view(np.ndarray) for b in blocks]
        nan = math.nan
        for j in range(n):
            ms = []
            for c, p in zip(ctls, rig.ports, strict=True):
                m = p.read()
                tick(c.cs, c.cp, m.lvdt_v, m.supply_pa, m.cycle_s, m.estop_pressed,
                     c.runner.waveform, m.valve_current_a)
                ms.append(m)
            group_trip(self.css)
            for c, p in zip(ctls, rig.ports, strict=True):
                p.write(float(c.cs.u), bool(c.cs.manifold))
            rig.step()
            for c, m, out in zip(ctls, ms, outs, strict=True):
                record_sample(out, j, m.time_s, c.cs, float(c.cs.u), m.valve_current_a,
                              m.supply_pa, float(m.manifold_on), nan, nan, nan, nan)
                out[N_RECORD:, j] = m.extra
        return blocks

    def _note_group_trip(self) -> None:
        origin = self.trip_origin
        if origin is None or self._trip_noted:
            return
        self._trip_noted = True
        k = self.names.index(origin[0])
        sf = self.controllers[k].cs.safety
        t = float(sf.trip_t)
        others = [n for n in self.names if n != origin[0]]
        self.notes.append(Event(t, "group-trip", f"exciter {origin[0]!r} tripped "
                                f"({origin[1]}): every exciter stopped in the same tick "
                                f"({', '.join(others)}: command 0 V, manifold closed)",
                                float(k + 1), float(sf.trip), True))

    def advance(self, seconds: float) -> None:
        """Run the lockstep loop for ``seconds`` of controller time."""
        n_blocks = max(1, math.ceil(seconds / (self.block_ticks * self.dt) - 1e-9))
        for _ in range(n_blocks):
            self._one_block()

    def run_until(self, predicate: Callable[[ControllerGroup], bool],
                  timeout_s: float) -> bool:
        """Advance block by block until ``predicate(self)`` or the timeout (a trip ends
        the wait); True if met."""
        t_end = self.time_s + timeout_s
        while self.time_s < t_end - 1e-12:
            if predicate(self):
                return True
            if self.any_tripped:
                return predicate(self)
            self._one_block()
        return predicate(self)


__all__ = ["TRIP_NAMES", "ControllerGroup", "GroupEvent"]
