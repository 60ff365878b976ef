"""A supervised run's rig and its teardown, shared by the command groups (``modal run``,
``free``, ``frf``, ``ema run``, ``serve``).

:func:`open_rig` builds the rig of ``--rig`` through :mod:`hydromodal.rig.factory` (so
that runtime never names the twin) and, on a DAQmx rig, makes SIGTERM end the run like
Ctrl-C; :func:`close_run` is the one way out of a recorded run: shut down unless tripped,
record past a trip until the manifold is seen closed, close the rig, then the recording.
"""

from __future__ import annotations

import signal
from typing import TYPE_CHECKING

from hydromodal.rig.factory import make_rig

if TYPE_CHECKING:
    from hydromodal.config import RigConfig
    from hydromodal.rig.base import Rig
    from hydromodal.runtime.controller import Controller
    from hydromodal.runtime.recorder import Recorder


def open_rig(kind: str, cfg: RigConfig, *, model: str = "nonlinear", faults=(),
             structure=None, config_path=None, topology: str | None = None,
             pace: bool = False) -> Rig:
    """The rig of ``--rig KIND`` (:func:`hydromodal.rig.factory.make_rig`).  On a DAQmx
    rig SIGTERM ends the run like Ctrl-C (AO 0 V, DO low, tasks closed)."""
    rig = make_rig(kind, cfg, model=model, faults=faults, structure=structure,
                   config_path=config_path, topology=topology, pace=pace)
    if kind != "sim":
        def _term(signum, frame):
            raise KeyboardInterrupt("SIGTERM")

        signal.signal(signal.SIGTERM, _term)
    return rig


def record_after_trip(ctl: Controller, max_s: float = 5.0) -> None:
    """After a trip keep recording ``sequencer.post_trip_record_s`` past the trip and until
    the manifold is seen closed (a trip in the last mode or during the shutdown too)."""
    trips = [e for e in ctl.events if e.trip]
    if not trips:
        return
    # one block more: the last recorded sample is then >= post_trip_record_s after the trip
    t_end = trips[0].time_s + ctl.cfg.sequencer.post_trip_record_s + ctl.block_ticks * ctl.dt
    t_limit = ctl.time_s + max_s
    while ctl.time_s < t_limit:
        closed = ctl.last_block is not None and not ctl.last_block["manifold"][-1]
        if ctl.time_s >= t_end - 1e-9 and closed:
            break
        ctl.advance(min(0.1, max(t_end - ctl.time_s, ctl.block_ticks * ctl.dt)))


def close_run(ctl: Controller, rec: Recorder | None) -> None:
    """End a run on every way out: shut down (unless tripped), record past a trip, close
    the rig, then write the events and close the recording."""
    try:
        if not ctl.tripped:
            ctl.shutdown()
        record_after_trip(ctl)
    finally:
        try:
            ctl.rig.close()
        finally:
            if rec is not None:
                rec.add_events(ctl.events)
                rec.close()
