"""The slow side: state machine of Appendix A-VI, validated commands, events, pacing.

:class:`Controller` owns the controller's parameter/state arrays and a rig.  Between
blocks of ticks (10 ms by default) it applies the operator's commands to ``cp`` (a
settings snapshot the tick reads), beats the heartbeat, reads the trip latch and
records events.  The ticks themselves run in compiled code: in one call per block on
the simulated rig, or one call per sample around the rig's ``read``/``write``.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field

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
from hydromodal.control.tick import CONFIGURE, CONTROL, tick
from hydromodal.errors import InputError
from hydromodal.rig.base import N_RECORD, Rig
from hydromodal.rig.simulated import RIG_FAULTS, SimulatedRig, record_sample

CONTROLLER_FAULTS = ("gain-jump", "heartbeat")
FAULT_KINDS = tuple(sorted((*RIG_FAULTS, *CONTROLLER_FAULTS)))


@dataclass
class Event:
    """Something that happened: a trip, a state change, an operator command."""

    time_s: float
    kind: str
    message: str
    value1: float = math.nan
    value2: float = math.nan
    trip: bool = False

    def to_json(self) -> dict:
        """JSON-ready dict (NaN as null)."""
        d = {"time_s": self.time_s, "kind": self.kind, "message": self.message,
             "trip": self.trip}
        for k in ("value1", "value2"):
            v = getattr(self, k)
            d[k] = None if not math.isfinite(v) else v
        return d


@dataclass
class LoopTiming:
    """Loop-timing indicators (the thesis's "FPGA time" and "cycle time")."""

    blocks: int = 0
    ticks: int = 0
    block_wall_s: list[float] = field(default_factory=list)
    overruns: int = 0  #: paced blocks/samples that started more than a period late
    max_lateness_s: float = 0.0
    #: measured sample periods of the sample-paced loop [s] (most recent 2e6)
    periods: np.ndarray = field(default_factory=lambda: np.empty(2_000_000))
    n_periods: int = 0

    def add_period(self, p: float) -> None:
        """Record one measured sample period."""
        self.periods[self.n_periods % self.periods.size] = p
        self.n_periods += 1

    def period_stats(self, nominal_s: float) -> dict:
        """Statistics of the measured sample periods (the thesis's cycle-time indicator)."""
        n = min(self.n_periods, self.periods.size)
        if n == 0:
            return {}
        p = self.periods[:n]
        q = np.percentile(p, [50, 99, 99.9])
        return {"samples": int(n), "mean_us": float(np.mean(p) * 1e6),
                "std_us": float(np.std(p) * 1e6), "p50_us": float(q[0] * 1e6),
                "p99_us": float(q[1] * 1e6), "p999_us": float(q[2] * 1e6),
                "max_us": float(np.max(p) * 1e6),
                "p99_jitter_us": float(np.percentile(np.abs(p - nominal_s), 99) * 1e6)}

    def summary(self) -> dict:
        """Mean/p99 wall time per tick and block, overruns."""
        w = np.asarray(self.block_wall_s[-10000:])
        per_tick = float(np.sum(w) / max(self.ticks, 1)) if w.size else math.nan
        return {
            "blocks": self.blocks,
            "ticks": self.ticks,
            "mean_tick_us": per_tick * 1e6,
            "p99_block_ms": float(np.percentile(w, 99) * 1e3) if w.size else None,
            "overruns": self.overruns,
            "max_lateness_ms": self.max_lateness_s * 1e3,
        }


def parse_fault(text: str) -> tuple[str, float, float | None]:
    """``KIND@TIME_S`` or ``KIND@TIME_S=VALUE`` -> ``(kind, time, value)``."""
    try:
        kind, rest = text.split("@", 1)
        value = None
        if "=" in rest:
            rest, v = rest.split("=", 1)
            value = float(v)
        t = float(rest)
    except ValueError:
        raise InputError(f"--fault {text!r}: use KIND@TIME_S (e.g. estop@2.5)") from None
    if kind not in FAULT_KINDS:
        raise InputError(f"--fault {text!r}: unknown kind {kind!r} "
                         f"(known: {', '.join(FAULT_KINDS)})")
    if not (math.isfinite(t) and t >= 0):
        raise InputError(f"--fault {text!r}: time must be >= 0 s")
    if value is not None and not math.isfinite(value):
        raise InputError(f"--fault {text!r}: value must be finite")
    return kind, t, value


class Controller:
    """Supervisor of one rig.

    Parameters
    ----------
    cfg
        Validated configuration; its controller gains are the defaults restored on
        entering CONTROL (§2.4.2).
    rig
        A :class:`~hydromodal.rig.base.Rig`; the simulated rig by default.
    faults
        Fault specifications ``(kind, time_s[, value])`` (:data:`FAULT_KINDS`).
    realtime
        Pace the blocks to the wall clock (interactive use).
    block_s
        Slow-side period.
    on_block
        Called with each recorded block (``RECORD_FIELDS`` rows), e.g. a recorder.
    """

    def __init__(self, cfg: RigConfig, rig: Rig | None = None, faults=(),
                 realtime: bool = False, block_s: float = 0.01,
                 on_block: Callable[[np.ndarray], None] | None = None,
                 model: str = "nonlinear", per_sample: bool = False) -> None:
        self.cfg = cfg
        rig_faults, self._ctl_faults = [], []
        for f in faults:
            (self._ctl_faults if f[0] in CONTROLLER_FAULTS else rig_faults).append(f)
        self.rig = rig if rig is not None else SimulatedRig(cfg, model, rig_faults)
        if rig is not None and rig_faults:
            if not isinstance(rig, SimulatedRig):
                raise InputError("rig faults can only be injected into the simulated rig")
            for f in rig_faults:
                rig.inject(*f)
        self.cp = controller_params(cfg, runtime=True)
        self.cs = controller_state()
        if hasattr(self.rig, "bind"):
            self.rig.bind(self.cp)
        self.rig.open()
        self.realtime = realtime
        self.per_sample = per_sample
        self.block_ticks = max(1, round(block_s * cfg.controller.rate_hz))
        self.dt = 1.0 / cfg.controller.rate_hz
        self.events: list[Event] = []
        self.timing = LoopTiming()
        self.on_block = on_block
        self._listeners: list[Callable[[np.ndarray], None]] = []
        self._before: list[Callable[[], None]] = []
        self._capture: list[np.ndarray] | None = None
        self._heartbeat_alive = True
        self._last_trip = TRIP_NONE
        self._t_wall0: float | None = None
        self._deadline: float | None = None
        self._last_start = 0.0
        self._sim_t0 = 0.0
        self.compensator_on = False
        self._pending_open: str | None = None
        self._then_manifold_off = False
        self.analysis = "free"
        self.last_block: np.ndarray | None = None
        self.waveform: np.ndarray | None = None  # one period of a "wave" signal

    # ---- state ---------------------------------------------------------------------------
    @property
    def time_s(self) -> float:
        """Controller time [s]."""
        return float(self.cs.t)

    @property
    def mode(self) -> str:
        """``"CONTROL"`` or ``"CONFIGURE"`` (the active state)."""
        return "CONTROL" if self.cs.mode == CONTROL else "CONFIGURE"

    @property
    def tripped(self) -> str | None:
        """Name of the latched trip, or ``None``."""
        code = int(self.cs.safety.trip)
        return TRIP_NAMES.get(code) if code else None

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

    def status(self) -> dict:
        """Everything an operator panel shows (SI units)."""
        cs, cp = self.cs, self.cp
        return {
            "time_s": self.time_s,
            "mode": self.mode,
            "requested_mode": "CONTROL" if cp.mode == CONTROL else "CONFIGURE",
            "trip": self.tripped,
            "valve_on": self.valve_on,
            "manifold_on": self.manifold_on,
            "compensator_on": self.compensator_on,
            "analysis": self.analysis,
            "running": self.running,
            "moving": self.moving,
            "opening": self.opening,
            "reference_m": float(cs.ref),
            "feedback_m": float(cs.fb),
            "error_m": float(cs.err),
            "command_v": float(cs.u),
            "compensation_ratio": float(cs.comp.rc),
            "compensator_converged": bool(cs.comp.converged),
            "compensator_error": float(cs.comp.err),
            "cycles": int(cs.gen.cycles),
            "kp": float(cp.pid.kp),
            "ti_s": float(cp.pid.ti),
            "td_s": float(cp.pid.td),
            "signal": {
                "kind": KIND_NAME[int(cp.gen.kind)],
                "amplitude_m": float(cp.gen.amp),
                "frequency_hz": float(cp.gen.freq),
                "offset_m": float(cp.gen.offset),
            },
            "timing": self.timing.summary(),
        }

    def _event(self, kind: str, message: str, v1: float = math.nan, v2: float = math.nan,
               trip: bool = False, t: float | None = None) -> Event:
        ev = Event(self.time_s if t is None else t, kind, message, v1, v2, trip)
        self.events.append(ev)
        return ev

    # ---- operator commands (validated; nothing changes when refused) -----------------------
    def enter_control(self) -> None:
        """CONFIGURE -> CONTROL; restores the default PID gains (§2.4.2)."""
        if self.tripped:
            raise InputError(f"trip '{self.tripped}' is latched: reset it in CONFIGURE first")
        if self._pending_open == "configure":
            self._pending_open = None
            self._then_manifold_off = False
            self._event("state", "CONFIGURE request withdrawn: staying in CONTROL")
            return
        c = self.cfg.controller
        set_gains(self.cp, c.kp, c.ti_s, c.td_s)
        self.cp.mode = CONTROL
        self.cp.gen.run = False  # entering CONTROL never starts a signal
        self._event("state", f"CONTROL requested (default gains Kp {c.kp:g}, Ti {c.ti_s:g} s, "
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
        self._event("state", f"{what} requested while moving: the signal fades out first, "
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
        self._event("state", "CONFIGURE requested")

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
                self._event("valve", "servovalve OFF request withdrawn: the valve stays ON")
                return
            if not self.running:
                self.cp.gen.run = False  # a stale Start never starts motion
            self.rig.arm()  # RigError (sensor, pressure, E-stop) refuses before motion
            self.cp.valve_on = True
            self._event("valve", "servovalve ON")
            return
        if self.cp.valve_on and self._defer_open("valve", "servovalve OFF"):
            return
        self._open_valve()

    def _open_valve(self) -> None:
        self._pending_open = None
        self.cp.gen.run = False
        self.cp.valve_on = False
        self._event("valve", "servovalve OFF")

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
            self._event("manifold", "manifold ON")
            return
        if self.cp.valve_on and self.cp.mode == CONTROL:
            if self._defer_open("valve", "manifold OFF (servovalve OFF first)"):
                self._then_manifold_off = True
                return
            self._open_valve()
        self.cp.manifold_on = False
        self._event("manifold", "manifold OFF")

    def set_compensator(self, on: bool) -> None:
        """Amplitude compensator switch (item 3)."""
        self.cp.comp.on = bool(on)
        self.compensator_on = on
        self._event("compensator", "compensator ON" if on else "compensator OFF")

    def reset_compensator(self) -> None:
        """R_c back to 1 (a new mode)."""
        self.cp.comp.reset_seq += 1

    def estop(self, source: str = "operator") -> None:
        """Emergency stop: latched trip in the next tick (command 0 V, manifold off)."""
        self.cp.safety.estop = True
        self._event("estop", f"emergency stop pressed ({source})")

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
        self._event("reset", "trip reset, E-stop released")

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
        self._event("gains", f"gains Kp {kp:g}, Ti {ti:g} s, Td {td:g} s")

    def reconfigure(self, cfg: RigConfig) -> None:
        """Adopt a configuration that differs in sequencer and compensator settings only
        (what the EMA's dwell plan changes); the rig, gains and limits stay."""
        self.cfg = cfg
        self.cp.comp.rc_min = cfg.compensator.ratio_min
        self.cp.comp.rc_max = cfg.compensator.ratio_max

    def set_signal(self, sig: Signal) -> None:
        """Generator settings; the kind may change only while no signal runs."""
        sig.validate(self.cfg)
        kind = KIND_NAME[int(self.cp.gen.kind)]
        if self.running and sig.kind != kind:
            raise InputError(f"stop the {kind} signal before switching to {sig.kind}")
        start = self.cp.gen.t0
        _write_signal(self.cp, sig)
        self.waveform = (np.ascontiguousarray(sig.waveform, dtype=float)
                         if sig.kind == "wave" else None)
        self.cp.gen.t0 = start
        if sig.kind == "step":
            # shaped to the limits: peak reference acceleration = limits.max_acceleration
            self.cp.gen.step_rise = step_rise_s(self.cfg, sig.amplitude_m)
        self._event("signal", f"signal {sig.kind}: amplitude {sig.amplitude_m * 1e3:g} mm, "
                    f"frequency {sig.frequency_hz:g} Hz, offset {sig.offset_m * 1e3:g} mm")

    def start_signal(self) -> None:
        """Start the generator (sine fades in; a step is applied now)."""
        why = self.why_cannot_move()
        if why is not None:
            raise InputError(f"start refused: {why}")
        self.cp.gen.t0 = self.time_s
        self.cp.gen.run = True
        self._event("signal", "signal started")

    def stop_signal(self) -> None:
        """Stop the generator (a sine fades out over whole cycles)."""
        self.cp.gen.run = False
        self._event("signal", "signal stop requested")

    def start_motion(self) -> None:
        """CONTROL, manifold ON, servovalve ON — the usual start sequence (no motion yet)."""
        self.enter_control()
        self.set_manifold(True)
        self.set_valve(True)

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
        return np.concatenate(blocks, axis=1) if blocks else np.empty((N_RECORD, 0))

    def _apply_controller_faults(self) -> None:
        t = self.time_s
        for f in list(self._ctl_faults):
            kind, when = f[0], f[1]
            if t + 1e-12 < when:
                continue
            self._ctl_faults.remove(f)
            if kind == "gain-jump":
                kp = f[2] if len(f) > 2 and f[2] is not None else 400.0
                self.cp.pid.kp = kp  # bypasses validation: an unstable gain typed in
                self._event("fault", f"injected gain-jump: Kp {kp:g}")
            elif kind == "heartbeat":
                self._heartbeat_alive = False
                self._event("fault", "injected heartbeat loss: supervisor stalls")

    def _one_block(self) -> np.ndarray:
        for fn in self._before:
            fn()
        self._apply_controller_faults()
        self.rig.service()
        if self._heartbeat_alive:
            self.cp.safety.heartbeat += 1
        n = self.block_ticks
        w0 = time.perf_counter()
        block = None if self.per_sample else self.rig.run_block(self.cs, self.cp, n,
                                                                  wave=self.waveform)
        if block is None:
            block = self._per_sample(n)
        wall = time.perf_counter() - w0
        tm = self.timing
        tm.blocks += 1
        tm.ticks += n
        tm.block_wall_s.append(wall)
        if len(tm.block_wall_s) > 20000:
            del tm.block_wall_s[:10000]
        self._check_trip()
        if self._pending_open is not None:
            self._apply_pending_open()
            if self._pending_open is None and self._then_manifold_off:
                self._then_manifold_off = False
                if not self.tripped:
                    self.cp.manifold_on = False
                    self._event("manifold", "manifold OFF")
        self.last_block = block
        if self._capture is not None:
            self._capture.append(block)
        if self.on_block is not None:
            self.on_block(block)
        for fn in self._listeners:
            fn(block)
        return block

    def _per_sample(self, n: int) -> np.ndarray:
        """read -> tick -> write once per sample (the hardware path); paced if realtime.

        Pacing busy-waits on ``perf_counter`` deadlines one period apart; the measured
        period is what the tick receives as its cycle time (and trips on if too long).
        """
        out = np.full((N_RECORD, n), math.nan)
        cs, cp, rig, dt, tm = self.cs, self.cp, self.rig, self.dt, self.timing
        clock = time.perf_counter
        nan = math.nan  # plant truth is not measured on this path
        for j in range(n):
            period = dt
            if self.realtime:
                if self._deadline is None:
                    self._deadline = clock()
                    self._last_start = self._deadline - dt
                while True:
                    now = clock()
                    if now >= self._deadline:
                        break
                period = now - self._last_start
                self._last_start = now
                late = now - self._deadline
                if late > dt:
                    tm.overruns += 1
                    if late > 1.0:  # resynchronise after a long stall
                        self._deadline = now
                if late > tm.max_lateness_s:
                    tm.max_lateness_s = late
                self._deadline += dt
                tm.add_period(period)
            m = rig.read()
            u = tick(cs, cp, m.lvdt_v, m.supply_pa, max(m.cycle_s, period),
                     1.0 if m.estop_pressed else 0.0, self.waveform)
            rig.write(u, cs.manifold)
            record_sample(out, j, m.time_s, cs, u, m.valve_current_a, m.supply_pa,
                          float(m.manifold_on), nan, nan, nan, nan)
        return out

    def _check_trip(self) -> None:
        code = self.cs.safety.trip
        if code != TRIP_NONE and self._last_trip == TRIP_NONE:
            name = TRIP_NAMES.get(int(code), f"trip-{int(code)}")
            v1, v2 = float(self.cs.safety.trip_v1), float(self.cs.safety.trip_v2)
            self._event(name, _trip_message(name, v1, v2), v1, v2, trip=True,
                        t=float(self.cs.safety.trip_t))
            self.cp.mode = CONFIGURE
            self.cp.gen.run = False
            self.cp.valve_on = False
            self.cp.manifold_on = False
        self._last_trip = code

    def advance(self, seconds: float) -> None:
        """Run the loop for ``seconds`` of controller time (paced if realtime)."""
        n_blocks = max(1, math.ceil(seconds / (self.block_ticks * self.dt) - 1e-9))
        for _ in range(n_blocks):
            self._paced(self._one_block)

    def _paced(self, fn: Callable[[], object]) -> None:
        if not self.realtime or self.per_sample:
            fn()  # unpaced, or paced sample by sample inside the block
            return
        if self._t_wall0 is None:
            self._t_wall0 = time.perf_counter()
            self._sim_t0 = self.time_s
        fn()
        due = self._t_wall0 + (self.time_s - self._sim_t0)
        now = time.perf_counter()
        if now < due:
            time.sleep(due - now)
        else:
            late = now - due
            if late > self.block_ticks * self.dt:
                self.timing.overruns += 1
            self.timing.max_lateness_s = max(self.timing.max_lateness_s, late)

    def run_until(self, predicate: Callable[[Controller], bool], timeout_s: float) -> bool:
        """Advance block by block until ``predicate(self)`` or the timeout; True if met."""
        t_end = self.time_s + timeout_s
        while self.time_s < t_end - 1e-12:
            if predicate(self):
                return True
            if self.tripped and not predicate(self):
                # a trip ends any wait except one that waits for the trip
                return False
            self._paced(self._one_block)
        return predicate(self)


def _trip_message(name: str, v1: float, v2: float) -> str:
    if name == "stroke":
        return f"position {v1 * 1e3:.2f} mm beyond the soft limit {v2 * 1e3:.2f} mm"
    if name == "following-error":
        return f"following error {v1 * 1e3:.2f} mm beyond {v2 * 1e3:.2f} mm"
    if name == "acceleration":
        return f"acceleration {v1:.2f} m/s^2 beyond {v2:.2f} m/s^2"
    if name == "supply-pressure":
        return f"supply pressure {v1 * 1e-6:.2f} MPa outside the range (limit {v2 * 1e-6:.2f})"
    if name == "lvdt-range":
        return f"LVDT reading {v1:.3f} V at the conditioner rail ({v2:g} V): signal lost"
    if name == "lvdt-nan":
        return "LVDT reading is not a number: acquisition lost"
    if name == "lvdt-stuck":
        return f"LVDT reading frozen at {v1:.4f} V while the valve current is {v2 * 1e3:.2f} mA"
    if name == "valve-saturation":
        return f"valve current {v1 * 1e3:.1f} mA saturated (Isat {v2 * 1e3:.0f} mA) too long"
    if name == "overrun":
        return f"loop cycle {v1 * 1e3:.1f} ms beyond {v2 * 1e3:.1f} ms"
    if name == "heartbeat":
        return f"no supervisor heartbeat for {v1:.3f} s (limit {v2:.3f} s)"
    if name == "estop":
        return "emergency stop (hardware line)" if v2 > 0.5 else "emergency stop"
    return name
