"""The supervisor: the state machine of Appendix A-VI, validated commands, events.

:class:`Controller` owns the controller's settings ``cp`` and state ``cs`` and drives a
rig through a :class:`~hydromodal.runtime.runner.LoopRunner`.  Between blocks of ticks
(10 ms by default) it applies the operator's commands to ``cp`` (a settings snapshot the
tick reads), reads the trip latch and records events.  Everything the sequencer, the
panel and the EMA need is a public method or property here; none of them touches
``cs``/``cp`` directly.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import asdict, dataclass, fields
from enum import StrEnum

import numpy as np

from hydromodal.config import RigConfig
from hydromodal.config.limits import step_rise_s
from hydromodal.control.generator import FADE_NONE
from hydromodal.control.params import (
    KIND_NAME,
    Signal,
    controller_params,
    controller_state,
    set_gains,
)
from hydromodal.control.params import set_signal as _write_signal
from hydromodal.control.safety import TRIP_NAMES, TRIP_NONE
from hydromodal.control.tick import CONFIGURE, CONTROL
from hydromodal.errors import InputError
from hydromodal.jsonsafe import json_safe
from hydromodal.rig.base import Block, Rig
from hydromodal.rig.factory import make_twin
from hydromodal.runtime.events import Event, trip_message
from hydromodal.runtime.faults import HostFaults
from hydromodal.runtime.runner import LoopRunner, LoopTiming

__all__ = ["CompensatorStatus", "Controller", "Event", "LoopTiming"]


@dataclass(frozen=True)
class CompensatorStatus:
    """The amplitude compensator's state (eq. 2.23)."""

    ratio: float  #: R_c
    updates: int
    converged: bool
    error: float  #: last averaged (A - H_res) / A


class ControllerState(StrEnum):
    """The controller's state (§2.4.2): CONFIGURE (settings editable, loop open) or
    CONTROL (loop closed).  A ``str``: it equals and prints as its name, the value the
    status, the panel and the events have always carried."""

    CONFIGURE = "CONFIGURE"
    CONTROL = "CONTROL"

    @classmethod
    def of(cls, code: int) -> ControllerState:
        """The state of the tick's integer code (``cp.mode``/``cs.mode``)."""
        return cls.CONTROL if code == CONTROL else cls.CONFIGURE


#: the status's keys that are not its field names (the panel's, since before the enum)
STATUS_KEYS = {"state": "mode", "requested_state": "requested_mode"}


@dataclass(frozen=True)
class SignalStatus:
    """The generator's target signal (SI)."""

    kind: str
    amplitude_m: float
    frequency_hz: float
    offset_m: float


@dataclass(frozen=True)
class ControllerStatus:
    """Everything an operator panel shows, at one instant (SI units):
    :meth:`Controller.snapshot`.

    :meth:`to_dict` gives the panel's status keys (``state`` as ``"mode"``,
    ``requested_state`` as ``"requested_mode"``, the signal as a nested dict; +inf kept:
    Ti = inf is "no integral action"); :meth:`to_json` the same through the one JSON
    helper (inf as ``"inf"``, NaN as ``null``).
    """

    time_s: float
    state: ControllerState
    requested_state: ControllerState
    trip: str | None
    valve_on: bool
    manifold_on: bool
    compensator_on: bool
    analysis: str
    running: bool
    moving: bool
    opening: str | None
    reference_m: float
    feedback_m: float
    error_m: float
    command_v: float
    compensation_ratio: float
    compensator_converged: bool
    compensator_error: float
    cycles: int
    kp: float
    ti_s: float
    td_s: float
    signal: SignalStatus
    timing: dict

    def to_dict(self) -> dict:
        """The status as the panel extends it (plain values, SI)."""
        out = {f.name: getattr(self, f.name) for f in fields(self)}
        out["state"], out["requested_state"] = self.state.value, self.requested_state.value
        out["signal"] = asdict(self.signal)
        return {STATUS_KEYS.get(k, k): v for k, v in out.items()}

    def to_json(self) -> dict:
        """JSON-ready (:func:`hydromodal.jsonsafe.json_safe`, inf as ``"inf"``)."""
        return json_safe(self.to_dict(), inf_as_text=True)


class Controller:
    """Supervisor of one rig.

    Parameters
    ----------
    cfg
        Validated configuration; its controller gains are the defaults restored on
        entering CONTROL (§2.4.2).
    rig
        The :class:`~hydromodal.rig.base.Rig`, built by the caller
        (:mod:`hydromodal.rig.factory`; :meth:`on_twin` for a fresh digital twin).
        Faults are the rig's: inject them into the twin.
    host_faults
        The host's faults to play (``gain-jump``, ``heartbeat``;
        :mod:`hydromodal.runtime.faults`).
    realtime
        Pace the blocks to the wall clock (interactive use).
    block_s
        Slow-side period.
    on_block
        Called with each recorded block (``RECORD_FIELDS`` rows), e.g. a recorder.
    per_sample
        Run the tick per sample around ``read``/``write`` even on a rig with blocks.
    records
        ``(cs, cp)``: the records to hold the controller's state and settings in (a
        lockstep group's rows, :class:`hydromodal.runtime.group.ControllerGroup`),
        initialised here; fresh ones by default.
    """

    def __init__(self, cfg: RigConfig, rig: Rig, host_faults=(),
                 realtime: bool = False, block_s: float = 0.01,
                 on_block: Callable[[np.ndarray], None] | None = None,
                 per_sample: bool = False, records=None) -> None:
        self.cfg = cfg
        self.rig = rig
        self.cp = controller_params(cfg, runtime=True)
        self.cs = controller_state()
        if records is not None:
            cs, cp = records
            cs.data[:] = self.cs.data
            cp.data[:] = self.cp.data
            self.cs, self.cp = cs, cp
        self.rig.open()
        block_ticks = max(1, round(block_s * cfg.controller.rate_hz))
        self.runner = LoopRunner(self.rig, self.cs, self.cp, block_ticks, realtime,
                                 per_sample, HostFaults(host_faults))
        self.events: list[Event] = []
        self.on_block = on_block
        self._listeners: list[Callable[[np.ndarray], None]] = []
        self._before: list[Callable[[], None]] = []
        self._capture: list[np.ndarray] | None = None
        self._last_trip = TRIP_NONE
        #: (code, time, name) of the latched trip when named after the rig's cause
        self._trip_named: tuple[int, float, str] | None = None
        self.compensator_on = False
        self._pending_open: str | None = None
        self._then_manifold_off = False
        self.analysis = "free"
        self.last_block: np.ndarray | None = None

    @classmethod
    def on_twin(cls, cfg: RigConfig, faults=(), model: str = "nonlinear",
                **kwargs) -> Controller:
        """A controller on a fresh digital twin of ``cfg``, with the faults sorted to where
        they act: the rig's into the twin, the host's into the runner."""
        from hydromodal.runtime.faults import split_faults

        rig_faults, host_faults = split_faults(faults)
        return cls(cfg, make_twin(cfg, model, rig_faults), host_faults=host_faults, **kwargs)

    @property
    def dt(self) -> float:
        """Tick period [s]."""
        return self.runner.dt

    @property
    def block_ticks(self) -> int:
        """Ticks per block."""
        return self.runner.block_ticks

    @property
    def realtime(self) -> bool:
        """Blocks are paced to the wall clock."""
        return self.runner.realtime

    @property
    def timing(self) -> LoopTiming:
        """Loop-timing indicators of the runner."""
        return self.runner.timing

    # ---- state ---------------------------------------------------------------------------
    @property
    def time_s(self) -> float:
        """Controller time [s]."""
        return float(self.cs.t)

    @property
    def state(self) -> ControllerState:
        """The active state (CONTROL or CONFIGURE)."""
        return ControllerState.of(self.cs.mode)

    @property
    def mode(self) -> ControllerState:
        """The active state: the old name of :attr:`state` (the panel reads it)."""
        return self.state

    @property
    def tripped(self) -> str | None:
        """Name of the latched trip, or ``None``."""
        code = int(self.cs.safety.trip)
        if not code:
            return None
        named = self._trip_named
        if named and named[:2] == (code, float(self.cs.safety.trip_t)):
            return named[2]
        return TRIP_NAMES.get(code)

    @property
    def manifold_on(self) -> bool:
        """Manifold output of the controller."""
        return bool(self.cs.manifold)

    @property
    def valve_on(self) -> bool:
        """Servovalve switch."""
        return bool(self.cp.valve_on)

    @property
    def running(self) -> bool:
        """A signal is being generated (including its fade-out)."""
        return bool(self.cs.gen.running)

    @property
    def signal_frequency_hz(self) -> float:
        """Frequency of the generator's setting [Hz] (1 / period for a wave)."""
        return float(self.cp.gen.freq)

    @property
    def signal_amplitude_m(self) -> float:
        """Amplitude of the generator's setting [m] (before compensation)."""
        return float(self.cp.gen.amp)

    @property
    def signal_at_full_amplitude(self) -> bool:
        """The signal runs with its fade-in finished (and no fade-out started)."""
        return bool(self.cs.gen.running and self.cs.gen.fade == FADE_NONE
                    and self.cs.gen.env >= 1.0)

    def snapshot(self) -> ControllerStatus:
        """Everything an operator panel shows, now (SI units)."""
        cs, cp = self.cs, self.cp
        return ControllerStatus(
            time_s=self.time_s, state=self.state, requested_state=self.requested_state,
            trip=self.tripped, valve_on=self.valve_on, manifold_on=self.manifold_on,
            compensator_on=self.compensator_on, analysis=self.analysis,
            running=self.running, moving=self.moving, opening=self.opening,
            reference_m=float(cs.ref), feedback_m=float(cs.fb), error_m=float(cs.err),
            command_v=float(cs.u), compensation_ratio=float(cs.comp.rc),
            compensator_converged=bool(cs.comp.converged),
            compensator_error=float(cs.comp.err), cycles=int(cs.gen.cycles),
            kp=float(cp.pid.kp), ti_s=float(cp.pid.ti), td_s=float(cp.pid.td),
            signal=SignalStatus(KIND_NAME[int(cp.gen.kind)], float(cp.gen.amp),
                                float(cp.gen.freq), float(cp.gen.offset)),
            timing=self.timing.summary())

    def status(self) -> dict:
        """:meth:`snapshot` as the panel's dict (``ControllerStatus.to_dict``; the panel
        adds its own keys to it)."""
        return self.snapshot().to_dict()

    def note(self, kind: str, message: str, v1: float = math.nan, v2: float = math.nan,
             trip: bool = False, t: float | None = None) -> Event:
        """Record an event (now, or at controller time ``t``)."""
        ev = Event(self.time_s if t is None else t, kind, message, v1, v2, trip)
        self.events.append(ev)
        return ev

    @property
    def requested_state(self) -> ControllerState:
        """The state the operator asked for (the active one follows in the next tick)."""
        return ControllerState.of(self.cp.mode)

    @property
    def requested_mode(self) -> ControllerState:
        """The old name of :attr:`requested_state` (the panel reads it)."""
        return self.requested_state

    @property
    def estop_pressed(self) -> bool:
        """The operator's emergency stop is pressed (until reset)."""
        return bool(self.cp.safety.estop)

    @property
    def gains(self) -> tuple[float, float, float]:
        """Target PID gains ``(Kp, Ti [s], Td [s])``."""
        return float(self.cp.pid.kp), float(self.cp.pid.ti), float(self.cp.pid.td)

    @property
    def fade_s(self) -> float:
        """Length of the running sine's fade-in / fade-out [s]."""
        f = self.signal_frequency_hz
        return float(self.cp.gen.fade_cycles) / f if f > 0 else 0.0

    @property
    def compensator(self) -> CompensatorStatus:
        """R_c, its updates, convergence and last error (eq. 2.23)."""
        cs = self.cs
        return CompensatorStatus(float(cs.comp.rc), int(cs.comp.updates),
                                 bool(cs.comp.converged), float(cs.comp.err))

    # ---- operator commands (validated; nothing changes when refused) -----------------------
    def enter_control(self) -> None:
        """CONFIGURE -> CONTROL; restores the default PID gains (§2.4.2)."""
        if self.tripped:
            raise InputError(f"trip '{self.tripped}' is latched: reset it in CONFIGURE first")
        if self._pending_open == "configure":
            self._pending_open = None
            self._then_manifold_off = False
            self.note("state", "CONFIGURE request withdrawn: staying in CONTROL")
            return
        c = self.cfg.controller
        set_gains(self.cp, c.kp, c.ti_s, c.td_s)
        self.cp.mode = CONTROL
        self.cp.gen.run = False  # entering CONTROL never starts a signal
        self.note("state", f"CONTROL requested (default gains Kp {c.kp:g}, Ti {c.ti_s:g} s, "
                    f"Td {c.td_s:g} s)")

    @property
    def moving(self) -> bool:
        """The generator is producing motion: a signal (or its fade) or an offset ramp."""
        return self.running or bool(self.cs.loop_closed and self.cs.gen.off.progress < 1.0)

    @property
    def opening(self) -> str | None:
        """``"valve"`` or ``"configure"`` while the loop waits for a fade-out to open."""
        return self._pending_open

    def _defer_open(self, action: str, what: str) -> bool:
        """If the piston moves, fade out first and open the loop when at rest (True)."""
        if not (self.moving and self.cs.mode == CONTROL and not self.tripped):
            return False
        self.cp.gen.run = False
        self._pending_open = action
        self.note("state", f"{what} requested while moving: the signal fades out first, "
                    "the loop opens when the piston is at rest")
        return True

    def _apply_pending_open(self) -> None:
        action = self._pending_open
        if action is None:
            return
        if self.tripped:
            self._pending_open = None
            self._then_manifold_off = False
            return
        if self.moving:
            return
        self._pending_open = None
        if action == "configure":
            self._open_configure()
        else:
            self._open_valve()

    def enter_configure(self) -> None:
        """CONTROL -> CONFIGURE: command to zero, manifold closed.

        While the piston moves the signal fades out first; the loop opens (and CONFIGURE
        is entered) once it has ended — never a step of the command while moving.
        """
        if self._defer_open("configure", "CONFIGURE"):
            return
        self._open_configure()

    def _open_configure(self) -> None:
        self._pending_open = None
        self.cp.mode = CONFIGURE
        self.cp.gen.run = False
        self.cp.valve_on = False
        self.cp.manifold_on = False
        self.note("state", "CONFIGURE requested")

    def _require_control(self, what: str) -> None:
        if self.cp.mode != CONTROL:
            raise InputError(f"{what} needs the CONTROL state")

    def why_cannot_move(self) -> str | None:
        """Why a signal may not start now (``None``: the loop is closed and can move)."""
        if self.tripped:
            return f"trip '{self.tripped}' is latched: reset it in CONFIGURE first"
        if self.cp.safety.estop:
            return "the emergency stop is pressed: reset it in CONFIGURE first"
        if self.cp.mode != CONTROL:
            return "select CONTROL first, then switch the manifold and the servovalve ON"
        if self._pending_open is not None:
            return "the loop is being opened (a fade-out is in progress)"
        if not self.cp.manifold_on:
            return "the manifold is OFF: switch the manifold ON, then the servovalve"
        if not self.cp.valve_on:
            return "the servovalve is OFF: switch it ON first"
        return None

    def set_valve(self, on: bool) -> None:
        """Servovalve switch (Fig. A-VI.4 item 1): OFF sends 0 V.

        Switching it ON never starts motion (the loop closes holding the measured
        position) and needs the manifold open; OFF while moving fades out first.
        """
        if on:
            self._require_control("servovalve ON")
            if self.tripped:
                raise InputError(f"trip '{self.tripped}' is latched: reset it in CONFIGURE "
                                 "first")
            if not self.cp.manifold_on:
                raise InputError("open the manifold first (Manifold ON), then switch the "
                                 "servovalve ON")
            if self._pending_open == "valve":
                self._pending_open = None
                self._then_manifold_off = False
                self.note("valve", "servovalve OFF request withdrawn: the valve stays ON")
                return
            if not self.running:
                self.cp.gen.run = False  # a stale Start never starts motion
            self.rig.arm()  # RigError (sensor, pressure, E-stop) refuses before motion
            self.cp.valve_on = True
            self.note("valve", "servovalve ON")
            return
        if self.cp.valve_on and self._defer_open("valve", "servovalve OFF"):
            return
        self._open_valve()

    def _open_valve(self) -> None:
        self._pending_open = None
        self.cp.gen.run = False
        self.cp.valve_on = False
        self.note("valve", "servovalve OFF")

    def set_manifold(self, on: bool) -> None:
        """Manifold switch (Fig. A-VI.4 item 2).

        ON never starts motion.  OFF with the servovalve ON opens the loop too (a closed
        loop cannot hold with the oil cut off): while moving, after a fade-out.
        """
        if on:
            self._require_control("manifold ON")
            if not self.running:
                self.cp.gen.run = False
            self.cp.manifold_on = True
            self.note("manifold", "manifold ON")
            return
        if self.cp.valve_on and self.cp.mode == CONTROL:
            if self._defer_open("valve", "manifold OFF (servovalve OFF first)"):
                self._then_manifold_off = True
                return
            self._open_valve()
        self.cp.manifold_on = False
        self.note("manifold", "manifold OFF")

    def set_compensator(self, on: bool) -> None:
        """Amplitude compensator switch (item 3)."""
        self.cp.comp.on = True if on else 0.0
        self.compensator_on = on
        self.note("compensator", "compensator ON" if on else "compensator OFF")

    def set_compensator_averaging(self, cycles: int, steady_tolerance: float,
                                  converge_tolerance: float) -> None:
        """Cycles averaged per R_c update, the spread of them that counts as steady and
        the error that counts as converged (the configuration's until changed)."""
        if not (1 <= cycles <= 1_000_000 and 0 < steady_tolerance <= 1
                and 0 < converge_tolerance <= 0.1):
            raise InputError(f"compensator averaging {cycles} cycles, steady "
                             f"{steady_tolerance:g}, converged {converge_tolerance:g}: out "
                             "of range")
        self.cp.comp.cycles = float(cycles)
        self.cp.comp.steady_tol = steady_tolerance
        self.cp.comp.conv_tol = converge_tolerance

    def reset_compensator(self) -> None:
        """R_c back to 1 (a new mode)."""
        self.cp.comp.reset_seq += 1

    def press_estop(self) -> None:
        """The E-stop's settings word alone, safe to write from any thread: it acts in the
        next tick; :meth:`estop` records the event."""
        self.cp.safety.estop = True

    def estop(self, source: str = "operator") -> None:
        """Emergency stop: latched trip in the next tick (command 0 V, manifold off)."""
        self.cp.safety.estop = True
        self.note("estop", f"emergency stop pressed ({source})")

    def reset(self) -> None:
        """Release the E-stop and clear a latched trip (only in CONFIGURE)."""
        self._pending_open = None
        self._then_manifold_off = False
        self.cp.safety.estop = False
        self.cp.mode = CONFIGURE
        self.cp.gen.run = False
        self.cp.valve_on = False
        self.cp.manifold_on = False
        self.cp.safety.reset_seq += 1
        self.note("reset", "trip reset, E-stop released")

    def validate_gains(self, kp: float, ti: float, td: float) -> None:
        """Refuse gains outside the configuration's limits (named)."""
        from hydromodal.config.limits import gain_range_problem

        bad = gain_range_problem(kp, ti, td)
        if bad:
            raise InputError(bad)

    def set_gains(self, kp: float, ti: float, td: float) -> None:
        """New PID gains; applied bumplessly while moving."""
        self.validate_gains(kp, ti, td)
        set_gains(self.cp, kp, ti, td)
        self.note("gains", f"gains Kp {kp:g}, Ti {ti:g} s, Td {td:g} s")

    def apply_configuration(self, cfg: RigConfig) -> None:
        """The controller's settings from a new validated configuration (the panel's
        Configure tab): only in CONFIGURE with nothing moving.  The rig keeps its truth;
        controller time, events and pending counters go on."""
        if ControllerState.CONTROL in (self.state, self.requested_state) or self.moving:
            raise InputError("configuration can only change in the CONFIGURE state")
        if cfg.controller.rate_hz != self.cfg.controller.rate_hz:
            raise InputError("controller.rate_hz is the rig's sample rate: it cannot change "
                             "while the rig runs")
        new = controller_params(cfg, runtime=True)
        new.safety.reset_seq = self.cp.safety.reset_seq
        new.safety.heartbeat = self.cp.safety.heartbeat
        new.safety.estop = self.cp.safety.estop
        new.comp.reset_seq = self.cp.comp.reset_seq
        self.cp.data[:] = new.data  # in place: the runner and the tick hold this record
        self.cfg = cfg

    def set_compensator_range(self, ratio_min: float, ratio_max: float) -> None:
        """Clamp of R_c (the thesis's 0.9 .. 1.1; the EMA's dwells widen it)."""
        if not (0 < ratio_min <= 1.0 <= ratio_max < 100):
            raise InputError(f"compensator range [{ratio_min:g}, {ratio_max:g}] must hold 1")
        self.cp.comp.rc_min = ratio_min
        self.cp.comp.rc_max = ratio_max

    def set_signal(self, sig: Signal) -> None:
        """Generator settings; the kind may change only while no signal runs."""
        sig.validate(self.cfg)
        kind = KIND_NAME[int(self.cp.gen.kind)]
        if self.running and sig.kind != kind:
            raise InputError(f"stop the {kind} signal before switching to {sig.kind}")
        start = self.cp.gen.t0
        _write_signal(self.cp, sig)
        self.runner.waveform = (np.ascontiguousarray(sig.waveform, dtype=float)
                                if sig.kind == "wave" else None)
        self.cp.gen.t0 = start
        if sig.kind == "step":
            # shaped to the limits: peak reference acceleration = limits.max_acceleration
            self.cp.gen.step_rise = step_rise_s(self.cfg, sig.amplitude_m)
        self.note("signal", f"signal {sig.kind}: amplitude {sig.amplitude_m * 1e3:g} mm, "
                    f"frequency {sig.frequency_hz:g} Hz, offset {sig.offset_m * 1e3:g} mm")

    def start_signal(self) -> None:
        """Start the generator (sine fades in; a step is applied now)."""
        why = self.why_cannot_move()
        if why is not None:
            raise InputError(f"start refused: {why}")
        self.cp.gen.t0 = self.time_s
        self.cp.gen.run = True
        self.note("signal", "signal started")

    def stop_signal(self) -> None:
        """Stop the generator (a sine fades out over whole cycles)."""
        self.cp.gen.run = False
        self.note("signal", "signal stop requested")

    def start_motion(self) -> None:
        """CONTROL, manifold ON, servovalve ON — the usual start sequence (no motion yet)."""
        self.enter_control()
        self.set_manifold(True)
        self.set_valve(True)

    def close_loop(self, offset_m: float = 0.0) -> None:
        """The start of a run: 0.1 s at rest, :meth:`start_motion`, the rig's settle after
        the manifold opens (:meth:`Rig.settle_after_manifold_s`), then the offset
        approached at the generator's offset rate and held (``free``, ``modal run``, the
        calibration's replay)."""
        self.advance(0.1)
        self.start_motion()
        self.advance(self.rig.settle_after_manifold_s())
        if offset_m:
            self.set_signal(Signal("hold", offset_m=offset_m))
            self.advance(abs(offset_m) / self.cfg.generator.offset_rate_m_s + 0.2)

    def shutdown(self) -> None:
        """Stop the signal, wait for it to end, go to CONFIGURE, leave the rig safe."""
        if self.running and not self.tripped:
            self.stop_signal()
            self.run_until(lambda c: not c.running, timeout_s=60.0)
        self.enter_configure()
        if self.opening is not None:
            self.run_until(lambda c: c.opening is None, timeout_s=60.0)
            if self.opening is not None:  # never at rest: open regardless when leaving
                self._open_configure()
        self.advance(0.1)
        self.rig.safe()

    # ---- running --------------------------------------------------------------------------
    def add_listener(self, fn: Callable[[np.ndarray], None]) -> None:
        """Also call ``fn(block)`` for every block (UI streams)."""
        self._listeners.append(fn)

    def add_before_block(self, fn: Callable[[], None]) -> None:
        """Call ``fn()`` before every block (a UI applies its queued commands there)."""
        self._before.append(fn)

    def start_capture(self) -> None:
        """Keep the blocks from now on in memory (a dwell's data)."""
        self._capture = []

    def stop_capture(self) -> np.ndarray:
        """The captured samples (``RECORD_FIELDS`` rows)."""
        blocks, self._capture = self._capture or [], None
        names = self.rig.record_fields
        return Block(np.concatenate(blocks, axis=1) if blocks else np.empty((len(names), 0)),
                     names)

    def _one_block(self) -> np.ndarray:
        self._before_block()
        block, said = self.runner.block()
        return self._after_block(block, said)

    def _before_block(self) -> None:
        """What runs before each block: the before-block hooks (a UI's queued commands)."""
        for fn in self._before:
            fn()

    def _after_block(self, block: np.ndarray, said: list[str]) -> np.ndarray:
        """What follows each block: host-fault and rig events, the trip check, a pending
        opening of the loop, the capture and the listeners."""
        for msg in said:
            self.note("fault", msg)
        for kind, msg, t in self.rig.pop_events():
            self.note(kind, msg, t=t)
        self._check_trip(self.rig.trip_cause())
        if self._pending_open is not None:
            self._apply_pending_open()
            if self._pending_open is None and self._then_manifold_off:
                self._then_manifold_off = False
                if not self.tripped:
                    self.cp.manifold_on = False
                    self.note("manifold", "manifold OFF")
        self.last_block = block
        if self._capture is not None:
            self._capture.append(block)
        if self.on_block is not None:
            self.on_block(block)
        for fn in self._listeners:
            fn(block)
        return block

    def _check_trip(self, cause: tuple[str, str, float] | None = None) -> None:
        """Note a newly latched trip; ``cause`` is the rig's own trip of this block
        (:meth:`~hydromodal.rig.base.Rig.trip_cause`): it reached the tick as the E-stop
        line, so a hardware-line E-stop latched now is named after it."""
        code = self.cs.safety.trip
        if code != TRIP_NONE and self._last_trip == TRIP_NONE:
            name = TRIP_NAMES.get(int(code), f"trip-{int(code)}")
            v1, v2 = float(self.cs.safety.trip_v1), float(self.cs.safety.trip_v2)
            t_trip = float(self.cs.safety.trip_t)
            msg = trip_message(name, v1, v2)
            # the line (not the UI's button), raised by the rig's own cause
            if cause is not None and name == "estop" and v1 < 0.5:
                name, msg, cause = cause[0], cause[1], None
                self._trip_named = (int(code), t_trip, name)
            self.note(name, msg, v1, v2, trip=True, t=t_trip)
            self.cp.mode = CONFIGURE
            self.cp.gen.run = False
            self.cp.valve_on = False
            self.cp.manifold_on = False
        if cause is not None:  # a trip was latched already: the rig's cause is an event
            self.note(cause[0], cause[1], t=cause[2])
        self._last_trip = code

    def advance(self, seconds: float) -> None:
        """Run the loop for ``seconds`` of controller time (paced if realtime)."""
        n_blocks = max(1, math.ceil(seconds / (self.block_ticks * self.dt) - 1e-9))
        for _ in range(n_blocks):
            self._one_block()

    def run_until(self, predicate: Callable[[Controller], bool], timeout_s: float) -> bool:
        """Advance block by block until ``predicate(self)`` or the timeout; True if met."""
        t_end = self.time_s + timeout_s
        while self.time_s < t_end - 1e-12:
            if predicate(self):
                return True
            if self.tripped and not predicate(self):
                # a trip ends any wait except one that waits for the trip
                return False
            self._one_block()
        return predicate(self)

