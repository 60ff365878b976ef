"""The front panel's model: one controller driven by a loop thread, commands from clients.

The loop thread owns the :class:`~hydromodal.runtime.controller.Controller` and advances
it block by block, paced to the wall clock.  Clients never touch it directly: a command
is a closure queued to the loop, run between two blocks (``Controller.add_before_block``),
and its result or refusal handed back through a future.  The loop never waits for a
client; the E-stop is additionally written straight into the settings array so that it
acts in the next tick even if the queue were slow.

Streaming: every block is decimated to the stream rate (≤ 1000 Hz) into a bounded ring
(the thesis's FIFO, 10 000 elements); WebSocket senders drain it.

Control lives with a live stream: the controlling client's page acknowledges the stream
frames it has drawn (:meth:`Panel.heartbeat`).  Between two blocks the loop thread checks
that the newest acknowledged frame is younger than :data:`GRACE_S`; if not (the tab was
closed, the client stopped reading, control was taken over HTTP alone) the signal fades
out, the position is held and control is free for anyone to take.

Any exception in the loop thread (a full disk under the recorder included) latches the
E-stop, stops the recording with what was written, names the cause in an event and in the
status (``loop_error``), and the loop goes on ticking in the tripped state.
"""

from __future__ import annotations

import dataclasses
import errno
import itertools
import math
import queue
import secrets
import threading
import time
from collections import deque
from concurrent.futures import Future
from pathlib import Path
from typing import Any

import numpy as np

from hydromodal.config import RigConfig, config_from_dict
from hydromodal.control.params import Signal
from hydromodal.errors import HydromodalError, InputError
from hydromodal.runtime.controller import Controller
from hydromodal.runtime.plan import Plan, PlanError, parse_plan
from hydromodal.runtime.recorder import Recorder
from hydromodal.runtime.sequencer import Sequencer

FIFO_SIZE = 10_000
MAX_STREAM_HZ = 1000.0
G = 9.80665
#: a controlling client whose stream has not been acknowledged this long loses control
#: (its signal fades out); a page reload reconnects and acknowledges well within it
GRACE_S = 5.0


class Panel:
    """State shared by every client of one rig."""

    def __init__(self, cfg: RigConfig, runs_dir: str | Path = "runs", realtime: bool = True,
                 controller: Controller | None = None) -> None:
        self.cfg = cfg
        self.runs_dir = Path(runs_dir)
        self.ctl = controller or Controller.on_twin(cfg, realtime=realtime)
        self._attach(self.ctl)
        self._cmds: queue.Queue = queue.Queue()
        self.fifo: deque = deque(maxlen=FIFO_SIZE)
        self.seq = 0
        self.fifo_overflows = 0
        self.stream_hz = 200.0
        self._decim_phase = 0
        self.plan: Plan | None = None
        self.plan_name = ""
        self.sequencer: Sequencer | None = None
        self.results: list[dict] = []
        self.modal_progress: dict = {}
        self._modal_requested = False
        self.recorder: Recorder | None = None
        self.recording_name = ""
        self._rec_event0 = 0
        self.controlling: str | None = None
        self.grace_s = GRACE_S
        self._control_alive = 0.0  # monotonic time of the newest acknowledged frame
        self._control_lock = threading.Lock()
        self.loop_error: str | None = None
        self._last_loop_cause: str | None = None
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._loop, name="hydromodal-loop", daemon=True)
        self.last_block_wall = time.time()
        self.stream_times: deque = deque(maxlen=200)
        #: other tests on this desk that move an exciter (the EMA page's run): each has
        #: ``moving``, ``press_estop()``, ``estop_latched()``, ``client_lost()`` and
        #: ``close()``; the E-stop reaches them, a lost (or released) controlling client
        #: stops them, and the controller page's commands that move are refused while
        #: one moves (docs/model-notes.md §39)
        self.jobs: list = []

    def _attach(self, ctl: Controller) -> None:
        ctl.add_before_block(self._apply_pending)
        ctl.add_listener(self._on_block)

    # ---- loop thread -------------------------------------------------------------------
    def start(self) -> None:
        """Start the loop thread."""
        self._thread.start()

    def close(self) -> None:
        """Leave the rig safe and stop the loop."""
        try:
            self.call(lambda: self._safe_stop(), timeout=5.0)
        except Exception:  # noqa: BLE001 - shutting down regardless
            pass
        for job in self.jobs:  # a test on this desk ends first (faded out, files closed)
            try:
                job.close()
            except Exception:  # noqa: BLE001 - shutting down regardless
                pass
        self._stop.set()
        self._thread.join(timeout=5.0)
        if self.recorder is not None:
            self._close_recording()

    def _loop(self) -> None:
        while not self._stop.is_set():
            try:
                if self._modal_requested:
                    self._modal_requested = False
                    self._run_modal()
                else:
                    self.ctl.advance(self.ctl.block_ticks * self.ctl.dt)
            except Exception as exc:  # noqa: BLE001 - any failure trips, nothing dies silently
                self._loop_failed(exc)

    def _loop_failed(self, exc: BaseException) -> None:
        """Trip safely on a loop-thread exception: E-stop latched in the next tick, the
        recording closed with what was written, the cause shown; every test on this desk
        is E-stopped too (the EMA page's runs on its own controller)."""
        self.ctl.press_estop()
        for job in self.jobs:
            try:
                job.press_estop()
            except Exception:  # noqa: BLE001 - the panel's own E-stop is written regardless
                pass
        if isinstance(exc, OSError) and exc.errno == errno.ENOSPC:
            cause = f"disk full ({exc.strerror or exc})"
        else:
            cause = f"{type(exc).__name__}: {exc}".splitlines()[0][:200]
        recording = self.recording_name if self.recorder is not None else None
        if cause != self._last_loop_cause:  # noted once, not once per failing block
            self._last_loop_cause = cause
            self.loop_error = cause + (f"; recording {recording} stopped" if recording
                                       else "")
            try:  # noted before the recording closes: the file names its own end
                self.ctl.estop(f"control-loop error: {self.loop_error}")
            except Exception:  # noqa: BLE001 - the word is set regardless
                pass
        if recording is not None:
            kept = self._close_recording(failed=True)
            self.loop_error += f" ({kept})"
        if self.sequencer is not None:
            self.sequencer.abort()
        time.sleep(0.01)  # a failure that repeats every block does not spin the CPU

    def _close_recording(self, failed: bool = False) -> str:
        """Detach and close the recorder; what it says it kept."""
        rec = self.recorder
        self.ctl.on_block = None
        if rec is None:
            return ""
        # "recording" stays shown until the file is final (closed, repacked, unlocked):
        # a client that sees it end may read the file at once
        try:
            try:
                rec.add_events(self.ctl.events[self._rec_event0:])
            except Exception:  # noqa: BLE001
                pass
            try:
                rec.close()
                return f"{rec.n} samples kept"
            except Exception as exc:  # noqa: BLE001 - the disk may still be full
                try:
                    rec.f.close()
                except Exception:  # noqa: BLE001
                    pass
                return f"closed incomplete: {type(exc).__name__}"
        finally:
            self.recorder = None

    def _apply_pending(self) -> None:
        if self.controlling is not None and \
                time.monotonic() - self._control_alive > self.grace_s:
            self._lose_control(self.controlling)
        while True:
            try:
                fn, fut = self._cmds.get_nowait()
            except queue.Empty:
                return
            if fut.set_running_or_notify_cancel():
                try:
                    fut.set_result(fn())
                except Exception as exc:  # noqa: BLE001 - handed back to the client
                    fut.set_exception(exc)

    def call(self, fn, timeout: float = 2.0) -> Any:
        """Run ``fn`` in the loop thread between two blocks; return its result."""
        if threading.current_thread() is self._thread or not self._thread.is_alive():
            return fn()
        fut: Future = Future()
        self._cmds.put((fn, fut))
        return fut.result(timeout=timeout)

    def _on_block(self, block: np.ndarray) -> None:
        self.last_block_wall = time.time()
        step = max(1, round(self.cfg.controller.rate_hz / self.stream_hz))
        idx = np.arange((-self._decim_phase) % step, block.shape[1], step)
        self._decim_phase = (self._decim_phase + block.shape[1]) % step
        if idx.size:
            rows = block[["time", "reference", "feedback", "error", "command",
                          "valve_current"]][:, idx].T
            wall = self.last_block_wall
            for r in rows.tolist():
                self.seq += 1
                self.fifo.append((self.seq, wall, *r))

    def since(self, last_seq: int, max_n: int = 5000) -> tuple[list, int, int, bool]:
        """Samples after ``last_seq`` for one client: ``(rows, new_last, remaining, lost)``.

        Each row is ``[wall, t, ref, fb, err, u, i]``.  ``remaining`` is what is still
        queued for this client after this batch; ``lost`` is true when the client fell so
        far behind that the FIFO overwrote samples it had not received (overflow).
        """
        fifo = self.fifo
        try:
            newest = fifo[-1][0]
        except IndexError:
            return [], last_seq, 0, False
        # the rows after last_seq are the newest: take them from the newest end only (a
        # copy of the whole FIFO per call made every stream frame cost its fill, up to
        # 10 000 rows: issue 24, the idle panel's CPU creep).  One C-level copy of the
        # tail (the loop thread appends meanwhile), margin for rows appended since
        # ``newest`` was read, widened until it reaches back to last_seq.
        want = max(newest - last_seq, 0) + 64
        while True:
            tail = list(itertools.islice(reversed(fifo), want))  # newest first
            if len(tail) < want or tail[-1][0] <= last_seq + 1:
                break
            want *= 2
        if not tail:
            return [], last_seq, 0, False
        tail.reverse()
        first = tail[0][0]  # the FIFO's oldest row whenever the client is behind it
        lost = last_seq < first - 1 and last_seq > 0
        start = max(0, last_seq - first + 1)
        batch = tail[start:start + max_n]
        new_last = batch[-1][0] if batch else last_seq
        remaining = tail[-1][0] - new_last
        if lost:
            self.fifo_overflows += 1
        self.stream_times.append(time.time())
        return [list(r[1:]) for r in batch], new_last, remaining, lost

    # ---- modal analysis ------------------------------------------------------------------
    def _run_modal(self) -> None:
        plan = self.plan
        if plan is None:
            return
        self.results = []

        def progress(i, n, phase, info):
            self.modal_progress = {"mode": i, "n_modes": n, "phase": phase,
                                   "frequency_hz": info.get("frequency_hz"),
                                   "amplitude_mm": info.get("amplitude_mm")}

        def on_mode(r):
            self.results.append(r.to_json())
            if self.recorder is not None:
                self.recorder.add_mode(r.recorder_row())

        self.sequencer = Sequencer(self.ctl, compensate=True, progress=progress, on_mode=on_mode)
        try:
            self.sequencer.run(plan)
        except HydromodalError as exc:
            self.ctl.note("modal", f"modal analysis stopped: {exc}")
        finally:
            self.sequencer = None
            self.modal_progress = {**self.modal_progress, "phase": "finished"}

    # ---- commands (called from client threads) ---------------------------------------------
    def take_control(self, client: str) -> None:
        """Become the controlling client (one at a time).  Control then lasts only while
        this client's stream is acknowledged (:meth:`heartbeat`); a client whose stream
        has been silent for :attr:`grace_s` loses it and anyone may take it."""
        with self._control_lock:
            now = time.monotonic()
            holder = self.controlling
            if holder not in (None, client):
                if now - self._control_alive <= self.grace_s:
                    raise InputError("another client has control: this panel is read-only "
                                     f"(control returns {self.grace_s:g} s after its "
                                     "stream stops)")
                self._lose_control(holder)
            if self.controlling != client:
                self._control_alive = now  # the grace in which its stream must show up
            self.controlling = client

    def heartbeat(self, client: str, frame_time: float) -> None:
        """``client`` acknowledged a stream frame made at ``frame_time`` (monotonic)."""
        if client and client == self.controlling:
            self._control_alive = max(self._control_alive, frame_time)

    def _lose_control(self, client: str) -> None:
        if self.controlling != client:
            return
        self.controlling = None
        for job in self.jobs:  # at once: the loop thread's call below may time out
            try:
                job.client_lost()
            except Exception:  # noqa: BLE001 - the ramp-out below runs regardless
                pass
        try:
            self.call(self._ramp_out)
        except Exception:  # noqa: BLE001
            pass

    def release(self, client: str) -> None:
        """Give control up."""
        with self._control_lock:
            if self.controlling == client:
                self.controlling = None
                for job in self.jobs:  # a test on this desk needs its operator
                    job.client_lost()

    def require(self, client: str) -> None:
        """Refuse commands from a client that does not have control."""
        if self.controlling != client:
            raise InputError("read-only: take control first (another client may have it)"
                             if self.controlling else "take control first")

    def estop(self, client: str) -> None:
        """Any client may press the E-stop; it acts in the next tick."""
        self.estop_now(client)

    def estop_now(self, client: str) -> None:
        """The E-stop from any thread, waiting for nothing: the settings word is written
        at once (the next tick latches it); the event is noted by the loop thread."""
        self.ctl.press_estop()
        for job in self.jobs:
            job.press_estop()
        source = f"panel {''.join(ch for ch in client[:8] if ch.isprintable())}"
        self._cmds.put((lambda: self.ctl.estop(source), Future()))
        seq = self.sequencer
        if seq is not None:
            seq.abort()

    def estop_latched(self) -> bool:
        """The panel's controller and every test on this desk have latched the E-stop."""
        return self.ctl.tripped is not None and all(j.estop_latched() for j in self.jobs)

    def require_rig_free(self) -> None:
        """Refuse what would move the exciter while a test on this desk moves it."""
        if any(j.moving for j in self.jobs):
            raise InputError("an EMA is running on the rig: abort it on the EMA page first")

    def client_gone(self, client: str) -> None:
        """The controlling client disappeared: ramp out to rest, hold, release control."""
        with self._control_lock:
            self._lose_control(client)

    def _ramp_out(self) -> None:
        for job in self.jobs:
            job.client_lost()
        if self.sequencer is not None:
            self.sequencer.abort()
        if self.ctl.running:
            self.ctl.stop_signal()
        self.ctl.note("panel", "controlling client lost: signal faded out, holding position")

    def _safe_stop(self) -> None:
        if self.sequencer is not None:
            self.sequencer.abort()
        if self.ctl.running:
            self.ctl.stop_signal()

    def command(self, client: str, msg: dict) -> dict:
        """Validate and apply one message from a client; raise InputError if refused."""
        cmd = msg.get("cmd")
        if cmd == "estop":
            self.estop_now(client)
            return {}
        if cmd == "take_control":
            self.take_control(client)
            return {}
        if cmd == "release_control":
            self.release(client)
            return {}
        self.require(client)
        if cmd in ("mode", "valve", "manifold", "signal", "start", "modal_start"):
            self.require_rig_free()
        handler = _COMMANDS.get(cmd) if isinstance(cmd, str) else None
        if handler is None:
            raise InputError(f"unknown command {cmd!r}")
        reply = getattr(self, handler)(cmd, msg)
        return {} if reply is None else reply

    def _cmd_mode(self, cmd: str, msg: dict) -> None:
        """CONTROL or CONFIGURE (a running modal analysis aborted on the way to CONFIGURE)."""
        ctl = self.ctl
        value = _choice(msg, "value", ("control", "configure"))
        if value == "configure" and self.sequencer is not None:
            self.sequencer.abort()  # the mode is reported "aborted", then the loop opens
        self.call(ctl.enter_control if value == "control" else ctl.enter_configure)

    def _cmd_reset(self, cmd: str, msg: dict) -> None:
        """Reset a latched trip."""
        self.call(self.ctl.reset)

    def _cmd_switch(self, cmd: str, msg: dict) -> None:
        """Servovalve, manifold or compensator on or off (valve or manifold off aborts a
        running modal analysis)."""
        ctl = self.ctl
        on = _bool(msg, "on")
        if cmd != "compensator" and not on and self.sequencer is not None:
            self.sequencer.abort()
        fn = {"valve": ctl.set_valve, "manifold": ctl.set_manifold,
              "compensator": ctl.set_compensator}[cmd]
        self.call(lambda: fn(on))

    def _cmd_analysis(self, cmd: str, msg: dict) -> None:
        """Free or modal analysis (modal needs a loaded plan; not while a signal runs)."""
        ctl = self.ctl
        value = _choice(msg, "value", ("free", "modal"))
        if self.sequencer is not None:
            raise InputError("a modal analysis is running: abort it first")
        if value == "modal" and self.plan is None:
            raise InputError("load a modal-analysis file in the Configure tab first")

        def set_analysis():
            if ctl.running:
                raise InputError("stop the signal before switching analysis")
            ctl.analysis = value
        self.call(set_analysis)

    def _cmd_signal(self, cmd: str, msg: dict) -> None:
        """The free analysis's sine or step, mm and Hz at the edge, within the envelope."""
        ctl = self.ctl
        if self.sequencer is not None or ctl.analysis == "modal":
            raise InputError("modal analysis: the signal comes from the plan")
        kind = _choice(msg, "kind", ("sine", "step"))
        amp = _num(msg, "amplitude_mm", -1000, 1000) * 1e-3
        off = _num(msg, "offset_mm", -1000, 1000, default=0.0) * 1e-3
        freq = _num(msg, "frequency_hz", 0, 1000, default=0.0) if kind == "sine" else 0.0
        sig = Signal(kind, amp, freq, off)
        sig.validate(self.cfg)
        if kind == "sine":  # the envelope plans are checked against
            from hydromodal.config.limits import sine_problems

            bad = sine_problems(self.cfg, freq, amp, off)
            if bad:
                raise InputError("; ".join(bad))
        self.call(lambda: ctl.set_signal(sig))

    def _cmd_start(self, cmd: str, msg: dict) -> None:
        """Start the free analysis's signal."""
        if self.ctl.analysis == "modal":
            raise InputError("modal analysis: use modal_start")
        self.call(self.ctl.start_signal)

    def _cmd_stop(self, cmd: str, msg: dict) -> None:
        """Fade the signal out."""
        self.call(self.ctl.stop_signal)

    def _cmd_gains(self, cmd: str, msg: dict) -> None:
        """New PID gains: refused outside their ranges, and when unstable unless confirmed."""
        kp = _num(msg, "kp", -math.inf, math.inf)
        ti = _num(msg, "ti_s", -math.inf, math.inf, allow_inf=True)
        td = _num(msg, "td_s", -math.inf, math.inf)
        from hydromodal.config.limits import bad_gain  # the one check of the gains

        bad = bad_gain(kp, ti, td)
        if bad is not None:
            raise InputError(f"{bad[0]}: {bad[1]}")
        if msg.get("confirm") is not True:
            from hydromodal.runtime.preflight import gain_problem

            bad = gain_problem(self.cfg, kp, ti, td)
            if bad:
                raise InputError(bad + " (send confirm: true to apply them anyway)")
        ctl = self.ctl
        self.call(lambda: ctl.set_gains(kp, ti, td))

    def _cmd_stream_rate(self, cmd: str, msg: dict) -> None:
        """The stream's frame rate [Hz]."""
        self.stream_hz = _num(msg, "hz", 1, MAX_STREAM_HZ)

    def _cmd_config(self, cmd: str, msg: dict) -> None:
        """The Configure tab's fields (an object of them)."""
        values = msg.get("values") or {}
        if not isinstance(values, dict):
            raise InputError("values: an object of configuration fields required")
        self._configure(values)

    def _cmd_plan(self, cmd: str, msg: dict) -> dict:
        """Load a modal-analysis file's text."""
        return self._load_plan(str(msg.get("name") or "plan.txt"), str(msg.get("text", "")))

    def _cmd_modal_start(self, cmd: str, msg: dict) -> None:
        """Ask the loop to start the loaded plan."""
        self._modal_start()

    def _cmd_modal_abort(self, cmd: str, msg: dict) -> None:
        """Abort the running modal analysis and fade its signal out."""
        if self.sequencer is not None:
            self.sequencer.abort()
            self.call(self.ctl.stop_signal)

    def _cmd_record_start(self, cmd: str, msg: dict) -> dict:
        """Start a recording in the runs folder."""
        return self._record_start(str(msg.get("name") or ""))

    def _cmd_record_stop(self, cmd: str, msg: dict) -> dict:
        """Stop the recording."""
        return self._record_stop()

    def _configure(self, values: dict) -> None:
        """Configure tab: ranges, stroke, maximum acceleration (only in CONFIGURE, at rest)."""
        if self.ctl.requested_state == "CONTROL" or self.ctl.state == "CONTROL":
            raise InputError("configuration can only change in the CONFIGURE state")
        # (section, field, scale, lo, hi): an NI board's ranges are at most +-10 V
        fields = {
            "ao_min_v": ("daq", "ao_min_v", 1.0, -10.0, 10.0),
            "ao_max_v": ("daq", "ao_max_v", 1.0, -10.0, 10.0),
            "ai_min_v": ("daq", "ai_min_v", 1.0, -10.0, 10.0),
            "ai_max_v": ("daq", "ai_max_v", 1.0, -10.0, 10.0),
            "lvdt_min_v": ("transducer", "output_min_v", 1.0, -10.0, 10.0),
            "lvdt_max_v": ("transducer", "output_max_v", 1.0, -10.0, 10.0),
            "stroke_mm": ("actuator", "stroke_m", 1e-3, -1e6, 1e6),
            "max_accel_g": ("limits", "max_acceleration_m_s2", G, -1e6, 1e6),
        }
        data = self.cfg.to_dict()
        for key, val in values.items():
            if key not in fields:
                raise InputError(f"unknown configuration field {key!r}")
            sec, name, scale, lo, hi = fields[key]
            v = _num({key: val}, key, lo, hi)
            data[sec][name] = v * scale
        new = config_from_dict(data, "configure tab")

        def apply():
            # the controller's settings change; the rig (its truth) stays as it is
            self.ctl.apply_configuration(new)
            self.ctl.note("config", "configuration changed: " + ", ".join(
                f"{k} = {v}" for k, v in values.items()))
            self.cfg = new
        self.call(apply)

    def _load_plan(self, name: str, text: str) -> dict:
        if self.sequencer is not None or self._modal_requested:
            raise InputError("a modal analysis is running: abort it before loading another "
                             "plan (the recording holds the running plan's text)")
        try:
            plan = parse_plan(text, self.cfg, name)
        except PlanError as exc:
            raise PanelPlanError(exc) from None
        self.plan = plan
        self.plan_name = name
        self.ctl.note("plan", f"modal-analysis file {name}: {len(plan.dwells)} modes")
        return {"modes": [m.to_json() for m in plan.dwells]}

    def _modal_start(self) -> None:
        ctl = self.ctl
        if self.plan is None:
            raise InputError("load a modal-analysis file first")
        if ctl.analysis != "modal":
            raise InputError("select Modal analysis first")
        if self.sequencer is not None or self._modal_requested:
            raise InputError("a modal analysis is already running")
        if ctl.state != "CONTROL" or not ctl.valve_on or not ctl.manifold_on:
            raise InputError("modal analysis needs CONTROL with servovalve and manifold ON")
        if ctl.running:
            raise InputError("stop the running signal first")
        from hydromodal.runtime.preflight import plan_problems

        gains = ctl.gains
        problems = plan_problems(self.cfg, self.plan, lambda f: gains)
        if problems:
            more = f" (and {len(problems) - 1} more)" if len(problems) > 1 else ""
            raise InputError(f"pre-flight check: {problems[0]}{more}; nothing was run")
        self._modal_requested = True

    def _record_start(self, name: str) -> dict:
        if self.recorder is not None:
            raise InputError(f"already recording to {self.recording_name}")
        safe = "".join(ch for ch in name if ch.isalnum() or ch in "-_.") or time.strftime(
            "run-%Y%m%d-%H%M%S")
        if not safe.endswith(".h5"):
            safe += ".h5"
        self.runs_dir.mkdir(parents=True, exist_ok=True)
        path = self.runs_dir / safe
        if path.exists():
            raise InputError(f"a recording named {safe} already exists: choose another name "
                             "(it is never overwritten)")
        plan_text = self.plan.text if self.plan else ""

        def start():
            rec = Recorder(path, self.cfg, plan_text, meta={"command": "serve"})
            self.ctl.on_block = rec.append
            self.recorder = rec
            self.recording_name = safe
            self._rec_event0 = len(self.ctl.events)  # the recording holds its own events
            # written as they happen (flushed with the samples): a crash keeps them
            rec.watch_events(self.ctl.events, start=self._rec_event0)
            self.ctl.note("record", f"recording to {safe}")
        self.call(start)
        return {"file": safe}

    def _record_stop(self) -> dict:
        if self.recorder is None:
            raise InputError("not recording")

        def stop():
            if self.recorder is None:  # the loop failed and closed it meanwhile
                raise InputError(f"not recording ({self.loop_error or 'stopped'})")
            self.ctl.note("record", f"recording {self.recording_name} stopped")
            self._close_recording()  # "not recording" only once the file is complete
        self.call(stop)
        return {"file": self.recording_name}

    def recording_path(self, name: str) -> Path | None:
        """The recording ``name`` in the runs folder, or None: only a plain ``.h5`` file
        that is really there (no path, no symbolic link out of the folder)."""
        safe = Path(name).name
        if safe != name or not safe.endswith(".h5") or safe.startswith("."):
            return None
        path = self.runs_dir / safe
        if path.is_symlink() or not path.is_file():
            return None
        return path

    def recordings(self) -> list[dict]:
        """The recordings in the runs folder, newest first (listed after a reload too)."""
        if not self.runs_dir.is_dir():
            return []
        files = sorted((p for p in self.runs_dir.glob("*.h5")
                        if not p.is_symlink() and p.is_file()),
                       key=lambda p: p.stat().st_mtime, reverse=True)
        return [{"name": p.name, "bytes": p.stat().st_size,
                 "recording": self.recorder is not None and p.name == self.recording_name}
                for p in files]

    # ---- status -------------------------------------------------------------------------
    def status(self) -> dict:
        """Everything the panel shows, in SI units plus a few display values."""
        ctl = self.ctl
        st = ctl.status()
        t = ctl.timing
        periods = list(self.stream_times)
        stream_ms = float(np.mean(np.diff(periods)) * 1e3) if len(periods) > 2 else None
        st.update({
            # off as soon as the analysis is interrupted (the fade-out may still run)
            "modal_led": (self.sequencer is not None and not self.sequencer.abort_requested
                          and not ctl.tripped) or any(j.moving for j in self.jobs),
            "ema_running": any(j.moving for j in self.jobs),
            "plan": {"name": self.plan_name, "n_modes": len(self.plan.dwells)} if self.plan
            else None,
            "modal_progress": self.modal_progress,
            "results": self.results,
            "recording": self.recording_name if self.recorder is not None else None,
            "controlling": self.controlling is not None,
            "loop_error": self.loop_error,
            "fifo_remaining": 0,
            "fifo_size": FIFO_SIZE,
            "fifo_overflows": self.fifo_overflows,
            "stream_hz": self.stream_hz,
            "stream_cycle_ms": stream_ms,
            "loop_cycle_us": st["timing"]["mean_tick_us"],
            "block_overruns": t.overruns,
            "critical_speed_mm_s": self.cfg.critical_speed_m_s * 1e3,
            "config": {
                "ao_min_v": self.cfg.daq.ao_min_v, "ao_max_v": self.cfg.daq.ao_max_v,
                "ai_min_v": self.cfg.daq.ai_min_v, "ai_max_v": self.cfg.daq.ai_max_v,
                "lvdt_min_v": self.cfg.transducer.output_min_v,
                "lvdt_max_v": self.cfg.transducer.output_max_v,
                "stroke_mm": self.cfg.actuator.stroke_m * 1e3,
                "max_accel_g": self.cfg.limits.max_acceleration_m_s2 / G,
                "kw_v_mm": self.cfg.kw_v_m * 1e-3,
                "max_frequency_hz": self.cfg.limits.max_frequency_hz,
                "usable_half_stroke_mm": self.cfg.usable_half_stroke_m * 1e3,
                "default_gains": dataclasses.asdict(self.cfg.controller),
            },
        })
        return st

    def events_since(self, cursor: int) -> tuple[list[dict], int]:
        """Events after ``cursor`` (a client's own position in the log)."""
        evs = self.ctl.events[cursor:]
        return [e.to_json() for e in evs], cursor + len(evs)


#: the commands that need control, by name: the :class:`Panel` method that applies each
_COMMANDS = {"mode": "_cmd_mode", "reset": "_cmd_reset", "valve": "_cmd_switch",
             "manifold": "_cmd_switch", "compensator": "_cmd_switch",
             "analysis": "_cmd_analysis", "signal": "_cmd_signal", "start": "_cmd_start",
             "stop": "_cmd_stop", "gains": "_cmd_gains", "stream_rate": "_cmd_stream_rate",
             "config": "_cmd_config", "plan": "_cmd_plan", "modal_start": "_cmd_modal_start",
             "modal_abort": "_cmd_modal_abort", "record_start": "_cmd_record_start",
             "record_stop": "_cmd_record_stop"}


class PanelPlanError(InputError):
    """A refused plan, with its problems by line."""

    def __init__(self, exc: PlanError) -> None:
        super().__init__(str(exc))
        self.problems = [{"line": p.line, "message": p.message} for p in exc.problems]


def new_token() -> str:
    """Access token for non-loopback binds."""
    return secrets.token_urlsafe(18)


def _num(msg: dict, key: str, lo: float, hi: float, default: float | None = None,
         allow_inf: bool = False) -> float:
    if key not in msg or msg[key] in (None, ""):
        if default is not None:
            return default
        raise InputError(f"{key}: a value is required")
    raw = msg[key]
    if isinstance(raw, bool):  # JSON true is not the number 1
        raise InputError(f"{key}: {raw!r} is not a number")
    if isinstance(raw, str) and raw.strip().lower() in ("inf", "infinity", "∞"):
        raw = math.inf
    try:
        v = float(raw)
    except (TypeError, ValueError):
        raise InputError(f"{key}: {raw!r} is not a number") from None
    if math.isnan(v) or (math.isinf(v) and not allow_inf):
        raise InputError(f"{key}: {raw!r} must be a finite number")
    if not (lo <= v <= hi):
        raise InputError(f"{key}: {v:g} outside [{lo:g}, {hi:g}]")
    return v


def _bool(msg: dict, key: str) -> bool:
    v = msg.get(key)
    if not isinstance(v, bool):
        raise InputError(f"{key}: true or false required")
    return v


def _choice(msg: dict, key: str, options: tuple[str, ...]) -> str:
    v = msg.get(key)
    if v not in options:
        raise InputError(f"{key}: one of {', '.join(options)} required, not {v!r}")
    return v
