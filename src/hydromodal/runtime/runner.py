"""The loop runner: blocks of ticks on a rig, pacing to the wall clock, loop timing.

A block is either one compiled call of the rig's :meth:`~hydromodal.rig.base.Rig.run_block`
(the twin) or ``n`` samples of read -> :func:`~hydromodal.control.tick.tick` -> write
around the rig's driver (the hardware path, or the twin when ``per_sample``).  Pacing:
per block (sleep until the block's end is due) when the rig runs compiled blocks, per
sample (busy-wait on ``perf_counter`` deadlines) on the sample path, none when the rig's
own sample clock paces :meth:`~hydromodal.rig.base.Rig.read` (``rig.clocked``).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np

from hydromodal.control.records import Record
from hydromodal.control.tick import tick
from hydromodal.rig.base import Block, Rig, record_sample
from hydromodal.runtime.faults import HostFaults

#: blocks whose wall time the p99 indicator looks at (the most recent ones)
RECENT_BLOCKS = 1000


@dataclass
class LoopTiming:
    """Loop-timing indicators (the thesis's "FPGA time" and "cycle time").

    Bounded whatever the run's length (issue 24: an idle panel's CPU crept 11 -> 18 % in
    3 min): the block wall times are a ring of the :data:`RECENT_BLOCKS` most recent
    ones plus a running total, and :meth:`summary` is computed once per new block
    (every status request of every client between two blocks gets the same dict).
    """

    blocks: int = 0
    ticks: int = 0
    #: wall time of the most recent blocks [s] (a ring: ``blocks % RECENT_BLOCKS``)
    block_wall_s: np.ndarray = field(default_factory=lambda: np.zeros(RECENT_BLOCKS))
    total_wall_s: float = 0.0
    overruns: int = 0  #: paced blocks/samples that started more than a period late
    max_lateness_s: float = 0.0
    #: measured sample periods of the sample-paced loop [s] (most recent 2e6)
    periods: np.ndarray = field(default_factory=lambda: np.empty(2_000_000))
    n_periods: int = 0
    _summary: tuple | None = field(default=None, repr=False)

    def add_period(self, p: float) -> None:
        """Record one measured sample period."""
        self.periods[self.n_periods % self.periods.size] = p
        self.n_periods += 1

    def add_block(self, n: int, wall_s: float) -> None:
        """Record one block of ``n`` ticks that took ``wall_s``."""
        self.block_wall_s[self.blocks % self.block_wall_s.size] = wall_s
        self.blocks += 1
        self.ticks += n
        self.total_wall_s += wall_s

    def late(self, lateness_s: float, period_s: float) -> None:
        """A paced block or sample started ``lateness_s`` after it was due."""
        if lateness_s > period_s:
            self.overruns += 1
        self.max_lateness_s = max(self.max_lateness_s, lateness_s)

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
        """Mean wall time per tick (over the whole run), p99 per block (over the
        :data:`RECENT_BLOCKS` most recent blocks), overruns."""
        key = (self.blocks, self.overruns, self.max_lateness_s)
        if self._summary is not None and self._summary[0] == key:
            return dict(self._summary[1])
        w = self.block_wall_s[:min(self.blocks, self.block_wall_s.size)]
        per_tick = self.total_wall_s / max(self.ticks, 1) if w.size else math.nan
        out = {
            "blocks": self.blocks,
            "ticks": self.ticks,
            "mean_tick_us": per_tick * 1e6,
            "p99_block_ms": float(np.percentile(w, 99) * 1e3) if w.size else None,
            "overruns": self.overruns,
            "max_lateness_ms": self.max_lateness_s * 1e3,
        }
        self._summary = (key, out)
        return dict(out)


class LoopRunner:
    """Runs the controller's tick on a rig, block by block.

    Parameters
    ----------
    rig
        The rig (its lifecycle is the caller's; the runner services it every block).
    cs, cp
        The controller's state and settings (the tick writes ``cs``; the supervisor
        writes ``cp`` between blocks).
    block_ticks
        Ticks per block.
    realtime
        Pace to the wall clock.
    per_sample
        Run read -> tick -> write per sample even when the rig has a compiled block.
    host_faults
        Host faults to play (``gain-jump``, ``heartbeat``).
    """

    def __init__(self, rig: Rig, cs: Record, cp: Record, block_ticks: int,
                 realtime: bool = False, per_sample: bool = False,
                 host_faults: HostFaults | None = None) -> None:
        self.rig, self.cs, self.cp = rig, cs, cp
        self.block_ticks = block_ticks
        self.dt = float(cp.dt)
        self.realtime = realtime
        self.per_sample = per_sample
        self.host_faults = host_faults or HostFaults()
        self.timing = LoopTiming()
        #: one period of a running ``"wave"`` signal (passed to the tick)
        self.waveform: np.ndarray | None = None
        self._t_wall0: float | None = None
        self._sim_t0 = 0.0
        self._deadline: float | None = None
        self._last_start = 0.0

    def block(self) -> tuple[np.ndarray, list[str]]:
        """Run one block (paced if realtime): ``(recorded block, host-fault messages)``."""
        said = self.host_faults.apply(float(self.cs.t), self.cp)
        self.rig.service()
        self.beat()
        n = self.block_ticks
        sample_paced = self.per_sample or self.rig.clocked
        if self.realtime and not sample_paced and self._t_wall0 is None:
            self._t_wall0 = time.perf_counter()
            self._sim_t0 = float(self.cs.t)
        w0 = time.perf_counter()
        out = None if self.per_sample else self.rig.run_block(self.cs, self.cp, n,
                                                              wave=self.waveform)
        if out is None:
            out = self._per_sample(n)
        elif not isinstance(out, Block):
            out = self.rig.new_block(out)
        self.timing.add_block(n, time.perf_counter() - w0)
        if self.realtime and not sample_paced:
            self._sleep_until_due()
        return out, said

    def beat(self) -> None:
        """The supervisor's heartbeat of one block (none once a host fault hung it)."""
        if self.host_faults.heartbeat_alive:
            self.cp.safety.heartbeat += 1

    def _sleep_until_due(self) -> None:
        due = self._t_wall0 + (float(self.cs.t) - self._sim_t0)
        now = time.perf_counter()
        if now < due:
            time.sleep(due - now)
        else:
            self.timing.late(now - due, self.block_ticks * self.dt)

    def _per_sample(self, n: int) -> np.ndarray:
        """read -> tick -> write once per sample; busy-wait paced if realtime and the rig
        has no clock of its own.  The measured period is the tick's cycle time (and trips
        it if too long)."""
        # the rig's extra rows (load cell, accelerometers) come with each measurement
        block = self.rig.new_block(np.full((len(self.rig.record_fields), n), math.nan))
        out = block.view(np.ndarray)  # the compiled writer takes a plain array
        cs, cp, rig, dt, tm = self.cs, self.cp, self.rig, self.dt, self.timing
        clock = time.perf_counter
        nan = math.nan  # plant truth is not measured on this path
        pace = self.realtime and not rig.clocked
        for j in range(n):
            period = dt
            if pace:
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
                tm.late(late, dt)
                if late > 1.0:  # resynchronise after a long stall
                    self._deadline = now
                self._deadline += dt
                tm.add_period(period)
            m = rig.read()
            u = tick(cs, cp, m.lvdt_v, m.supply_pa, max(m.cycle_s, period),
                     m.estop_pressed, self.waveform, m.valve_current_a)
            rig.write(u, bool(cs.manifold))
            record_sample(out, j, m.time_s, cs, u, m.valve_current_a, m.supply_pa,
                          float(m.manifold_on), nan, nan, nan, nan)
            if m.extra:
                block.extra[:, j] = m.extra
        return block
